"""A live page of the farm: ``farmcoat dashboard`` (Flower sees nothing of the embedded SQLite broker).

One threaded stdlib HTTP server, one self-contained HTML page (inline script and style, no external
asset) that polls the JSON below every 1.5 s and updates its grid in place::

    GET  /                                       the page
    GET  /api/farm                               {"broker" (no password), "farm_dir", "kind"}
    GET  /api/jobs                               [job summary: id, name, frames, counts, percent, cancelled, ...]
    GET  /api/jobs/JOB                           {"job": summary, "frames": [{frame, state, attempts, worker, ...}]}
    GET  /api/jobs/JOB/frames/N/log              {"frame", "state", "text"} (the last 256 KiB of the log)
    GET  /api/jobs/JOB/frames/N/thumb.png        a PNG thumbnail of a finished frame's EXR
    POST /api/jobs/JOB/cancel                    {"cancelled": [frames]}              token required
    POST /api/jobs/JOB/retry   (all=1: cancelled too)  {"enqueued": [frames]}         token required

Safety: it binds 127.0.0.1 unless told otherwise, and on a loopback address answers only requests
whose Host is a loopback name (a DNS-rebinding page cannot read it). It serves at most
``max_connections`` connections at once (a thread each; more are answered 503 and closed) and
closes one that sends nothing for ``timeout`` seconds, so stalled sockets cannot pile up threads.
Cancel and retry need the random token printed on start, as the ``X-Farmcoat-Token`` header or a
``token`` form field, compared in constant time; a cross-site Origin is refused. The page builds
its DOM with ``textContent`` only and is served with a nonce Content-Security-Policy; files are
read only at the paths the run directory gives (:class:`farmcoat.rundir.RunDir`), checked to
resolve inside it; the broker URL and errors are shown without its password.

Reads go through the farm's public functions (:func:`~farmcoat.farm.submit.status`, ``logs``,
``cancel``, ``retry``, the store's ``job`` and ``frames``), so the page shows what ``farmcoat
status`` shows, and listing the jobs puts back expired frames as ``status`` does.
"""

from __future__ import annotations

import hmac
import io
import ipaddress
import json
import logging
import math
import re
import secrets
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from urllib.parse import parse_qs, unquote, urlsplit

from ..errors import EnvironmentFailure, FarmcoatError
from .app import Farm
from .submit import cancel, logs, open_farm, retry, status

log = logging.getLogger(__name__)

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8025
#: Seconds a connection may send nothing (mid-request or between keep-alive requests) before it is closed.
DEFAULT_TIMEOUT = 30.0
#: Connections served at once (a thread each); the page needs a few per open browser tab.
DEFAULT_MAX_CONNECTIONS = 64
TOKEN_HEADER = "X-Farmcoat-Token"
#: The longest tail of a frame's log the page is sent.
LOG_TAIL = 256 * 1024
#: Thumbnails fit in this box (pixels).
THUMB_BOX = (160, 120)
_MAX_BODY = 64 * 1024
_FRAME = re.compile(r"-?\d{1,9}")
_LOOPBACK_NAMES = {"localhost", "localhost.", "ip6-localhost"}
_ROUTES = [
    ("GET", re.compile(r"/"), "page"),
    ("GET", re.compile(r"/api/farm"), "farm"),
    ("GET", re.compile(r"/api/jobs"), "jobs"),
    ("GET", re.compile(r"/api/jobs/(?P<job>[^/]+)"), "job"),
    ("GET", re.compile(r"/api/jobs/(?P<job>[^/]+)/frames/(?P<frame>[^/]+)/log"), "log"),
    ("GET", re.compile(r"/api/jobs/(?P<job>[^/]+)/frames/(?P<frame>[^/]+)/thumb\.png"), "thumb"),
    ("POST", re.compile(r"/api/jobs/(?P<job>[^/]+)/cancel"), "cancel"),
    ("POST", re.compile(r"/api/jobs/(?P<job>[^/]+)/retry"), "retry"),
]


@dataclass
class Response:
    """What the dashboard answers: a status, a content type, a body and extra headers."""

    status: int
    content_type: str
    body: bytes
    headers: dict = field(default_factory=dict)

    def json(self):
        return json.loads(self.body)


class HttpError(Exception):
    def __init__(self, status: int, message: str):
        super().__init__(message)
        self.status = status


def _json(data, status: int = 200) -> Response:
    text = json.dumps(data, allow_nan=False, default=str)
    # No markup character appears raw, so even a client that sniffed the JSON as HTML would find none.
    body = text.replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026").encode()
    return Response(status, "application/json; charset=utf-8", body)


def is_loopback(host: str) -> bool:
    """Whether ``host`` (a bind address or a Host header's name) names this machine only."""
    host = host.strip("[]").lower()
    if host in _LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _host_name(host_header: str) -> str:
    """The name part of a Host header (``[::1]:8025`` -> ``::1``, ``localhost:80`` -> ``localhost``)."""
    h = host_header.strip()
    if h.startswith("["):
        return h[1 : h.find("]")] if "]" in h else h
    return h.rsplit(":", 1)[0] if h.count(":") == 1 else h


