"""The farm's live page (farmcoat.farm.dashboard): its JSON against a farm in tmp_path, the token
rule, escaping and the run-directory rule, and the page itself in a real headless Chromium
(screenshots of a job in progress, a failed frame's log and a cancel that takes effect)."""

from __future__ import annotations

import base64
import io
import json
import os
import select
import shutil
import socket
import subprocess
import tempfile
import threading
import time
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from farmcoat.errors import FarmcoatError
from farmcoat.farm import open_farm, submit
from farmcoat.farm import state as st
from farmcoat.farm.dashboard import TOKEN_HEADER, Dashboard, make_server
from farmcoat.job import load_job
from farmcoat.rundir import RunDir

from .helpers import ROOT, FarmUnderTest, make_job

CHROMIUM = Path("/usr/bin/chromium")
needs_chromium = pytest.mark.skipif(
    not CHROMIUM.exists(),
    reason="/usr/bin/chromium is absent (Debian's `chromium` package; scripts/setup.sh installs it)",
)
HOSTILE = "<img src=x onerror=window.__pwned=1><script>window.__pwned=2</script>&amp;\"'"


# -- helpers ---------------------------------------------------------------------------------------------
class Served:
    """A dashboard server on a free port, serving from a thread."""

    def __init__(self, farm, token=None, host="127.0.0.1", **options):
        self.server = make_server(farm, host=host, port=0, token=token, **options)
        self.token = self.server.dashboard.token
        self.base = self.server.base_url
        self.thread = threading.Thread(target=self.server.serve_forever, kwargs={"poll_interval": 0.1}, daemon=True)
        self.thread.start()

    def request(self, path, method="GET", data=None, headers=None):
        """(status, headers, body bytes) of a request; HTTP errors are answers, not exceptions."""
        req = urllib.request.Request(self.base + path.lstrip("/"), data=data, method=method, headers=headers or {})
        try:
            with urllib.request.urlopen(req, timeout=30) as r:
                return r.status, r.headers, r.read()
        except urllib.error.HTTPError as e:
            return e.code, e.headers, e.read()

    def json(self, path, **kw):
        code, _, body = self.request(path, **kw)
        return code, json.loads(body)

    def post(self, path, token=None, body=None, form=False):
        headers = {}
        if token is not None and not form:
            headers[TOKEN_HEADER] = token
        if form:
            data = "&".join(f"{k}={v}" for k, v in {**(body or {}), **({"token": token} if token else {})}.items())
            headers["Content-Type"] = "application/x-www-form-urlencoded"
            return self.json(path, method="POST", data=data.encode(), headers=headers)
        headers["Content-Type"] = "application/json"
        return self.json(path, method="POST", data=json.dumps(body or {}).encode(), headers=headers)

    def close(self):
        self.server.shutdown()
        self.server.server_close()


@pytest.fixture(autouse=True)
def _roots(tmp_path, monkeypatch):
    """The farm's roots (where a job's inputs and outputs may lie): tmp_path and the repository's scenes."""
    monkeypatch.setenv("FARMCOAT_ALLOW_ROOTS", os.pathsep.join([str(tmp_path), str(ROOT)]))


@pytest.fixture
def embedded(tmp_path):
    farm = open_farm(None, tmp_path / "farm")
    yield farm
    farm.close()


@pytest.fixture
def served(embedded):
    s = Served(embedded)
    yield s
    s.close()


def fake_job(farm, tmp_path, job_id="fake-00000001", name="shot", frames=(1, 2, 3), records=None) -> dict:
    """A job record and frame records put straight into the farm's store (no job file, no worker)."""
    job = {
        "id": job_id,
        "name": name,
        "job_file": str(tmp_path / "shot.yaml"),
        "out_dir": str(tmp_path / "out"),
        "frames": list(frames),
        "priority": 0,
        "chunk": 1,
        "queue": "farmcoat",
        "max_attempts": 3,
        "backoff": 1.0,
        "write_coats": False,
        "overrides": {},
        "cancelled": False,
        "submitted": time.time(),
    }
    farm.store.put_job(job)
    now = time.time()
    records = records or {}
    farm.store.update(job_id, frames, lambda f, r: {**st.queued(now), **records.get(f, {})})
    return job


def png_of(body: bytes) -> np.ndarray:
    image = Image.open(io.BytesIO(body))
    assert image.format == "PNG"
    return np.asarray(image.convert("RGB"))


