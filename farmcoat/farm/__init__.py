"""The render farm: jobs submitted to a Celery queue, one task per frame (or chunk), rendered by
worker processes on any number of machines, with the farm's own per-frame state and leases so that
no frame is lost and none is done twice.

    submit(job_path, frames=None, priority=0, chunk=1, ...) -> Submitted   (job id, frames enqueued)
    status(job_id=None, ...) -> [JobStatus]; format_status(statuses, farm, detail)
    cancel(job_id, ...); retry(job_id, failed_only=True, ...); logs(job_id, frame, ...)
    farmcoat.farm.worker.run_worker(concurrency=1, queues=None, broker=None, farm_dir=None, lease=60)
    export_slurm(job_path, script=None, frames=None, ...) -> Path
    farm_config(broker=None, farm_dir=None) -> FarmConfig; redact(url)

Brokers (see :mod:`.brokers`): embedded SQLite in the farm directory by default, Redis for several
machines. State and recovery: :mod:`.state`, :mod:`.reaper`. The task: :mod:`.tasks`.
"""

from .._extras import require

for _module in ("celery", "kombu", "sqlalchemy", "redis"):
    require(_module, "farm")

from .brokers import FarmConfig, farm_config, redact  # noqa: E402 (after the extra's check)
from .export import export_slurm, slurm_script  # noqa: E402
from .submit import (  # noqa: E402
    JobStatus,
    Submitted,
    cancel,
    format_status,
    logs,
    open_farm,
    retry,
    status,
    submit,
)

__all__ = [
    "FarmConfig",
    "JobStatus",
    "Submitted",
    "cancel",
    "export_slurm",
    "farm_config",
    "format_status",
    "logs",
    "open_farm",
    "redact",
    "retry",
    "slurm_script",
    "status",
    "submit",
]
