"""``farmcoat worker``: Celery workers that render frames.

drjit and Mitsuba are not fork-safe, so a worker never forks after importing them: each worker
process runs Celery's ``solo`` pool (one frame at a time, in the process itself) and concurrency N
starts N such processes, each with ``FARMCOAT_THREADS = cores // N``. The broker URL reaches the
child processes through the environment, not their command line (where ``ps`` would show a
password).

Before serving, a worker opens the farm state (a damaged or unwritable one is refused in one line),
resolves its roots (``--allow-root``: a Redis farm refuses to start without any) and compares its
clock with the farm's: lease times are taken from the farm's clock (Redis ``TIME``), so a clock
that is off cannot make it take a live worker's frame, and it says so in one line when the offset
is over a quarter of the lease.

``python -m farmcoat.farm.worker [--concurrency N] [--queues a,b] [--broker URL] [--farm-dir DIR]
[--lease S] [--allow-root DIR ...]`` is the same as ``farmcoat worker``.
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import socket
import subprocess
import sys

from ..errors import EnvironmentFailure, FarmcoatError
from ..threads import thread_share
from .app import Farm, queue_names
from .brokers import BROKER_ENV, FARM_DIR_ENV, farm_config
from .roots import ROOTS_ENV

log = logging.getLogger(__name__)

DEFAULT_LEASE = 60.0


def run_worker(
    concurrency: int = 1,
    queues=None,
    broker: str | None = None,
    farm_dir=None,
    lease: float = DEFAULT_LEASE,
    name: str | None = None,
    loglevel: str = "INFO",
    allow_roots=None,
) -> int:
    """Run worker processes until they are stopped (SIGTERM/SIGINT: warm shutdown, the frame being
    rendered finishes and the frames not started stay queued); return the exit code. ``queues``:
    names (a list or "a,b"; default the farm's queue). ``lease``: seconds a frame is held without a
    heartbeat before the farm gives it to another worker. ``name``: NAME or NAME@HOST (default
    farmcoat-PID@this host); with concurrency N the processes are NAME-1@HOST .. NAME-N@HOST.
    ``allow_roots``: the directories under which jobs' inputs and outputs must lie (default
    ``$FARMCOAT_ALLOW_ROOTS`` or the farm's, see :mod:`.roots`)."""
    if concurrency < 1:
        raise FarmcoatError(f"--concurrency: must be >= 1 (got {concurrency})")
    if lease <= 0:
        raise FarmcoatError(f"--lease: must be > 0 seconds (got {lease})")
    config = farm_config(broker, farm_dir)
    names = queue_names(queues)
    base, _, host = (name or f"farmcoat-{os.getpid()}").partition("@")
    host = host or socket.gethostname()
    threads = thread_share(concurrency)
    farm = Farm(config, roots=allow_roots)  # the state opens, the roots resolve: else one line, no worker
    try:
        if not farm.roots:
            raise FarmcoatError(
                "--allow-root: a Redis farm's workers need roots for jobs' inputs and outputs "
                f"(--allow-root DIR, repeatable, or ${ROOTS_ENV} on every machine)"
            )
        check_clock(farm, lease)
        roots = [str(r) for r in farm.roots]
    finally:
        if concurrency > 1:
            farm.close()
    if concurrency == 1:
        os.environ.setdefault("FARMCOAT_THREADS", str(threads))
        return _serve(farm, names, lease, f"{base}@{host}", loglevel)
    env = {
        **os.environ,
        FARM_DIR_ENV: str(config.farm_dir),
        "FARMCOAT_THREADS": str(threads),
        ROOTS_ENV: os.pathsep.join(roots),
    }
    env.pop(BROKER_ENV, None)
    if config.kind == "redis":
        env[BROKER_ENV] = config.broker
    children = [
        subprocess.Popen(
            [
                sys.executable,
                "-m",
                "farmcoat.farm.worker",
                "--queues",
                ",".join(names),
                "--lease",
                str(lease),
                "--name",
                f"{base}-{i + 1}@{host}",
                "--loglevel",
                loglevel,
            ],
            env=env,
        )
        for i in range(concurrency)
    ]

    def forward(signum, _frame):
        for child in children:
            if child.poll() is None:
                child.send_signal(signum)

    for signum in (signal.SIGTERM, signal.SIGINT):
        signal.signal(signum, forward)
    codes = [child.wait() for child in children]
    return next((c for c in codes if c), 0)


def check_clock(farm: Farm, lease: float) -> float:
    """This machine's clock against the farm's: the offset (farm less here), logged as one warning
    line when it is over a quarter of the lease (leases use the farm's clock, so nothing is wrong
    with the farm, but file times and logs from this machine will be off)."""
    offset = farm.store.clock_offset()
    if abs(offset) > lease / 4:
        log.warning(
            "clock: this machine's clock is %.1f s %s the farm's (%s TIME); leases are timed by the "
            "farm's clock, but fix this machine's time (NTP)",
            abs(offset),
            "behind" if offset > 0 else "ahead of",
            "Redis" if farm.config.kind == "redis" else "state",
        )
    return offset


def _serve(farm: Farm, queues: list[str], lease: float, name: str, loglevel: str) -> int:
    """One worker process: the farm runtime's threads, then Celery's solo pool in this process."""
    from . import tasks

    config = farm.config
    tasks.RUNTIME = tasks.Runtime(farm, name, lease)
    tasks.RUNTIME.start()
    worker = farm.app.Worker(
        pool="solo",
        concurrency=1,
        hostname=name,
        queues=queues,
        loglevel=loglevel,
        without_mingle=True,
        without_gossip=True,
        without_heartbeat=True,
    )
    log.info(
        "farmcoat worker %s: broker %s, farm %s, queues %s, lease %g s, roots %s",
        name,
        config.shown,
        config.farm_dir,
        ",".join(queues),
        lease,
        os.pathsep.join(str(r) for r in farm.roots),
    )
    worker.start()
    tasks.RUNTIME.stop()
    return worker.exitcode or 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m farmcoat.farm.worker", description=__doc__.split("\n")[0])
    parser.add_argument("--concurrency", type=int, default=1)
    parser.add_argument("--queues", default=None)
    parser.add_argument("--broker", default=None)
    parser.add_argument("--farm-dir", default=None)
    parser.add_argument("--lease", type=float, default=DEFAULT_LEASE)
    parser.add_argument("--name", default=None)
    parser.add_argument("--loglevel", default="INFO")
    parser.add_argument("--allow-root", action="append", default=None)
    a = parser.parse_args(argv)
    try:
        return run_worker(a.concurrency, a.queues, a.broker, a.farm_dir, a.lease, a.name, a.loglevel, a.allow_root)
    except FarmcoatError as exc:
        print(f"farmcoat: error: {exc}", file=sys.stderr)
        return 2
    except EnvironmentFailure as exc:
        print(f"farmcoat: error: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
