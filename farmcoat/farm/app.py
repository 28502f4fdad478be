"""The Celery app of a farm, configured for safety first: JSON only, late acks, one task at a time.

* JSON is the only serialiser accepted, for tasks and results: a broker message can never run code.
* ``acks_late`` and ``reject_on_worker_lost``: a message is acknowledged only after its frames are
  recorded, and given back when its worker process dies (what the broker then does with it is not
  relied on: see :mod:`farmcoat.farm.state`).
* Prefetch 1: a worker holds no frame it is not rendering, so an idle worker can take it.
"""

from __future__ import annotations

import re
import sqlite3

from celery import Celery

from ..errors import FarmcoatError
from .brokers import FarmConfig

TASK = "farmcoat.render"
DEFAULT_QUEUE = "farmcoat"
#: Seconds before Redis gives an unacknowledged message to another worker. A frame running longer is
#: delivered twice; the second delivery finds the frame held under a live lease and is skipped.
VISIBILITY_TIMEOUT = 3600
#: Priorities as users give them: 0 (default, lowest) to 9 (first).
PRIORITIES = range(10)
_QUEUE = re.compile(r"[A-Za-z0-9_.-]{1,100}")


def queue_names(queues=None) -> list[str]:
    """Queue names from a list or "a,b" text (default: the farm's queue), each checked."""
    if queues is None:
        return [DEFAULT_QUEUE]
    names = [q.strip() for part in ([queues] if isinstance(queues, str) else queues) for q in str(part).split(",")]
    names = [q for q in names if q]
    if not names:
        raise FarmcoatError("--queues: no queue named")
    bad = next((q for q in names if not _QUEUE.fullmatch(q)), None)
    if bad is not None:
        raise FarmcoatError(f"--queues: {bad!r} is not a queue name (letters, digits, '_', '.', '-')")
    return names


class SqliteConnection(sqlite3.Connection):
    """Connections to the embedded broker and result files: write-ahead log (readers never block
    the writer) and synchronous=NORMAL (a commit survives a killed process; only a power cut may
    lose the last ones), which makes a message cost a fraction of a millisecond, not an fsync."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.execute("PRAGMA journal_mode=WAL")
        self.execute("PRAGMA synchronous=NORMAL")


def celery_config(config: FarmConfig) -> dict:
    """Celery settings for a farm (Celery's own names)."""
    conf = {
        "broker_url": config.broker,
        "result_backend": config.backend,
        "task_serializer": "json",
        "result_serializer": "json",
        "accept_content": ["json"],
        "result_accept_content": ["json"],
        "task_acks_late": True,
        "task_reject_on_worker_lost": True,
        "worker_prefetch_multiplier": 1,
        "task_default_queue": DEFAULT_QUEUE,
        "broker_connection_retry_on_startup": True,
        "broker_connection_max_retries": None,  # a worker outlives a broker restart
        "worker_cancel_long_running_tasks_on_connection_loss": False,
        "result_expires": 7 * 24 * 3600,
    }
    if config.kind == "sqlite":
        # Several worker processes share the SQLite files: wait for the write lock, do not fail.
        connect = {"timeout": 60, "factory": SqliteConnection}
        conf["broker_transport_options"] = {"connect_args": connect}
        conf["database_engine_options"] = {"connect_args": connect}
    else:
        conf["broker_transport_options"] = {
            "visibility_timeout": VISIBILITY_TIMEOUT,
            "priority_steps": list(PRIORITIES),
            "sep": ":",
            "queue_order_strategy": "priority",
        }
        conf["result_backend_transport_options"] = {"visibility_timeout": VISIBILITY_TIMEOUT}
        if config.tls:
            conf["broker_use_ssl"] = dict(config.tls)
            conf["redis_backend_use_ssl"] = dict(config.tls)
    return conf


def make_app(config: FarmConfig) -> Celery:
    """A Celery app for the farm, with the render task registered (the task runs only inside a
    worker started by :func:`farmcoat.farm.worker.run_worker`)."""
    app = Celery("farmcoat", set_as_current=False)
    app.conf.update(celery_config(config))

    @app.task(name=TASK, bind=True, acks_late=True, reject_on_worker_lost=True, Request="farmcoat.farm.tasks:Request")
    def render(self, *args, **kwargs):
        from .tasks import run_task

        return run_task(self.request, args, kwargs)

    return app


class Farm:
    """A farm as one process sees it: its configuration, Celery app, state store, and the roots
    under which its jobs' inputs and outputs must lie (see :mod:`.roots`)."""

    def __init__(self, config: FarmConfig, patience: float = 300.0, roots=None):
        from .roots import farm_roots
        from .state import open_store

        self.config = config
        self.roots = farm_roots(config, roots)
        self.app = make_app(config)
        self.store = open_store(config, patience=patience)

    def send(self, job: dict, chunks) -> None:
        """Enqueue one render task per chunk (a list of frames) of ``job``, at the job's priority."""
        from .faults import fault

        options = {"queue": job["queue"]}
        if self.config.kind == "redis":
            options["priority"] = max(PRIORITIES) - job["priority"]  # Redis serves 0 first
        with self.app.producer_or_acquire() as producer:
            for frames in chunks:
                fault("before-send")
                self.app.send_task(
                    TASK, kwargs={"job": job["id"], "frames": list(frames)}, producer=producer, **options
                )

    def waiting(self, queue: str) -> int | None:
        """How many messages wait in ``queue`` (delivered ones not counted); None when the broker
        cannot say (unreachable, say)."""
        from kombu.exceptions import ChannelError

        try:
            with self.app.connection_for_read() as conn:
                conn.ensure_connection(max_retries=1)
                try:
                    return int(conn.default_channel.queue_declare(queue=queue, passive=True).message_count)
                except ChannelError:  # no such queue: nothing was ever sent to it, or Redis dropped it empty
                    return 0
        except Exception:  # noqa: BLE001 (whatever the transport raised)
            return None

    def close(self) -> None:
        self.store.close()
        self.app.close()