class Dashboard:
    """The dashboard of ``farm`` as a plain function of a request: :meth:`respond`.

    ``token``: the secret that cancel and retry need (a random one when None); ``host``: the
    address the server binds, which decides whether only loopback Host headers are answered.
    """

    def __init__(self, farm: Farm, token: str | None = None, host: str = DEFAULT_HOST):
        if token is not None and (not isinstance(token, str) or len(token) < 8):
            raise FarmcoatError("--token: must be at least 8 characters")
        self.farm = farm
        self.token = token or secrets.token_urlsafe(24)
        self.host = host
        self.loopback_only = is_loopback(host)
        self._thumbs: OrderedDict = OrderedDict()
        self._thumb_lock = threading.Lock()
        self._write_lock = threading.Lock()

    # -- the request ---------------------------------------------------------------------------------
    def respond(self, method: str, target: str, headers=None, body: bytes = b"") -> Response:
        """The response to ``method target`` (``target``: path and query) with ``headers`` (a mapping,
        case-insensitive names) and ``body``."""
        headers = {str(k).lower(): str(v) for k, v in (headers or {}).items()}
        try:
            response = self._route(method.upper(), target, headers, body)
        except HttpError as exc:
            response = _json({"error": self.farm.config.scrub(str(exc))}, exc.status)
        except EnvironmentFailure as exc:  # the broker or the state store is unreachable
            response = _json({"error": self.farm.config.scrub(str(exc))}, 502)
        except FarmcoatError as exc:
            text = self.farm.config.scrub(str(exc))
            code = 404 if "unknown job" in text or "no frame" in text or "no log yet" in text else 400
            response = _json({"error": text}, code)
        except Exception as exc:  # noqa: BLE001 (one bad request must not stop the page)
            log.exception("dashboard: %s %s", method, target[:200])
            response = _json({"error": self.farm.config.scrub(f"{type(exc).__name__}: {exc}")}, 500)
        response.headers.setdefault("Cache-Control", "no-store")
        response.headers.update(
            {
                "X-Content-Type-Options": "nosniff",
                "X-Frame-Options": "DENY",
                "Referrer-Policy": "no-referrer",
                "Cross-Origin-Resource-Policy": "same-origin",
            }
        )
        return response

    def _route(self, method: str, target: str, headers: dict, body: bytes) -> Response:
        if self.loopback_only and not is_loopback(_host_name(headers.get("host", ""))):
            raise HttpError(403, "this dashboard answers only http://127.0.0.1 or http://localhost (Host refused)")
        parts = urlsplit(target)
        path = parts.path.rstrip("/") or "/"
        query = {k: v[-1] for k, v in parse_qs(parts.query).items()}
        allowed = []
        for verb, pattern, name in _ROUTES:
            match = pattern.fullmatch(path)
            if match:
                if verb == method:
                    args = {k: unquote(v) for k, v in match.groupdict().items()}
                    if method == "POST":
                        form = self._authorise(headers, body)
                        return getattr(self, f"_{name}")(**args, form=form)
                    return getattr(self, f"_{name}")(**args, query=query)
                allowed.append(verb)
        if allowed:
            return Response(405, "text/plain; charset=utf-8", b"method not allowed\n", {"Allow": ", ".join(allowed)})
        raise HttpError(404, "no such page")

    def _authorise(self, headers: dict, body: bytes) -> dict:
        """The form fields of a mutating request that carries the token; 403 otherwise."""
        origin = headers.get("origin")
        if origin and origin != "null":
            if urlsplit(origin).netloc.lower() != headers.get("host", "").lower():
                raise HttpError(403, "cross-site request refused")
        if len(body) > _MAX_BODY:
            raise HttpError(413, "request too large")
        form: dict = {}
        ctype = headers.get("content-type", "").split(";")[0].strip().lower()
        text = body.decode("utf-8", errors="replace")
        if ctype == "application/x-www-form-urlencoded":
            form = {k: v[-1] for k, v in parse_qs(text).items()}
        elif ctype == "application/json" and text.strip():
            try:
                data = json.loads(text)
            except ValueError:
                raise HttpError(400, "body: not JSON") from None
            form = data if isinstance(data, dict) else {}
        given = headers.get(TOKEN_HEADER.lower()) or form.get("token") or ""
        if not isinstance(given, str) or not hmac.compare_digest(given.encode(), self.token.encode()):
            raise HttpError(403, f"cancel and retry need the dashboard's token ({TOKEN_HEADER} header or token field)")
        return form

    # -- reads ---------------------------------------------------------------------------------------
    def _page(self, query) -> Response:
        nonce = secrets.token_urlsafe(16)
        csp = (
            f"default-src 'none'; script-src 'nonce-{nonce}'; style-src 'nonce-{nonce}'; img-src 'self'; "
            "connect-src 'self'; base-uri 'none'; form-action 'none'; frame-ancestors 'none'"
        )
        body = PAGE.replace("__NONCE__", nonce).encode()
        return Response(200, "text/html; charset=utf-8", body, {"Content-Security-Policy": csp})

    def _farm(self, query) -> Response:
        config = self.farm.config
        return _json({"broker": config.shown, "farm_dir": str(config.farm_dir), "kind": config.kind})

    def _summary(self, st) -> dict:
        job, counts = st.job, st.counts()
        total = len(st.frames)
        return {
            "id": job["id"],
            "name": job.get("name"),
            "job_file": job.get("job_file"),
            "out_dir": job.get("out_dir"),
            "frames": total,
            "counts": counts,
            "percent": round(100 * counts.get("done", 0) / max(total, 1), 1),
            "finished": st.finished,
            "cancelled": bool(job.get("cancelled")),
            "priority": job.get("priority"),
            "queue": job.get("queue"),
            "chunk": job.get("chunk"),
            "max_attempts": job.get("max_attempts"),
            "submitted": job.get("submitted"),
        }

    def _jobs(self, query) -> Response:
        statuses = status(farm=self.farm)
        return _json({"now": _now(statuses), "jobs": [self._summary(s) for s in statuses]})

    def _job(self, job, query) -> Response:
        st = status(job, farm=self.farm)
        frames = st[0].frames
        scrub = self.farm.config.scrub
        rows = []
        for f, r in sorted(frames.items()):
            finished = r.get("state") == "done"
            rows.append(
                {
                    "frame": f,
                    "state": r.get("state"),
                    "attempts": r.get("attempts", 0),
                    "worker": r.get("worker"),
                    "seconds": r.get("seconds"),
                    "started_at": r.get("started_at"),
                    "finished_at": r.get("finished_at"),
                    "queued_at": r.get("queued_at"),
                    "error": scrub(r["error"]) if r.get("error") else None,
                    "note": scrub(r["note"]) if r.get("note") else None,
                    "requeued": r.get("requeued", 0),
                    "skipped": bool(r.get("skipped")),
                    "thumb": finished,
                }
            )
        return _json({"now": _now(st), "job": self._summary(st[0]), "frames": rows})

    def _frame_of(self, job: str, frame: str) -> tuple[dict, int, dict]:
        """The job record, the frame number and its output paths, each checked (inside the run directory)."""
        from ..rundir import RunDir

        record = self.farm.store.job(job)
        if not _FRAME.fullmatch(frame):
            raise HttpError(400, f"frame {frame[:20]!r}: not a frame number")
        number = int(frame)
        if number not in record["frames"]:
            raise HttpError(404, f"job {record['id']}: no frame {number}")
        try:
            paths = RunDir(record["out_dir"]).checked_frame_paths(record["name"], number, f"job {record['id']}")
        except (FarmcoatError, OSError, ValueError, TypeError) as exc:
            raise HttpError(403, f"refused: {exc}") from None
        return record, number, paths

    def _log(self, job, frame, query) -> Response:
        record, number, _ = self._frame_of(job, frame)
        text = logs(record["id"], number, farm=self.farm)
        truncated = len(text) > LOG_TAIL
        rec = self.farm.store.frames(record["id"]).get(number, {})
        return _json(
            {
                "frame": number,
                "state": rec.get("state"),
                "truncated": truncated,
                "text": self.farm.config.scrub(text[-LOG_TAIL:] if truncated else text),
            }
        )

    def _thumb(self, job, frame, query) -> Response:
        _, number, paths = self._frame_of(job, frame)
        exr = paths["exr"]
        try:
            stat = exr.stat()
        except OSError:
            raise HttpError(404, f"frame {number}: no image yet") from None
        key = (str(exr), stat.st_mtime_ns, stat.st_size)
        with self._thumb_lock:
            png = self._thumbs.get(key)
            if png is not None:
                self._thumbs.move_to_end(key)
        if png is None:
            png = thumbnail_png(exr)
            with self._thumb_lock:
                self._thumbs[key] = png
                while len(self._thumbs) > 512:
                    self._thumbs.popitem(last=False)
        cache = "private, max-age=3600" if "v" in query else "no-store"
        return Response(200, "image/png", png, {"Cache-Control": cache})

    # -- writes --------------------------------------------------------------------------------------
    def _cancel(self, job, form) -> Response:
        with self._write_lock:
            frames = cancel(job, farm=self.farm)
        log.warning("dashboard: job %s cancelled (%d frames)", job, len(frames))
        return _json({"job": job, "cancelled": frames})

    def _retry(self, job, form) -> Response:
        everything = str(form.get("all", "")).lower() in ("1", "true", "yes", "on")
        with self._write_lock:
            frames = retry(job, failed_only=not everything, farm=self.farm)
        log.warning("dashboard: job %s: %d frames enqueued again", job, len(frames))
        return _json({"job": job, "enqueued": frames})


