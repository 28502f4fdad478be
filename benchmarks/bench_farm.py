"""The farm's own cost per frame (submit, deliver, claim, record), frame work excluded.

A real worker process (Celery solo pool) runs with the runner's compute_frame replaced by a no-op,
so what is timed is everything the farm adds to a frame: the message, its delivery, the claim and
lease in the farm state, the manifest merge and the final record. Run on the embedded SQLite farm
and on a redis-server started for the purpose (skipped when redis-server is not installed)::

    .venv/bin/python benchmarks/bench_farm.py                 # 200 frames, 1 worker, both brokers
    .venv/bin/python benchmarks/bench_farm.py --frames 500 --workers 2 --brokers redis
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from farmcoat.farm import open_farm, submit
from tests.conftest import RedisServer
from tests.farm.helpers import make_job

NOOP = """
import farmcoat.runner as r
def compute_frame(shot, frame, rundir, paths, write_coat=False, threads=None):
    return {"status": "done", "input_hash": shot.frame_hash(frame), "outputs": {}, "error": None, "seconds": 0.0}
r.compute_frame = compute_frame
"""


def start_worker(name: str, farm_dir: Path, broker: str | None, log: Path) -> subprocess.Popen:
    env = {**os.environ, "FARMCOAT_FARM_DIR": str(farm_dir), "FARMCOAT_THREADS": "1"}
    env.pop("FARMCOAT_BROKER", None)
    if broker:
        env["FARMCOAT_BROKER"] = broker
    code = NOOP + f"import sys\nfrom farmcoat.farm.worker import main\nsys.exit(main(['--name', '{name}@bench']))\n"
    with open(log, "w") as handle:
        return subprocess.Popen([sys.executable, "-c", code], env=env, stdout=handle, stderr=subprocess.STDOUT)


def wait(predicate, timeout: float, what: str):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return
        time.sleep(0.02)
    raise SystemExit(f"timed out waiting for {what}")


def bench(kind: str, frames: int, workers: int, tmp: Path) -> dict:
    redis = None
    if kind == "redis":
        redis = RedisServer(shutil.which("redis-server"), tmp / "redis")
        redis.start()
    try:
        farm = open_farm(redis.url if redis else None, tmp / "farm")
        job_path = make_job(tmp, name=f"bench{kind}", frames=f"1-{frames}")
        logs = [tmp / f"worker-{i}.log" for i in range(workers)]
        procs = [start_worker(f"w{i}", tmp / "farm", redis.url if redis else None, log) for i, log in enumerate(logs)]
        try:
            wait(lambda: all("ready." in log.read_text() for log in logs), 60, "the workers to start")
            t0 = time.perf_counter()
            result = submit(job_path, farm=farm)
            t_submit = time.perf_counter() - t0
            wait(
                lambda: all(r["state"] == "done" for r in farm.store.frames(result.job_id).values()), 600, "the frames"
            )
            total = time.perf_counter() - t0
        finally:
            for p in procs:
                p.kill()
                p.wait()
        recs = farm.store.frames(result.job_id).values()
        in_task = [r["finished_at"] - r["started_at"] for r in recs]
        farm.close()
        return {
            "broker": kind,
            "frames": frames,
            "workers": workers,
            "per_frame_ms": 1000 * total / frames,
            "submit_ms": 1000 * t_submit / frames,
            "in_task_ms": 1000 * statistics.mean(in_task),
        }
    finally:
        if redis:
            redis.stop()


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--frames", type=int, default=200)
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--brokers", default="sqlite,redis")
    a = p.parse_args()
    rows = []
    for kind in a.brokers.split(","):
        if kind == "redis" and shutil.which("redis-server") is None:
            print("redis: skipped (redis-server is not installed)")
            continue
        with tempfile.TemporaryDirectory(prefix=f"bench-farm-{kind}-") as tmp:
            # The farm accepts jobs only under its roots: the bench's folder and the repository's scenes.
            os.environ["FARMCOAT_ALLOW_ROOTS"] = os.pathsep.join([tmp, str(ROOT / "scenes")])
            rows.append(bench(kind, a.frames, a.workers, Path(tmp)))
    print(f"{'broker':<8} {'frames':>6} {'workers':>7} {'per frame':>10} {'of it: submit':>14} {'claim..record':>14}")
    for r in rows:
        print(
            f"{r['broker']:<8} {r['frames']:>6} {r['workers']:>7} {r['per_frame_ms']:>8.1f} ms "
            f"{r['submit_ms']:>11.1f} ms {r['in_task_ms']:>11.1f} ms"
        )


if __name__ == "__main__":
    main()
