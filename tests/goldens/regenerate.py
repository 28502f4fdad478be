"""Re-render the project's goldens (tests/goldens/NAME/) and bless them, or only check them.

    .venv/bin/python tests/goldens/regenerate.py                # every job in tests/test_goldens.GOLDEN
    .venv/bin/python tests/goldens/regenerate.py demo povray    # some of them
    .venv/bin/python tests/goldens/regenerate.py --check        # render and compare, bless nothing

Each job is rendered with the overrides of tests/test_goldens.py (the one place they are kept) into
``--out`` (default out/goldens/NAME), as ``farmcoat run`` would, then either blessed (goldens of
frames no longer rendered are removed) or checked with the job's tolerance, printing every frame's
metrics and where the HTML report is. It prints the equivalent farmcoat commands as it goes. Exit
code 1 when a frame fails to render or, with --check, fails its check.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from farmcoat.check import GOLDEN_META, bless, check_dirs
from farmcoat.errors import FarmcoatError
from farmcoat.local import run_job
from tests.test_goldens import GOLDEN, GOLDENS, JOBS, overrides


def command_lines(name: str, out: Path, check: bool) -> list[str]:
    """The farmcoat commands that do what this script does for job ``name``."""
    out = Path(os.path.relpath(out, ROOT))
    sets = " ".join(
        f"--set {key}={str(value).lower() if isinstance(value, bool) else value}"
        for key, value in overrides(name).items()
    )
    limits = " ".join(f"--{key} {value:g}" for key, value in GOLDEN[name][1].as_dict().items())
    return [
        f"farmcoat run jobs/{name}.yaml --force --out {out} {sets}",
        f"farmcoat check {out} --golden tests/goldens/{name} {limits}"
        if check
        else f"farmcoat bless {out} --golden tests/goldens/{name}",
    ]


def regenerate(name: str, out: Path, check: bool) -> bool:
    """Render job ``name`` into ``out``; bless it (or check it, with --check). True unless a
    rendered frame failed or, with --check, a frame failed its check."""
    for line in command_lines(name, out, check):
        print(f"$ {line}", flush=True)
    summary = run_job(JOBS / f"{name}.yaml", out_dir=out, overrides=overrides(name), force=True, workers=2)
    print(summary.describe())
    if summary.failed:
        return False
    golden = GOLDENS / name
    if check:
        report = check_dirs(out, golden, thresholds=GOLDEN[name][1])
        print("\n".join([report.summary(), *report.lines(), f"report: {report.report_path}"]))
        return report.passed
    # bless keeps golden.json's records of frames it does not bless: start it afresh, and remove
    # the goldens of frames no longer rendered.
    (golden / GOLDEN_META).unlink(missing_ok=True)
    written = bless(out, golden, metadata={"overrides": overrides(name)})
    for stale in set(golden.glob("*.exr")) - set(written):
        stale.unlink()
    for path in written:
        print(f"blessed {path.relative_to(ROOT)} ({path.stat().st_size // 1024} KiB)")
    return True


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("names", nargs="*", metavar="NAME", help=f"jobs (default: all of {', '.join(GOLDEN)})")
    parser.add_argument("--check", action="store_true", help="render and compare with the goldens; bless nothing")
    parser.add_argument("--out", type=Path, default=ROOT / "out" / "goldens", help="where the renders go (OUT/NAME)")
    args = parser.parse_args(argv)
    unknown = sorted(set(args.names) - set(GOLDEN))
    if unknown:
        parser.error(f"{', '.join(unknown)}: no such golden job (valid: {', '.join(GOLDEN)})")
    try:
        ok = [regenerate(name, args.out / name, args.check) for name in args.names or GOLDEN]
    except FarmcoatError as exc:  # bad input, or bless refusing a frame: one line, as farmcoat does
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0 if all(ok) else 1


if __name__ == "__main__":
    sys.exit(main())