def _now(statuses) -> float:
    """The farm's clock now (frames are stamped with it), as the statuses measured it."""
    return time.time() + float(getattr(statuses[0], "clock_offset", 0.0) if statuses else 0.0)


def thumbnail_png(exr: Path, box: tuple[int, int] = THUMB_BOX) -> bytes:
    """A frame's EXR tone-mapped as the previews are (:mod:`farmcoat.render.preview`: over mid-grey,
    sRGB), shrunk to fit ``box``, encoded as PNG in memory."""
    from PIL import Image

    from ..render.preview import read_rgba, tonemap

    try:
        image = Image.fromarray(tonemap(read_rgba(exr)))
    except Exception as exc:  # noqa: BLE001 (a half-written or foreign file: say so, do not crash)
        why = str(exc).rpartition(": ")[2] if isinstance(exc, FarmcoatError) else type(exc).__name__
        raise HttpError(404, f"{exr.name}: not a readable image ({why})") from None
    image.thumbnail(box)
    out = io.BytesIO()
    image.save(out, format="PNG")
    return out.getvalue()


# -- the server --------------------------------------------------------------------------------------------
class _Handler(BaseHTTPRequestHandler):
    server: DashboardServer
    protocol_version = "HTTP/1.1"
    server_version = "farmcoat-dashboard"
    sys_version = ""

    def setup(self) -> None:
        self.timeout = self.server.connection_timeout  # the socket's: a silent client is dropped
        super().setup()

    def _serve(self, method: str) -> None:
        length = self.headers.get("Content-Length", "0")
        try:
            size = int(length)
        except ValueError:
            size = -1
        if size < 0 or size > _MAX_BODY:
            response = _json({"error": "request too large"}, 413)
            self.close_connection = True
        else:
            body = self.rfile.read(size) if size else b""
            response = self.server.dashboard.respond(method, self.path, dict(self.headers.items()), body)
        self.send_response(response.status)
        self.send_header("Content-Type", response.content_type)
        self.send_header("Content-Length", str(len(response.body)))
        for k, v in response.headers.items():
            self.send_header(k, v)
        self.end_headers()
        if method != "HEAD":
            self.wfile.write(response.body)

    def do_GET(self) -> None:  # noqa: N802 (http.server's names)
        self._serve("GET")

    def do_POST(self) -> None:  # noqa: N802
        self._serve("POST")

    def log_message(self, format, *args) -> None:  # noqa: A002 (the polls would flood the terminal)
        log.debug("%s " + format, self.address_string(), *args)


