#!/usr/bin/env bash
# Set up everything farmcoat needs on a Debian or Ubuntu machine, idempotently:
#   system packages (Python venv support, a libLLVM >= 16 for Mitsuba's LLVM variants, POV-Ray,
#   redis-server for the distributed tests, Chromium for the dashboard's tests) and a virtual environment in .venv with farmcoat installed.
set -euo pipefail
cd "$(dirname "$0")/.."

SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi

need_apt=()
python3 -c 'import ensurepip, venv' 2>/dev/null || need_apt+=(python3-venv python3-pip)
command -v povray >/dev/null || need_apt+=(povray)
command -v redis-server >/dev/null || need_apt+=(redis-server)
command -v chromium >/dev/null || need_apt+=(chromium)   # headless browser for the dashboard's tests
# drjit aborts on libLLVM 15 or older: make sure a newer one is present.
have_llvm=""
for f in /usr/lib/*/libLLVM-1[6-9]*.so* /usr/lib/*/libLLVM-2[0-9]*.so* /usr/lib/llvm-1[6-9]/lib/libLLVM*.so* /usr/lib/llvm-2[0-9]/lib/libLLVM*.so*; do
  [ -e "$f" ] && have_llvm="$f" && break
done

if [ ${#need_apt[@]} -gt 0 ] || [ -z "$have_llvm" ]; then
  if command -v apt-get >/dev/null; then
    export DEBIAN_FRONTEND=noninteractive
    $SUDO apt-get update -qq
    if [ -z "$have_llvm" ]; then
      for v in 21 20 19 18 17 16; do
        if apt-cache show "libllvm$v" >/dev/null 2>&1; then need_apt+=("libllvm$v"); break; fi
      done
    fi
    $SUDO apt-get install -y -qq "${need_apt[@]}" >/dev/null
  else
    echo "setup: not a Debian/Ubuntu machine; install ${need_apt[*]} and a libLLVM >= 16 yourself" >&2
  fi
fi

stamp=.venv/.farmcoat-setup
want=$(cat pyproject.toml | sha256sum | cut -d' ' -f1)
if [ ! -x .venv/bin/python ] || [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
  [ -x .venv/bin/python ] || python3 -m venv .venv
  .venv/bin/python -m pip install -q --upgrade pip
  .venv/bin/python -m pip install -q -e ".[all,test]"
  echo "$want" > "$stamp"
fi
# farmcoat's own bytecode, written now: an editable install gets none from pip, and a process that
# may not write it (PYTHONDONTWRITEBYTECODE, read-only checkouts on a farm) would compile every
# module at each start (about 0.07 s of a frame process's fixed cost).
.venv/bin/python -m compileall -q farmcoat >/dev/null
