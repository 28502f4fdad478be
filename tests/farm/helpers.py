"""What the farm tests share: a tiny job, worker subprocesses on a farm in tmp_path, frame checks."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from farmcoat.farm import (
    open_farm,
    status,
)
from farmcoat.job import load_job
from farmcoat.pipeline import Shot
from farmcoat.render.exr import read_exr, read_exr_header
from farmcoat.rundir import RunDir
from farmcoat.runner import is_up_to_date

ROOT = Path(__file__).resolve().parents[2]
SCENES = ROOT / "scenes"
SPOT = SCENES / "assets" / "spot.obj"
LEASE = 3.0
TEST_LIMIT = 300  # an upper bound for a loaded CI machine; the tests take seconds each

JOB = """\
name: {name}
frames: {frames}
fps: 24
output: {output}
seed: 7
body:
  mesh: {mesh}
coats:
  - name: contour
    template: builtin:contour
    roots: {{count: 150}}
    field: {{n1: 0.5, n2: 0.04, k1: 8, k2: 8, b: 0.01, neighbours: 10}}
    keys:
      - near: [0.0, 0.55, 0.0]
        curve:
          - {{frame: 1, direction: [0, 0, -1], length: 0.12}}
          - {{frame: 8, direction: [0.4, 0, -1], length: 0.09}}
      - near: [0.0, -0.45, 0.0]
        curve: [{{frame: 1, direction: [0, 0, -1], length: 0.08}}]
render:
  renderer: mitsuba
  width: 48
  height: 36
  spp: 2
  camera:
    origin: [2.6, 0.9, 2.2]
    target: [0, 0.1, 0.1]
    fov: 38
  lights:
    - {{type: constant, radiance: [0.35, 0.38, 0.45]}}
    - {{type: directional, direction: [-0.5, -1, -0.4], irradiance: [2.6, 2.5, 2.3]}}
"""


def make_job(tmp_path: Path, name: str = "tiny", frames: str = "1-8") -> Path:
    path = tmp_path / f"{name}.yaml"
    path.write_text(JOB.format(name=name, frames=frames, output=tmp_path / "out" / name, mesh=SPOT))
    return path


# -- a farm with worker subprocesses -------------------------------------------------------------------
class Worker:
    def __init__(self, name: str, process: subprocess.Popen, log: Path):
        self.name, self.process, self.log = f"{name}@test", process, log

    def text(self) -> str:
        return self.log.read_text(errors="replace")

    def stop(self) -> None:
        """Gone at once: the farm is thrown away after the test (a warm shutdown waits for a poll)."""
        if self.process.poll() is None:
            self.process.kill()
        self.process.wait(15)


class FarmUnderTest:
    """A farm in tmp_path on one broker, and the worker processes a test starts on it."""

    def __init__(self, tmp_path: Path, kind: str, redis=None):
        self.tmp, self.kind, self.redis = tmp_path, kind, redis
        self.broker = redis.url if redis else None
        self.farm_dir = tmp_path / "farm"
        self.farm = open_farm(self.broker, self.farm_dir)
        self.workers: list[Worker] = []

    def start_worker(self, name: str, patch: str = "", lease: float = LEASE, concurrency: int = 1) -> Worker:
        """A worker process (Celery solo pool; with concurrency N, a parent of N such processes named
        NAME-1@test ..); ``patch``: Python run first in it (a fault to inject)."""
        args = [
            "--lease",
            str(lease),
            "--name",
            f"{name}@test",
            "--loglevel",
            "INFO",
            "--concurrency",
            str(concurrency),
        ]
        code = f"{patch}\nimport sys\nfrom farmcoat.farm.worker import main\nsys.exit(main({args!r}))\n"
        env = {**os.environ, "FARMCOAT_FARM_DIR": str(self.farm_dir), "FARMCOAT_THREADS": "1"}
        env.pop("FARMCOAT_BROKER", None)
        if self.broker:
            env["FARMCOAT_BROKER"] = self.broker  # the environment, not argv, carries the password
        log = self.tmp / f"worker-{name}.log"
        with open(log, "w") as handle:
            process = subprocess.Popen(
                [sys.executable, "-c", code], env=env, stdout=handle, stderr=subprocess.STDOUT, cwd=ROOT
            )
        worker = Worker(name, process, log)
        self.workers.append(worker)
        return worker

    def worker_logs(self) -> str:
        return "\n".join(f"--- {w.name}\n{w.text()}" for w in self.workers)

    def wait(self, predicate, what: str, timeout: float = 120.0):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            value = predicate()
            if value:
                return value
            if self.workers and all(w.process.poll() is not None for w in self.workers):
                pytest.fail(f"every worker exited while waiting for {what}\n{self.worker_logs()[-6000:]}")
            time.sleep(0.1)
        pytest.fail(f"timed out after {timeout} s waiting for {what}\n{self.worker_logs()[-6000:]}")

    def frames(self, job_id: str) -> dict:
        return self.farm.store.frames(job_id)

    def wait_finished(self, job_id: str, timeout: float = 120.0):
        return self.wait(
            lambda: (s := status(job_id, farm=self.farm)[0]).finished and s, f"job {job_id} to finish", timeout
        )

    def close(self) -> None:
        for w in self.workers:
            w.stop()
        self.farm.close()


def check_frames(job_path: Path, frames, overrides=None, size=(48, 36)) -> dict:
    """Every frame present once under its own name, a whole EXR of that frame, recorded as done with
    this job's input hash; nothing else in the frames folder (no temporary leftovers)."""
    job = load_job(job_path, overrides)
    out = job.output
    names = sorted(p.name for p in (out / "frames").iterdir())
    assert names == [f"{job.name}.{f:04d}.exr" for f in frames]
    manifest = RunDir(out).records()
    shot = Shot(job)
    for f in frames:
        assert is_up_to_date(shot, f, RunDir(out), manifest[str(f)]), f"frame {f} not recorded as done"
        path = out / "frames" / f"{job.name}.{f:04d}.exr"
        header = read_exr_header(path)
        assert header["attributes"]["frame"] == str(f)  # rendered into its own name
        assert (header["width"], header["height"]) == size
        rgba = read_exr(path)
        assert rgba["R"].shape == size[::-1] and (rgba["A"] > 0).any()
    return manifest