# -- the JSON ---------------------------------------------------------------------------------------------
def test_json_of_a_submitted_job(embedded, served, tmp_path):
    result = submit(make_job(tmp_path, frames="1-4"), farm=embedded)
    code, farm_info = served.json("/api/farm")
    assert code == 200 and farm_info["kind"] == "sqlite" and farm_info["farm_dir"] == str(tmp_path / "farm")
    code, jobs = served.json("/api/jobs")
    assert code == 200 and [j["id"] for j in jobs["jobs"]] == [result.job_id]
    summary = jobs["jobs"][0]
    assert summary["frames"] == 4 and summary["counts"]["queued"] == 4 and summary["percent"] == 0
    assert summary["out_dir"] == str(tmp_path / "out" / "tiny") and not summary["finished"]
    code, job = served.json(f"/api/jobs/{result.job_id}")
    assert code == 200 and job["job"]["id"] == result.job_id
    assert [f["frame"] for f in job["frames"]] == [1, 2, 3, 4]
    assert {(f["state"], f["attempts"], f["worker"], f["thumb"]) for f in job["frames"]} == {("queued", 0, None, False)}
    # Nothing rendered yet: a log and an image are missing, and say so.
    code, err = served.json(f"/api/jobs/{result.job_id}/frames/2/log")
    assert code == 404 and "no log yet for frame 2 (state queued)" in err["error"]
    code, err = served.json(f"/api/jobs/{result.job_id}/frames/2/thumb.png")
    assert code == 404 and "no image yet" in err["error"]
    # Bad requests are one-line JSON errors.
    assert served.json("/api/jobs/nope-12345678")[0] == 404
    code, err = served.json("/api/jobs/no%20such%3Cjob%3E")
    assert code == 400 and "not a job id" in err["error"]
    assert served.json(f"/api/jobs/{result.job_id}/frames/99/log")[0] == 404
    assert served.json(f"/api/jobs/{result.job_id}/frames/1e3/log")[0] == 400
    assert served.request("/api/nothing")[0] == 404
    assert served.request("/api/jobs", method="POST", data=b"")[0] == 405


def test_cancel_and_retry_need_the_token(embedded, served, tmp_path):
    result = submit(make_job(tmp_path, frames="1-3"), farm=embedded)
    cancel_url = f"/api/jobs/{result.job_id}/cancel"
    for token in (None, "", "x" * len(served.token), served.token[:-1], served.token + "x"):
        code, err = served.post(cancel_url, token=token)
        assert code == 403 and "token" in err["error"]
        code, err = served.post(cancel_url, token=token, form=True)
        assert code == 403
    assert {r["state"] for r in embedded.store.frames(result.job_id).values()} == {"queued"}  # nothing happened
    # The right token, as a header: the job is cancelled.
    code, done = served.post(cancel_url, token=served.token)
    assert code == 200 and done["cancelled"] == [1, 2, 3]
    assert {r["state"] for r in embedded.store.frames(result.job_id).values()} == {"cancelled"}
    assert embedded.store.get_job(result.job_id)["cancelled"]
    # As a form field: retry failed (none), then failed and cancelled (all three, the job no longer cancelled).
    code, again = served.post(f"/api/jobs/{result.job_id}/retry", token=served.token, form=True)
    assert code == 200 and again["enqueued"] == []
    code, again = served.post(f"/api/jobs/{result.job_id}/retry", token=served.token, body={"all": "1"}, form=True)
    assert code == 200 and again["enqueued"] == [1, 2, 3]
    assert {r["state"] for r in embedded.store.frames(result.job_id).values()} == {"queued"}
    assert not embedded.store.get_job(result.job_id)["cancelled"]
    # Reads need no token; an unknown job is refused after the token check, not before it.
    assert served.post("/api/jobs/nope-12345678/cancel", token="wrong-token")[0] == 403
    assert served.post("/api/jobs/nope-12345678/cancel", token=served.token)[0] == 404