class DashboardServer(ThreadingHTTPServer):
    """A threaded HTTP server for a :class:`Dashboard`; :attr:`url` (with the token in its fragment).
    A thread per connection, at most ``max_connections`` of them, each closed after ``timeout``
    seconds without a byte from its client."""

    daemon_threads = True

    def __init__(
        self,
        dashboard: Dashboard,
        host: str,
        port: int,
        timeout: float = DEFAULT_TIMEOUT,
        max_connections: int = DEFAULT_MAX_CONNECTIONS,
    ):
        if ":" in host:
            import socket

            self.address_family = socket.AF_INET6
        super().__init__((host, port), _Handler)
        self.dashboard = dashboard
        self.connection_timeout = timeout
        self._slots = threading.BoundedSemaphore(max_connections)

    def process_request(self, request, client_address) -> None:
        """A thread for the connection when a slot is free, else a 503 and the connection closed."""
        if not self._slots.acquire(blocking=False):
            _refuse_busy(request)
            self.shutdown_request(request)
            return
        try:
            super().process_request(request, client_address)
        except BaseException:
            self._slots.release()  # no thread started: nothing else gives it back
            raise

    def process_request_thread(self, request, client_address) -> None:
        try:
            super().process_request_thread(request, client_address)
        finally:
            self._slots.release()

    @property
    def base_url(self) -> str:
        host, port = str(self.server_address[0]), int(self.server_address[1])
        shown = f"[{host}]" if ":" in host else host
        if shown in ("0.0.0.0", "[::]"):
            shown = "127.0.0.1"
        return f"http://{shown}:{port}/"

    @property
    def url(self) -> str:
        """The page's address with the token after ``#`` (never sent to the server, so never logged)."""
        return f"{self.base_url}#token={self.dashboard.token}"


def _refuse_busy(request) -> None:
    """Answer 503 on a connection no thread is left for, without waiting on its client."""
    body = b'{"error": "too many connections to the dashboard"}'
    head = f"HTTP/1.1 503 Service Unavailable\r\nContent-Type: application/json\r\nContent-Length: {len(body)}\r\n"
    try:
        request.setblocking(False)  # the accepting thread never blocks on a client that does not read
        request.send(head.encode() + b"Connection: close\r\n\r\n" + body)
    except OSError:
        pass  # gone already, or its buffer is full: it is closed all the same


