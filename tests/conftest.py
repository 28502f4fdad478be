"""Shared fixtures: a real redis-server on a free loopback port for the farm tests."""

from __future__ import annotations

import shutil
import socket
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
import trimesh

REDIS_PASSWORD = "farm-s3cret-pw"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class RedisServer:
    """redis-server on 127.0.0.1 with a password and an append-only file (so a restart keeps the
    queue), data in ``directory``. ``tls`` (a dict of cert/key/ca paths) serves TLS instead of TCP."""

    def __init__(self, executable: str, directory: Path, password: str = REDIS_PASSWORD, tls: dict | None = None):
        self.executable, self.directory, self.password, self.tls = executable, Path(directory), password, tls
        self.port = free_port()
        self.directory.mkdir(parents=True, exist_ok=True)
        self.process = None

    @property
    def url(self) -> str:
        if self.tls:
            return (
                f"rediss://:{self.password}@127.0.0.1:{self.port}/0"
                f"?ssl_cert_reqs=required&ssl_ca_certs={self.tls['ca']}"
            )
        return f"redis://:{self.password}@127.0.0.1:{self.port}/0"

    def start(self, timeout: float = 15.0) -> None:
        ports = (
            [
                "--port",
                "0",
                "--tls-port",
                str(self.port),
                "--tls-cert-file",
                str(self.tls["cert"]),
                "--tls-key-file",
                str(self.tls["key"]),
                "--tls-ca-cert-file",
                str(self.tls["ca"]),
                "--tls-auth-clients",
                "no",
            ]
            if self.tls
            else ["--port", str(self.port)]
        )
        self.process = subprocess.Popen(
            [
                self.executable,
                *ports,
                "--bind",
                "127.0.0.1",
                "--save",
                "",
                "--appendonly",
                "yes",
                "--dir",
                str(self.directory),
                "--requirepass",
                self.password,
                "--logfile",
                "redis.log",
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        import redis

        client = redis.Redis.from_url(self.url, socket_connect_timeout=1)
        deadline = time.monotonic() + timeout
        while True:
            try:
                if client.ping():
                    client.close()
                    return
            except (redis.ConnectionError, redis.exceptions.BusyLoadingError):
                pass
            if self.process.poll() is not None or time.monotonic() > deadline:
                log = (
                    (self.directory / "redis.log").read_text()[-2000:]
                    if (self.directory / "redis.log").exists()
                    else ""
                )
                self.stop()
                raise RuntimeError(f"redis-server did not answer PING on port {self.port}: {log}")
            time.sleep(0.05)

    def stop(self, timeout: float = 15.0) -> None:
        """Stop it as an operator would (SIGTERM: it writes its append-only file and exits)."""
        if self.process is None:
            return
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(timeout)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        self.process = None


def _redis_executable() -> str:
    exe = shutil.which("redis-server")
    if exe is None:
        pytest.skip("redis-server is not installed (scripts/setup.sh installs Debian's redis-server package)")
    return exe


@pytest.fixture
def redis_server(tmp_path):
    """A running redis-server (password :data:`REDIS_PASSWORD`), stopped after the test."""
    server = RedisServer(_redis_executable(), tmp_path / "redis")
    server.start()
    yield server
    server.stop()


@pytest.fixture
def redis_tls_server(tmp_path):
    """A redis-server serving TLS only, with a throw-away CA (made with the openssl command)."""
    openssl = shutil.which("openssl")
    if openssl is None:
        pytest.skip("the openssl command is not installed (needed to make test certificates)")
    exe = _redis_executable()
    d = tmp_path / "tls"
    d.mkdir()

    def run(*args):
        subprocess.run([openssl, *args], cwd=d, check=True, capture_output=True, timeout=60)

    run(
        "req",
        "-x509",
        "-newkey",
        "rsa:2048",
        "-nodes",
        "-keyout",
        "ca.key",
        "-out",
        "ca.pem",
        "-days",
        "2",
        "-subj",
        "/CN=farmcoat test CA",
    )
    run("req", "-newkey", "rsa:2048", "-nodes", "-keyout", "server.key", "-out", "server.csr", "-subj", "/CN=127.0.0.1")
    (d / "ext.cnf").write_text("subjectAltName=IP:127.0.0.1\n")
    run(
        "x509",
        "-req",
        "-in",
        "server.csr",
        "-CA",
        "ca.pem",
        "-CAkey",
        "ca.key",
        "-CAcreateserial",
        "-out",
        "server.pem",
        "-days",
        "2",
        "-extfile",
        "ext.cnf",
    )
    server = RedisServer(
        exe, tmp_path / "redis-tls", tls={"cert": d / "server.pem", "key": d / "server.key", "ca": d / "ca.pem"}
    )
    server.start()
    yield server
    server.stop()


@pytest.fixture(scope="module")
def blob():
    """A bumpy sphere (curved, concave and convex, 162 vertices) with normals, an orientation field
    from two keys and feather scales: ``(V, F, N, T, s)``."""
    import farmcoat as fc

    m = trimesh.creation.icosphere(subdivisions=2)
    V = m.vertices * (1 + 0.15 * np.sin(3 * m.vertices[:, :1]) * np.cos(2 * m.vertices[:, 1:2]))
    N = fc.vertex_normals(V, m.faces)
    T, s = fc.orientation_field(V, m.faces, [0, 40], [[0, 0, -1.0], [1.0, 0.2, 0.0]])
    return V, np.asarray(m.faces), N, T, s * 0.3


@pytest.fixture(autouse=True, scope="session")
def _own_disk_cache(tmp_path_factory):
    """farmcoat.diskcache keeps parsed meshes in the user's cache folder; the tests (and the
    processes they start) keep theirs in a folder of their own."""
    patch = pytest.MonkeyPatch()
    patch.setenv("FARMCOAT_CACHE", str(tmp_path_factory.mktemp("farmcoat-cache")))
    yield
    patch.undo()


# -- markers -------------------------------------------------------------------------------------------
#: modules whose every test renders whole jobs or starts worker processes
SLOW_MODULES = {
    "test_goldens.py",
    "test_examples.py",
    "test_cross_cpu.py",
    "test_workers.py",
    "test_farm_faults.py",
    "test_farm_clock.py",
}
#: single tests that render, spawn processes or walk whole animations
SLOW_TESTS = {
    "test_a_sample_through_the_installed_command",
    "test_cli_coat_subprocess_sample",
    "test_unreachable_redis_exits_1_in_one_line",
    "test_frame_exits_1_when_povray_fails_and_2_on_input",
    "test_the_script_rebuilds_the_committed_files",
    "test_frames_are_the_same_in_any_order_and_process",
    "test_wing_fold_does_not_pop",
    "test_run_writes_manifest_and_skips_done_frames",
    "test_ctrl_c_keeps_finished_frames_and_leaves_no_partial_files",
    "test_slurm_task_renders_its_frame",
}
REDIS_FIXTURES = {"redis_server", "redis_tls_server", "redis_farm"}


def pytest_collection_modifyitems(config, items):
    """Mark tests by what they need, so `-m "not slow"` is the quick loop and `-m "not redis"` runs
    without a redis-server."""
    for item in items:
        module = item.path.name
        if module in SLOW_MODULES or item.originalname in SLOW_TESTS:
            item.add_marker(pytest.mark.slow)
        params = getattr(getattr(item, "callspec", None), "params", {})
        if REDIS_FIXTURES & set(item.fixturenames) or "redis" in (params.get("farm"), params.get("store")):
            item.add_marker(pytest.mark.redis)
        if module == "test_povray.py" or "povray" in item.name:
            item.add_marker(pytest.mark.povray)