def test_a_given_token_and_refused_hosts_and_origins(embedded, tmp_path):
    with pytest.raises(Exception, match="at least 8"):
        Dashboard(embedded, token="short")
    s = Served(embedded, token="a-token-of-mine")
    try:
        result = submit(make_job(tmp_path, frames="1"), farm=embedded)
        # A DNS-rebinding page reaches 127.0.0.1 under its own name: refused, reads too.
        code, _, body = s.request("/api/jobs", headers={"Host": "evil.example:8025"})
        assert code == 403 and b"Host refused" in body
        assert s.request("/", headers={"Host": "localhost:8025"})[0] == 200
        assert s.request("/", headers={"Host": "[::1]:8025"})[0] == 200
        # A cross-site form carrying the right token is refused by its Origin.
        headers = {TOKEN_HEADER: "a-token-of-mine", "Origin": "http://evil.example", "Content-Type": "application/json"}
        code, err = s.json(f"/api/jobs/{result.job_id}/cancel", method="POST", data=b"{}", headers=headers)
        assert code == 403 and "cross-site" in err["error"]
        code, done = s.post(f"/api/jobs/{result.job_id}/cancel", token="a-token-of-mine")
        assert code == 200 and done["cancelled"] == [1]
        code, _, _ = s.request(
            f"/api/jobs/{result.job_id}/cancel",
            method="POST",
            data=b"x" * 70000,
            headers={TOKEN_HEADER: "a-token-of-mine"},
        )
        assert code == 413
    finally:
        s.close()
    assert not Dashboard(embedded, host="0.0.0.0").loopback_only and Dashboard(embedded).loopback_only


def test_the_page_is_self_contained_and_locked_down(served):
    code, headers, body = served.request("/")
    page = body.decode()
    assert code == 200 and headers["Content-Type"].startswith("text/html")
    csp = headers["Content-Security-Policy"]
    nonce = csp.split("'nonce-")[1].split("'")[0]
    assert f'<script nonce="{nonce}">' in page and f'<style nonce="{nonce}">' in page
    assert "default-src 'none'" in csp and "frame-ancestors 'none'" in csp
    assert headers["X-Content-Type-Options"] == "nosniff" and headers["X-Frame-Options"] == "DENY"
    assert served.request("/")[1]["Content-Security-Policy"] != csp  # a new nonce every time
    # No external asset, no HTML built from data, and the token is not in the page.
    for bad in (
        "http://",
        "https://",
        'src="//',
        "innerHTML",
        "outerHTML",
        "insertAdjacentHTML",
        "document.write",
        served.token,
    ):
        assert bad not in page, bad
    assert page.count("<script") == 1 and page.count("<style") == 1


def test_escaping_and_paths_outside_the_run_directory(embedded, served, tmp_path):
    hostile = fake_job(
        embedded,
        tmp_path,
        records={
            1: {"state": "failed", "attempts": 3, "worker": HOSTILE, "error": HOSTILE, "seconds": 1.5},
            2: {"state": "done", "attempts": 1, "worker": "w@host", "seconds": 0.5},
        },
    )
    code, job = served.json(f"/api/jobs/{hostile['id']}")
    assert code == 200 and job["frames"][0]["worker"] == HOSTILE and job["frames"][0]["error"] == HOSTILE  # as data
    code, _, raw = served.request(f"/api/jobs/{hostile['id']}")
    assert b"<img" not in raw and b"<script" not in raw and b"\\u003c" in raw  # not even raw in the JSON text
    # A job whose name climbs out of its run directory (a tampered record) is refused its files.
    outside = tmp_path / "secret"
    outside.mkdir()
    (outside / "passwords.0001.log").write_text("root:hunter2\n")
    climber = fake_job(
        embedded,
        tmp_path,
        job_id="climb-00000002",
        name="../../secret/passwords",
        frames=(1,),
        records={1: {"state": "done"}},
    )
    for what in ("log", "thumb.png"):
        code, err = served.json(f"/api/jobs/{climber['id']}/frames/1/{what}")
        assert code == 403 and "outside the output directory" in err["error"]
    # So is a symbolic link under the run directory that points elsewhere.
    log = RunDir(tmp_path / "out").frame_paths("shot", 2)["log"]
    log.parent.mkdir(parents=True)
    log.symlink_to(outside / "passwords.0001.log")
    code, err = served.json(f"/api/jobs/{hostile['id']}/frames/2/log")
    assert code == 403 and "hunter2" not in json.dumps(err)
    # Path tricks in the URL name no file at all.
    for path in (
        f"/api/jobs/{hostile['id']}/frames/..%2F..%2Fsecret/log",
        "/api/jobs/..%2F..%2Fetc/frames/1/log",
        f"/api/jobs/{hostile['id']}/frames/2/log/../../../../secret/passwords.log",
    ):
        code, _, body = served.request(path)
        assert code in (400, 403, 404) and b"hunter2" not in body, path