def make_server(
    farm: Farm | None = None,
    broker=None,
    farm_dir=None,
    host: str = DEFAULT_HOST,
    port: int = DEFAULT_PORT,
    token: str | None = None,
    timeout: float = DEFAULT_TIMEOUT,
    max_connections: int = DEFAULT_MAX_CONNECTIONS,
) -> DashboardServer:
    """A dashboard server for ``farm`` (else the farm of ``broker`` / ``farm_dir``), bound but not yet
    serving (call ``serve_forever``, in a thread for tests; ``port=0`` picks a free port).
    ``timeout``: seconds a connection may stay silent; ``max_connections``: served at once."""
    if not isinstance(port, int) or isinstance(port, bool) or not 0 <= port <= 65535:
        raise FarmcoatError(f"--port: must be a port number from 0 to 65535 (got {port!r})")
    if isinstance(timeout, bool) or not isinstance(timeout, (int, float)) or not 0 < timeout < math.inf:
        raise FarmcoatError(f"--timeout: must be a number of seconds > 0 (got {timeout!r})")
    if isinstance(max_connections, bool) or not isinstance(max_connections, int) or max_connections < 1:
        raise FarmcoatError(f"--max-connections: must be a whole number >= 1 (got {max_connections!r})")
    farm = farm or open_farm(broker, farm_dir)
    try:
        return DashboardServer(Dashboard(farm, token, host), host, port, float(timeout), max_connections)
    except OSError as exc:
        raise FarmcoatError(f"--port: cannot listen on {host}:{port} ({exc.strerror or exc})") from None


def serve(
    broker=None,
    farm_dir=None,
    host: str = DEFAULT_HOST,
    port: int = DEFAULT_PORT,
    token: str | None = None,
    echo=print,
    timeout: float = DEFAULT_TIMEOUT,
    max_connections: int = DEFAULT_MAX_CONNECTIONS,
) -> None:
    """Serve the dashboard of a farm until interrupted; prints its address and the token that cancel
    and retry need (a random one unless ``token`` is given). ``timeout``, ``max_connections``: see
    :func:`make_server`."""
    server = make_server(
        broker=broker,
        farm_dir=farm_dir,
        host=host,
        port=port,
        token=token,
        timeout=timeout,
        max_connections=max_connections,
    )
    farm = server.dashboard.farm
    echo(f"farmcoat dashboard of {farm.config.shown} ({farm.config.farm_dir})")
    echo(f"  open {server.url}")
    echo(f"  token for cancel and retry: {server.dashboard.token}")
    if not server.dashboard.loopback_only:
        echo(
            f"  warning: listening on {host}: anyone who can reach it sees the farm (cancel and retry still "
            f"need the token; the page is plain HTTP)"
        )
    echo("  Ctrl-C stops it")
    try:
        server.serve_forever(poll_interval=0.5)
    except KeyboardInterrupt:
        pass
    finally:
        server.server_close()
        farm.close()


