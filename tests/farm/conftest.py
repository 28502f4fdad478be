"""Fixtures of the farm tests: a time limit, warm kernels, a farm on each broker, a state store."""

from __future__ import annotations

import os
import signal

import pytest

from farmcoat.farm import state as st
from farmcoat.job import load_job
from farmcoat.pipeline import Shot

from .helpers import SCENES, TEST_LIMIT, FarmUnderTest, make_job


@pytest.fixture(autouse=True)
def _roots(tmp_path, monkeypatch):
    """The farm's roots for every farm test: its tmp_path and the repository's scenes (the meshes)."""
    monkeypatch.setenv("FARMCOAT_ALLOW_ROOTS", os.pathsep.join([str(tmp_path), str(SCENES)]))


@pytest.fixture(autouse=True)
def _time_limit():
    def expired(signum, frame):
        raise TimeoutError(f"farm test ran past {TEST_LIMIT} s")

    previous = signal.signal(signal.SIGALRM, expired)
    signal.alarm(TEST_LIMIT)
    yield
    signal.alarm(0)
    signal.signal(signal.SIGALRM, previous)


@pytest.fixture(scope="session")
def warm_kernels(tmp_path_factory):
    """Compile the coat's kernels once here (numba caches them on disk), not in every new worker
    process at once, which on a busy two-core machine takes tens of seconds."""
    from farmcoat.pipeline import frame_coat

    frame_coat(Shot(load_job(make_job(tmp_path_factory.mktemp("warm"), frames="1"))), 1)


@pytest.fixture(params=["sqlite", "redis"])
def farm(request, tmp_path, warm_kernels):
    redis = request.getfixturevalue("redis_server") if request.param == "redis" else None
    f = FarmUnderTest(tmp_path, request.param, redis)
    yield f
    f.close()


@pytest.fixture
def redis_farm(tmp_path, redis_server, warm_kernels):
    f = FarmUnderTest(tmp_path, "redis", redis_server)
    yield f
    f.close()


@pytest.fixture(params=["sqlite", "redis"])
def store(request, tmp_path):
    if request.param == "sqlite":
        s = st.SqliteStore(tmp_path / "state.sqlite")
    else:
        s = st.RedisStore(request.getfixturevalue("redis_server").url)
    yield s
    s.close()