def test_the_thumbnail_of_a_finished_frame(embedded, served, tmp_path):
    from farmcoat.render.exr import write_exr
    from farmcoat.render.preview import tonemap

    job = fake_job(embedded, tmp_path, frames=(1, 2), records={1: {"state": "done", "attempts": 1}})
    h, w = 90, 320
    rgba = np.zeros((h, w, 4), np.float32)
    rgba[..., 0] = np.linspace(0, 1, w)[None, :]
    rgba[..., 1] = np.linspace(0, 1, h)[:, None]
    rgba[..., 3] = 1.0
    rgba[:, : w // 2, :] *= 0.5  # half transparent: over mid-grey, as the previews
    exr = RunDir(job["out_dir"]).frame_paths(job["name"], 1)["exr"]
    exr.parent.mkdir(parents=True)
    write_exr(exr, {"rgba": rgba}, half=False)
    code, headers, body = served.request(f"/api/jobs/{job['id']}/frames/1/thumb.png?v=1")
    assert code == 200 and headers["Content-Type"] == "image/png" and "max-age" in headers["Cache-Control"]
    thumb = png_of(body)
    assert thumb.shape == (45, 160, 3)  # fits 160 x 120, aspect kept
    want = np.asarray(Image.fromarray(tonemap(rgba)).resize((160, 45), Image.Resampling.BICUBIC))
    assert np.abs(thumb.astype(int) - want.astype(int)).mean() < 3
    assert served.request(f"/api/jobs/{job['id']}/frames/1/thumb.png?v=1")[2] == body  # cached, the same
    exr.write_bytes(b"not an exr")  # changed on disk: read again, and refused
    code, _, err = served.request(f"/api/jobs/{job['id']}/frames/1/thumb.png")
    assert code == 404 and b"not a readable image" in err


def test_a_broker_password_is_never_shown(tmp_path):
    farm = open_farm("redis://:s3cr%2Fet@127.0.0.1:9/0", tmp_path / "farm", patience=0.3)  # nothing listens on 9
    s = Served(farm)
    try:
        code, info = s.json("/api/farm")
        assert code == 200 and info["broker"] == "redis://:***@127.0.0.1:9/0"
        code, _, body = s.request("/api/jobs")
        assert code == 502 and b"unreachable" in body
        code, _, page = s.request("/")
        for text in (json.dumps(info), body, page):
            text = text if isinstance(text, str) else text.decode()
            assert "s3cr" not in text and "%2Fet" not in text
    finally:
        s.close()
        farm.close()


def _handler_threads() -> int:
    return sum("process_request_thread" in t.name for t in threading.enumerate())


def test_stalled_connections_are_bounded_and_closed_after_the_timeout(embedded):
    served = Served(embedded, timeout=0.5, max_connections=4)
    host, port = served.server.server_address[:2]
    assert host == "127.0.0.1"
    peak, stop = [0], threading.Event()

    def watch():  # the most connection threads seen at any time
        while not stop.wait(0.005):
            peak[0] = max(peak[0], _handler_threads())

    watcher = threading.Thread(target=watch, daemon=True)
    watcher.start()
    sockets = [socket.create_connection((host, port), timeout=5) for _ in range(36)]
    try:
        for s in sockets[::2]:  # half stall mid-request, half never send a byte
            s.sendall(b"GET /api/farm HTTP/1.1\r\nHost: 127.0.0.1\r\n")
        replies = {s: b"" for s in sockets}
        open_ = set(sockets)
        deadline = time.monotonic() + 20  # the test stops by itself: every socket must be closed by then
        while open_ and time.monotonic() < deadline:
            readable, _, _ = select.select(list(open_), [], [], 0.2)
            for s in readable:
                chunk = s.recv(4096)
                replies[s] += chunk
                if not chunk:  # closed by the dashboard
                    open_.discard(s)
        assert not open_, f"{len(open_)} of {len(sockets)} stalled sockets still open"
    finally:
        stop.set()
        watcher.join(5)
        for s in sockets:
            s.close()
    # At most 4 threads at once; a socket beyond them is answered 503 at once, one that got a
    # thread is closed, unanswered, once silent for the timeout (the rest waited in the backlog).
    busy = [r for r in replies.values() if r.startswith(b"HTTP/1.1 503 ")]
    assert 1 <= peak[0] <= 4 and busy, (peak, len(busy))
    assert all(b"too many connections" in r for r in busy)
    assert all(r == b"" for r in replies.values() if r not in busy)
    try:
        assert served.json("/api/farm")[0] == 200  # every slot was given back
    finally:
        served.close()


@pytest.mark.parametrize(
    "options, problem",
    [
        ({"timeout": 0}, "--timeout"),
        ({"timeout": -1.0}, "--timeout"),
        ({"timeout": float("nan")}, "--timeout"),
        ({"timeout": float("inf")}, "--timeout"),
        ({"timeout": "30"}, "--timeout"),
        ({"max_connections": 0}, "--max-connections"),
        ({"max_connections": True}, "--max-connections"),
        ({"max_connections": 2.5}, "--max-connections"),
    ],
)
def test_bad_timeout_or_connection_bound_is_one_line(embedded, options, problem):
    with pytest.raises(FarmcoatError, match=problem) as raised:
        make_server(embedded, port=0, **options)
    assert "\n" not in str(raised.value)


@pytest.mark.slow
def test_serve_prints_its_address_and_token_and_stops_on_ctrl_c(tmp_path):
    """What `farmcoat dashboard` runs: serve() in its own process, on a free port."""
    import signal
    import sys

    code = f"from farmcoat.farm.dashboard import serve\nserve(farm_dir={str(tmp_path / 'farm')!r}, port=0)\n"
    process = subprocess.Popen(
        [sys.executable, "-u", "-c", code], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=ROOT
    )
    try:
        lines = [process.stdout.readline() for _ in range(4)]
        assert lines[0].startswith("farmcoat dashboard of sqla+sqlite:///"), lines
        url = lines[1].split("open ", 1)[1].strip()
        base, _, fragment = url.partition("#token=")
        assert base.startswith("http://127.0.0.1:") and len(fragment) >= 24
        assert lines[2].strip() == f"token for cancel and retry: {fragment}"
        with urllib.request.urlopen(base + "api/jobs", timeout=30) as r:
            assert json.loads(r.read())["jobs"] == []
        process.send_signal(signal.SIGINT)
        assert process.wait(30) == 0
    finally:
        if process.poll() is None:
            process.kill()
            process.wait(10)


# -- workers ---------------------------------------------------------------------------------------------
def _faults(fail: Path, stall: Path | None = None, fail_frame: int = 2, stall_frame: int = 4) -> str:
    """Python run first in a worker: frame ``fail_frame`` fails while ``fail`` exists (disk full);
    frame ``stall_frame`` waits while ``stall`` exists (a long frame, to watch a job in progress)."""
    code = (
        f"import pathlib, time\nimport farmcoat.runner as p\n_run = p.compute_frame\n"
        f"def compute_frame(shot, frame, *a, **k):\n"
        f"    if frame == {fail_frame} and pathlib.Path({str(fail)!r}).exists():\n"
        f"        raise OSError('No space left on device')\n"
    )
    if stall is not None:
        code += (
            f"    while frame == {stall_frame} and pathlib.Path({str(stall)!r}).exists():\n        time.sleep(0.1)\n"
        )
    return code + "    return _run(shot, frame, *a, **k)\np.compute_frame = compute_frame\n"


@pytest.mark.slow
def test_json_of_a_job_a_worker_renders(tmp_path, warm_kernels):
    farm = FarmUnderTest(tmp_path, "sqlite")
    s = Served(farm.farm)
    try:
        flag = tmp_path / "disk-is-full"
        flag.write_text("x")
        worker = farm.start_worker("w", patch=_faults(flag))
        result = submit(make_job(tmp_path, frames="1-3"), max_attempts=1, farm=farm.farm)
        farm.wait_finished(result.job_id)
        code, job = s.json(f"/api/jobs/{result.job_id}")
        frames = {f["frame"]: f for f in job["frames"]}
        assert [frames[f]["state"] for f in (1, 2, 3)] == ["done", "failed", "done"]
        assert all(f["attempts"] == 1 and f["worker"] == worker.name for f in frames.values())
        assert frames[1]["thumb"] and not frames[2]["thumb"] and frames[1]["seconds"] > 0
        assert frames[2]["error"] == "OSError: No space left on device (after 1 attempts)"
        assert job["job"]["counts"]["failed"] == 1 and job["job"]["finished"]
        code, log = s.json(f"/api/jobs/{result.job_id}/frames/2/log")
        assert code == 200 and "No space left on device" in log["text"] and log["state"] == "failed"
        code, _, png = s.request(f"/api/jobs/{result.job_id}/frames/1/thumb.png")
        thumb = png_of(png)
        assert thumb.shape == (36, 48, 3) and thumb.std() > 5  # the rendered bird, not a blank
        flag.unlink()
        code, again = s.post(f"/api/jobs/{result.job_id}/retry", token=s.token)
        assert code == 200 and again["enqueued"] == [2]
        final = farm.wait_finished(result.job_id)
        assert final.frames[2]["state"] == "done"
    finally:
        s.close()
        farm.close()


# -- the page in Chromium ----------------------------------------------------------------------------------
class Chromium:
    """Headless Chromium driven with the DevTools protocol over a pipe (``--remote-debugging-pipe``:
    NUL-separated JSON on file descriptors 3 and 4), so no websocket client is needed."""

    def __init__(self, profile: Path, width: int = 1280, height: int = 760):
        profile.mkdir(parents=True)
        to_child_r, self._to_child = os.pipe()
        self._from_child, from_child_w = os.pipe()
        args = [
            str(CHROMIUM),
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--disable-extensions",
            "--hide-scrollbars",
            "--mute-audio",
            f"--user-data-dir={profile}",
            "--remote-debugging-pipe",
            "about:blank",
        ]
        self._stderr = tempfile.TemporaryFile()
        # /usr/bin/chromium is a shell script: bash puts the pipe ends on fds 3 and 4 and execs it.
        self.process = subprocess.Popen(
            ["bash", "-c", f'exec "$0" "$@" 3<&{to_child_r} 4>&{from_child_w}', *args],
            pass_fds=(to_child_r, from_child_w),
            stdout=subprocess.DEVNULL,
            stderr=self._stderr,
        )
        os.close(to_child_r)
        os.close(from_child_w)
        self._buffer, self._id = b"", 0
        target = self.call("Target.createTarget", url="about:blank")["targetId"]
        self.session = self.call("Target.attachToTarget", targetId=target, flatten=True)["sessionId"]
        self.page("Page.enable")
        self.page("Emulation.setDeviceMetricsOverride", width=width, height=height, deviceScaleFactor=1, mobile=False)

    def _message(self, timeout: float) -> dict:
        while b"\0" not in self._buffer:
            ready, _, _ = select.select([self._from_child], [], [], timeout)
            if not ready:
                raise TimeoutError("chromium did not answer")
            chunk = os.read(self._from_child, 1 << 20)
            if not chunk:
                self._stderr.seek(0)
                raise RuntimeError(f"chromium exited: {self._stderr.read().decode(errors='replace')[-3000:]}")
            self._buffer += chunk
        message, _, self._buffer = self._buffer.partition(b"\0")
        return json.loads(message)

    def call(self, method: str, session: str | None = None, timeout: float = 30, **params):
        self._id += 1
        message = {"id": self._id, "method": method, "params": params, **({"sessionId": session} if session else {})}
        os.write(self._to_child, json.dumps(message).encode() + b"\0")
        deadline = time.monotonic() + timeout
        while True:
            reply = self._message(max(deadline - time.monotonic(), 0.01))
            if reply.get("id") == self._id:  # anything else is an event: not needed here
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return reply.get("result", {})

    def page(self, method: str, **params):
        return self.call(method, session=self.session, **params)

    def js(self, expression: str):
        result = self.page("Runtime.evaluate", expression=expression, returnByValue=True, awaitPromise=True)
        if "exceptionDetails" in result:
            raise RuntimeError(f"{expression[:100]}: {result['exceptionDetails']}")
        return result["result"].get("value")

    def wait_for(self, expression: str, what: str, timeout: float = 60):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            value = self.js(expression)
            if value:
                return value
            time.sleep(0.2)
        raise AssertionError(f"timed out after {timeout} s waiting for {what} ({expression})")

    def click(self, selector: str) -> None:
        """A real mouse click (pressed and released) at the middle of the element."""
        where = self.js(
            f"(() => {{ const e = document.querySelector({json.dumps(selector)}); if (!e) return null; "
            f"e.scrollIntoView({{block: 'center'}}); const r = e.getBoundingClientRect(); "
            f"return [r.x + r.width / 2, r.y + r.height / 2]; }})()"
        )
        assert where, f"no element {selector} on the page"
        x, y = where
        for kind in ("mouseMoved", "mousePressed", "mouseReleased"):
            self.page("Input.dispatchMouseEvent", type=kind, x=x, y=y, button="left", clickCount=1)

    def screenshot(self, path: Path) -> np.ndarray:
        path.write_bytes(base64.b64decode(self.page("Page.captureScreenshot", format="png")["data"]))
        return np.asarray(Image.open(path).convert("RGB"))

    def close(self) -> None:
        try:
            self.call("Browser.close", timeout=10)
        except (RuntimeError, TimeoutError, OSError):
            pass
        try:
            self.process.wait(15)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait(15)
        os.close(self._to_child)
        os.close(self._from_child)
        self._stderr.close()


@pytest.fixture
def chromium(tmp_path):
    browser = Chromium(tmp_path / "chromium-profile")
    yield browser
    browser.close()


def _cell(frame: int, what: str = "") -> str:
    return f"document.querySelector('.cell[data-frame=\"{frame}\"]'){what}"


def _rect(browser: Chromium, selector: str) -> list:
    return browser.js(
        f"(() => {{ const r = document.querySelector({json.dumps(selector)})"
        f".getBoundingClientRect(); return [r.x, r.y, r.width, r.height]; }})()"
    )


def _colour_at(image: np.ndarray, browser: Chromium, selector: str) -> np.ndarray:
    """The median colour of an element's lower edge in a screenshot (its padding: no text, no image)."""
    x, y, w, h = _rect(browser, selector)
    patch = image[int(y + h - 6) : int(y + h - 3), int(x + 8) : int(x + w - 8)]
    return np.median(patch.reshape(-1, 3), axis=0)


@pytest.mark.slow
@needs_chromium
def test_hostile_text_stays_text_in_the_page(embedded, served, tmp_path, chromium):
    job = fake_job(
        embedded,
        tmp_path,
        records={1: {"state": "failed", "attempts": 3, "worker": HOSTILE, "error": HOSTILE, "seconds": 2.0}},
    )
    chromium.page("Page.navigate", url=f"{served.base}#job={job['id']}&frame=1")
    chromium.wait_for(_cell(1, "?.dataset.state === 'failed'"), "the failed frame")
    chromium.wait_for("document.getElementById('logerror').textContent.length > 0", "the frame's error")
    assert chromium.js(_cell(1, ".querySelector('.w').textContent")) == HOSTILE
    assert chromium.js("document.getElementById('logerror').textContent") == HOSTILE
    assert chromium.js("window.__pwned === undefined")  # no markup of the record ran
    assert chromium.js("document.querySelectorAll('script').length") == 1
    assert chromium.js("document.querySelectorAll('img[src=\"x\"]').length") == 0
    image = chromium.screenshot(tmp_path / "dashboard-hostile.png")
    assert image.std() > 10
    # No token in the address: Cancel asks for it and changes nothing.
    chromium.click("#cancel")
    chromium.wait_for("document.getElementById('message').textContent.includes('paste the token')", "the ask")
    assert not embedded.store.get_job(job["id"])["cancelled"]
    assert embedded.store.frames(job["id"])[2]["state"] == "queued"


@pytest.mark.slow
@needs_chromium
def test_the_page_in_chromium_progress_failed_log_and_cancel(tmp_path, warm_kernels, chromium):
    """A worker renders frames 1-2, fails 3 and is held on 4 while the page is watched; the log of 3
    is opened with a click, then Cancel is clicked: frames 5-8 are dropped and never rendered."""
    farm = FarmUnderTest(tmp_path, "sqlite")
    s = Served(farm.farm)
    shots = tmp_path / "screenshots"
    shots.mkdir()
    try:
        fail, stall = tmp_path / "disk-is-full", tmp_path / "frame-4-is-long"
        fail.write_text("x")
        stall.write_text("x")
        worker = farm.start_worker("w", patch=_faults(fail, stall, fail_frame=3, stall_frame=4))
        job_path = make_job(tmp_path, name="wingfold", frames="1-8")
        result = submit(job_path, max_attempts=1, overrides={"render.width": 128, "render.height": 96}, farm=farm.farm)
        jid = result.job_id
        farm.wait(lambda: farm.frames(jid)[4]["state"] == "running", "frame 4 to be held running")

        # 1. A job in progress: the page opened with the token in its fragment, updated in place.
        chromium.page("Page.navigate", url=s.server.url)
        chromium.wait_for(f"document.querySelector('.job.sel')?.dataset.job === '{jid}'", "the job selected")
        chromium.wait_for(
            _cell(4, "?.dataset.state === 'running'") + " && " + _cell(3, "?.dataset.state === 'failed'"),
            "frames 3 and 4 failed and running",
        )
        chromium.wait_for(
            " && ".join(_cell(f, ".querySelector('img').naturalWidth > 0") for f in (1, 2)),
            "the thumbnails of frames 1 and 2",
        )
        chromium.js("document.activeElement && document.activeElement.blur()")
        assert chromium.js("location.hash").find("token") < 0  # the token left the address bar
        assert chromium.js(_cell(1, ".querySelector('.w').textContent")) == worker.name
        assert chromium.js(_cell(2, ".dataset.state")) == "done"
        assert [chromium.js(_cell(f, ".dataset.state")) for f in range(5, 9)] == ["queued"] * 4
        assert "running" in chromium.js(_cell(4, ".textContent"))
        chromium.js("window.__gridFirst = document.getElementById('grid').firstElementChild")  # to see it kept
        progress = chromium.screenshot(shots / "dashboard.png")
        done_colour = _colour_at(progress, chromium, '.cell[data-frame="2"]')
        failed_colour = _colour_at(progress, chromium, '.cell[data-frame="3"]')
        running_colour = _colour_at(progress, chromium, '.cell[data-frame="4"]')
        assert done_colour[1] > done_colour[0] + 40, done_colour  # green
        assert failed_colour[0] > failed_colour[1] + 60, failed_colour  # red
        assert running_colour[2] > running_colour[0] + 80, running_colour  # blue
        x, y, w, h = _rect(chromium, '.cell[data-frame="1"] img')
        assert w > 60 and h > 40
        thumb = progress[int(y) + 2 : int(y + h) - 2, int(x) + 2 : int(x + w) - 2]
        assert thumb.size and thumb.std() > 5  # a picture, not a flat cell

        # 2. A failed frame's log, opened by clicking its cell.
        chromium.click('.cell[data-frame="3"]')
        chromium.wait_for(
            "document.getElementById('log').textContent.includes('No space left on device')", "frame 3's log"
        )
        assert chromium.js("location.hash") == f"#job={jid}&frame=3"
        assert "failed, attempts 1" in chromium.js("document.getElementById('loginfo').textContent")
        assert "OSError: No space left on device" in chromium.js("document.getElementById('logerror').textContent")
        assert chromium.js("window.__gridFirst === document.getElementById('grid').firstElementChild")  # no reload
        failed_log = chromium.screenshot(shots / "dashboard-failed-log.png")
        assert failed_log.std() > 10

        # 3. Cancel, clicked: the queued frames are cancelled at once, the running one finishes.
        chromium.click("#cancel")
        chromium.wait_for("document.getElementById('message').textContent.startsWith('cancelled')", "the cancel")
        chromium.wait_for(
            " && ".join(_cell(f, ".dataset.state === 'cancelled'") for f in range(5, 9)),
            "frames 5-8 cancelled on the page",
        )
        chromium.wait_for("document.querySelector('.job.sel .badge')?.textContent === 'cancelled'", "the job's badge")
        assert chromium.js("document.getElementById('cancel').disabled")
        assert chromium.js("document.getElementById('message').textContent") == "cancelled 5 frames"  # 4 to 8
        records = farm.frames(jid)
        assert [records[f]["state"] for f in range(5, 9)] == ["cancelled"] * 4
        assert farm.farm.store.get_job(jid)["cancelled"]
        stall.unlink()  # frame 4, being rendered when cancelled, finishes and is kept
        farm.wait(lambda: farm.frames(jid)[4]["state"] == "done", "frame 4 to finish")
        farm.wait(lambda: worker.text().count("skipped") >= 4, "the worker to drop the messages of frames 5-8")
        chromium.wait_for(
            _cell(4, ".dataset.state === 'done'") + " && " + _cell(4, ".querySelector('img').naturalWidth > 0"),
            "frame 4 done on the page",
        )
        chromium.click('.cell[data-frame="8"]')
        chromium.wait_for("document.getElementById('log').textContent.includes('no log yet')", "frame 8 has no log")
        cancelled = chromium.screenshot(shots / "dashboard-cancelled.png")
        cancelled_colour = _colour_at(cancelled, chromium, '.cell[data-frame="6"]')
        assert np.abs(cancelled_colour - failed_colour).sum() > 60 and cancelled_colour.max() < 90  # dark slate
        out = RunDir(load_job(job_path).output)
        rendered = sorted(f for f in range(1, 9) if out.frame_paths("wingfold", f)["exr"].exists())
        assert rendered == [1, 2, 4]
        if os.environ.get("FARMCOAT_DASHBOARD_SHOTS"):  # to refresh docs/dashboard*.png
            for png in shots.iterdir():
                shutil.copy(png, Path(os.environ["FARMCOAT_DASHBOARD_SHOTS"]) / png.name)
    finally:
        s.close()
        farm.close()