# -- the page ------------------------------------------------------------------------------------------------
PAGE = r"""<!doctype html>
<html lang="en"><head><meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>farmcoat farm</title>
<style nonce="__NONCE__">
:root { --bg:#15171c; --panel:#1e2129; --line:#2e323d; --ink:#e4e6eb; --dim:#8b909c;
  --queued:#5b6170; --running:#2f7de1; --retrying:#e08a1e; --requeued:#9b59d0; --done:#2e9e5b;
  --failed:#d64545; --cancelled:#3a3f4b; }
* { box-sizing:border-box; }
body { margin:0; font:13px/1.4 system-ui, sans-serif; background:var(--bg); color:var(--ink); }
header { display:flex; gap:16px; align-items:center; padding:10px 16px; background:var(--panel);
  border-bottom:1px solid var(--line); }
header > * { flex:none; }
#broker { flex:1 1 auto; min-width:0; overflow:hidden; text-overflow:ellipsis; white-space:nowrap; }
header h1 { font-size:16px; margin:0; }
.dim { color:var(--dim); }
#conn.bad { color:var(--failed); font-weight:bold; }
#tokenbox { display:flex; gap:6px; align-items:center; }
input { background:var(--bg); color:var(--ink); border:1px solid var(--line); border-radius:4px; padding:3px 6px; }
main { display:grid; grid-template-columns:320px 1fr; gap:12px; padding:12px 16px; }
section { background:var(--panel); border:1px solid var(--line); border-radius:6px; padding:10px; min-width:0; }
h2 { font-size:14px; margin:0 0 8px; }
.job { padding:6px 8px; border-radius:4px; cursor:pointer; border:1px solid transparent; margin-bottom:4px; }
.job:hover { background:#262a34; }
.job.sel { border-color:var(--running); background:#232836; }
.job .id { font-weight:600; overflow-wrap:anywhere; }
.bar { height:6px; background:var(--queued); border-radius:3px; overflow:hidden; display:flex; margin:4px 0 2px; }
.bar span { display:block; height:100%; }
.badge { display:inline-block; padding:0 6px; border-radius:8px; font-size:11px; background:var(--cancelled);
  margin-left:4px; }
.badge.done { background:var(--done); } .badge.failed { background:var(--failed); }
button { background:#2a2f3a; color:var(--ink); border:1px solid var(--line); border-radius:4px; padding:5px 10px;
  cursor:pointer; font:inherit; }
button:hover { background:#343a47; } button.danger { border-color:var(--failed); }
button:disabled { opacity:.4; cursor:default; }
#actions { display:flex; gap:8px; margin:8px 0; align-items:center; flex-wrap:wrap; }
#message { color:var(--dim); } #message.err { color:var(--failed); }
#meta { color:var(--dim); overflow-wrap:anywhere; }
#grid { display:grid; grid-template-columns:repeat(auto-fill, minmax(112px, 1fr)); gap:6px; margin-top:8px; }
.cell { position:relative; border-radius:4px; padding:4px 6px 5px; cursor:pointer; min-height:64px; overflow:hidden;
  background:var(--queued); border:2px solid transparent; }
.cell.sel { border-color:#fff; }
.cell img { display:block; width:100%; height:auto; border-radius:2px; margin:3px 0 2px; }
.cell img[hidden] { display:none; }
.cell .n { font-weight:700; } .cell .st { float:right; font-size:11px; opacity:.9; }
.cell .w, .cell .t { font-size:11px; opacity:.85; white-space:nowrap; overflow:hidden; text-overflow:ellipsis; }
.s-queued { background:var(--queued); } .s-running { background:var(--running); }
.s-retrying { background:var(--retrying); } .s-requeued { background:var(--requeued); }
.s-done { background:var(--done); } .s-failed { background:var(--failed); }
.s-cancelled { background:var(--cancelled); color:#aab; }
.s-running .st::before { content:"\25CF "; animation:pulse 1s infinite alternate; }
@keyframes pulse { from { opacity:1; } to { opacity:.2; } }
#legend { display:flex; gap:10px; flex-wrap:wrap; font-size:11px; color:var(--dim); }
#legend i { display:inline-block; width:10px; height:10px; border-radius:2px; margin-right:4px; vertical-align:-1px; }
#logpanel { margin-top:12px; display:none; } #logpanel.open { display:block; }
#loghead { display:flex; gap:12px; align-items:baseline; flex-wrap:wrap; }
#logerror { color:var(--failed); }
pre#log { background:#0f1115; border:1px solid var(--line); border-radius:4px; padding:8px; max-height:320px;
  overflow:auto; white-space:pre-wrap; word-break:break-word; font:12px/1.35 ui-monospace, monospace; margin:6px 0 0; }
#empty { color:var(--dim); }
</style></head>
<body>
<header>
  <h1>farmcoat farm</h1>
  <span id="broker" class="dim"></span>
  <span id="conn" class="dim">connecting…</span>
  <label id="tokenbox" class="dim">token <input id="token" type="password" size="14" autocomplete="off"
    placeholder="printed on start"></label>
</header>
<main>
  <section><h2>Jobs</h2><div id="jobs"><div id="empty">no jobs submitted to this farm</div></div></section>
  <section id="detail">
    <h2 id="jobtitle">no job selected</h2>
    <div id="meta"></div>
    <div id="actions">
      <button id="cancel" class="danger" disabled>Cancel job</button>
      <button id="retry" disabled>Retry failed</button>
      <button id="retryall" disabled>Retry failed and cancelled</button>
      <span id="message"></span>
    </div>
    <div id="legend"></div>
    <div id="grid"></div>
    <div id="logpanel">
      <div id="loghead"><h2 id="logtitle"></h2><span id="loginfo" class="dim"></span></div>
      <div id="logerror"></div>
      <pre id="log"></pre>
    </div>
  </section>
</main>
<script nonce="__NONCE__">
"use strict";
const STATES = ["queued", "running", "retrying", "requeued", "done", "failed", "cancelled"];
const POLL_MS = 1500;
const $ = (id) => document.getElementById(id);
const params = new URLSearchParams(location.hash.slice(1));
if (params.get("token")) { sessionStorage.setItem("farmcoat-token", params.get("token")); params.delete("token"); }
let selected = params.get("job") || null;
let selectedFrame = params.get("frame") ? Number(params.get("frame")) : null;
const cells = new Map();   // frame -> {el, parts, key}
let gridJob = null, skew = 0, lastFrames = {}, logKey = null;
$("token").value = sessionStorage.getItem("farmcoat-token") || "";
$("token").addEventListener("input", () => sessionStorage.setItem("farmcoat-token", $("token").value.trim()));

function setHash() {
  const p = new URLSearchParams();
  if (selected) p.set("job", selected);
  if (selectedFrame !== null) p.set("frame", String(selectedFrame));
  history.replaceState(null, "", "#" + p.toString());
}
setHash();

function el(tag, cls, text) {
  const e = document.createElement(tag);
  if (cls) e.className = cls;
  if (text !== undefined && text !== null) e.textContent = String(text);
  return e;
}
async function getJSON(url) {
  const r = await fetch(url, {cache: "no-store", headers: {"Accept": "application/json"}});
  const data = await r.json().catch(() => ({error: r.statusText}));
  if (!r.ok) { const e = new Error(data.error || r.statusText); e.status = r.status; throw e; }
  return data;
}
function fmtSeconds(s) {
  if (s === null || s === undefined) return "";
  return s < 60 ? s.toFixed(s < 10 ? 2 : 1) + " s" : Math.floor(s / 60) + " min " + Math.round(s % 60) + " s";
}
function stateClass(s) { return STATES.includes(s) ? "s-" + s : "s-other"; }

for (const s of STATES) {
  const item = el("span"); const sw = el("i", stateClass(s)); item.append(sw, document.createTextNode(s));
  $("legend").append(item);
}

function renderJobs(jobs) {
  const box = $("jobs");
  if (!jobs.length) {
    const none = el("div", null, "no jobs submitted to this farm"); none.id = "empty";
    box.replaceChildren(none); return;
  }
  const rows = jobs.slice().reverse().map((j) => {
    const row = el("div", "job" + (j.id === selected ? " sel" : ""));
    row.dataset.job = j.id;
    const title = el("div", "id", j.id);
    if (j.cancelled) title.append(el("span", "badge", "cancelled"));
    else if (j.finished && j.counts.failed) title.append(el("span", "badge failed", "failed"));
    else if (j.finished) title.append(el("span", "badge done", "finished"));
    const bar = el("div", "bar");
    for (const s of ["done", "running", "retrying", "requeued", "failed", "cancelled"]) {
      if (!j.counts[s]) continue;
      const part = el("span", stateClass(s)); part.style.width = (100 * j.counts[s] / j.frames) + "%"; bar.append(part);
    }
    const parts = STATES.filter((s) => j.counts[s]).map((s) => j.counts[s] + " " + s);
    row.append(title, bar, el("div", "dim", j.frames + " frames: " + parts.join(", ") + " · " + j.percent + "%"));
    row.addEventListener("click", () => { select(j.id); });
    return row;
  });
  box.replaceChildren(...rows);
  if (!selected && jobs.length) select(jobs[jobs.length - 1].id);
}

function select(id) {
  if (id === selected) return;
  selected = id; selectedFrame = null; setHash();
  $("logpanel").classList.remove("open");
  for (const r of document.querySelectorAll(".job")) r.classList.toggle("sel", r.dataset.job === id);
  poll();
}

function frameCell(f) {
  const c = el("div", "cell");
  c.dataset.frame = String(f.frame);
  const head = el("div"); const n = el("span", "n", f.frame); const st = el("span", "st");
  head.append(n, st);
  const img = el("img"); img.alt = ""; img.hidden = true;
  const w = el("div", "w"); const t = el("div", "t");
  c.append(head, img, w, t);
  c.addEventListener("click", () => { selectedFrame = f.frame; setHash(); logKey = null; markSelected(); loadLog(); });
  return {el: c, st, img, w, t, key: null, thumb: null};
}
function markSelected() { for (const [f, c] of cells) c.el.classList.toggle("sel", f === selectedFrame); }

function renderJob(data) {
  const job = data.job;
  $("jobtitle").textContent = job.id + (job.cancelled ? " (cancelled)" : "");
  $("meta").textContent = job.out_dir + " · queue " + job.queue + ", priority " + job.priority +
    ", chunk " + job.chunk + ", max attempts " + job.max_attempts + " · " + job.percent + "% done";
  $("cancel").disabled = job.finished || job.cancelled;
  $("retry").disabled = !job.counts.failed;
  $("retryall").disabled = !(job.counts.failed || job.counts.cancelled);
  const grid = $("grid");
  if (gridJob !== job.id) { cells.clear(); grid.replaceChildren(); gridJob = job.id; }
  const now = Date.now() / 1000 + skew;
  const seen = new Set();
  lastFrames = {};
  for (const f of data.frames) {
    seen.add(f.frame); lastFrames[f.frame] = f;
    let c = cells.get(f.frame);
    if (!c) { c = frameCell(f); cells.set(f.frame, c); grid.append(c.el); }
    c.el.dataset.state = f.state;
    c.el.className = "cell " + stateClass(f.state) + (f.frame === selectedFrame ? " sel" : "");
    c.st.textContent = f.state + (f.attempts > 1 ? " ×" + f.attempts : "");
    c.w.textContent = f.worker ? f.worker : (f.attempts ? "" : "–");
    c.el.title = "frame " + f.frame + ": " + f.state + ", attempts " + f.attempts +
      (f.worker ? ", worker " + f.worker : "") + (f.error ? "\n" + f.error : "") + (f.note ? "\n" + f.note : "");
    let t = "";
    if (f.state === "running" && f.started_at) t = fmtSeconds(Math.max(now - f.started_at, 0));
    else if (f.skipped && f.state === "done") t = "up to date";
    else if (f.seconds !== null) t = fmtSeconds(f.seconds);
    if (f.requeued) t += (t ? " · " : "") + "requeued " + f.requeued + "×";
    c.t.textContent = t;
    const thumb = f.thumb ? "api/jobs/" + encodeURIComponent(job.id) + "/frames/" + f.frame + "/thumb.png?v=" +
      encodeURIComponent(String(f.finished_at)) : null;
    if (thumb !== c.thumb) {
      c.thumb = thumb;
      if (thumb) {
        c.img.onerror = () => { c.img.hidden = true; };
        c.img.onload = () => { c.img.hidden = false; };
        c.img.src = thumb;
      } else { c.img.hidden = true; c.img.removeAttribute("src"); }
    }
  }
  for (const [f, c] of cells) if (!seen.has(f)) { c.el.remove(); cells.delete(f); }
  if (selectedFrame !== null) loadLog();
}

async function loadLog() {
  const f = lastFrames[selectedFrame];
  if (!selected || !f) return;
  const key = selected + "/" + f.frame + "/" + f.state + "/" + f.attempts + "/" + f.finished_at;
  if (key === logKey && f.state !== "running") return;
  logKey = key;
  $("logpanel").classList.add("open");
  $("logtitle").textContent = "frame " + f.frame + " log";
  $("loginfo").textContent = f.state + ", attempts " + f.attempts + (f.worker ? ", worker " + f.worker : "") +
    (f.seconds !== null ? ", " + fmtSeconds(f.seconds) : "");
  $("logerror").textContent = f.error && f.state !== "done" ? f.error : "";
  try {
    const data = await getJSON("api/jobs/" + encodeURIComponent(selected) + "/frames/" + f.frame + "/log");
    const pre = $("log"); const atEnd = pre.scrollTop + pre.clientHeight >= pre.scrollHeight - 4;
    pre.textContent = (data.truncated ? "… (earlier lines left out)\n" : "") + data.text;
    if (atEnd) pre.scrollTop = pre.scrollHeight;
  } catch (e) { $("log").textContent = e.message; }
}

async function act(what, body) {
  const token = ($("token").value || "").trim();
  const msg = $("message");
  if (!token) {
    msg.className = "err"; msg.textContent = "paste the token printed by `farmcoat dashboard`"; $("token").focus();
    return;
  }
  msg.className = ""; msg.textContent = what + "…";
  try {
    const r = await fetch("api/jobs/" + encodeURIComponent(selected) + "/" + what, {method: "POST",
      headers: {"Content-Type": "application/json", "X-Farmcoat-Token": token}, body: JSON.stringify(body || {})});
    const data = await r.json().catch(() => ({error: r.statusText}));
    if (!r.ok) throw new Error(data.error || r.statusText);
    const frames = data.cancelled || data.enqueued || [];
    msg.textContent = (what === "cancel" ? "cancelled " : "enqueued again ") + frames.length + " frame" +
      (frames.length === 1 ? "" : "s");
  } catch (e) { msg.className = "err"; msg.textContent = e.message; }
  poll();
}
$("cancel").addEventListener("click", () => act("cancel"));
$("retry").addEventListener("click", () => act("retry"));
$("retryall").addEventListener("click", () => act("retry", {all: true}));

let timer = null, busy = false;
async function poll() {
  clearTimeout(timer);
  if (busy) { timer = setTimeout(poll, 200); return; }
  busy = true;
  try {
    const jobs = await getJSON("api/jobs");
    skew = jobs.now - Date.now() / 1000;
    renderJobs(jobs.jobs);
    if (selected) {
      try { renderJob(await getJSON("api/jobs/" + encodeURIComponent(selected))); }
      catch (e) { if (e.status === 404) { $("jobtitle").textContent = e.message; } else throw e; }
    }
    $("conn").className = "dim";
    $("conn").textContent = "updated " + new Date().toLocaleTimeString();
  } catch (e) {
    $("conn").className = "bad"; $("conn").textContent = "farm unreachable: " + e.message;
  } finally { busy = false; timer = setTimeout(poll, POLL_MS); }
}
getJSON("api/farm").then((f) => {
  $("broker").textContent = f.kind === "sqlite" ? "embedded farm in " + f.farm_dir : f.broker;
  $("broker").title = f.broker + " (" + f.farm_dir + ")";
}).catch(() => {});
poll();
</script>
</body></html>
"""
