"""Putting back frames whose lease ran out: their worker died, hangs, or their back-off is over.

Every worker runs :func:`reap` every few seconds and ``farmcoat status`` runs it once, so a farm
with any live worker recovers lost frames without a manager process. Several reapers may find the
same frame: the state change is a compare-and-set, only the one that makes it sends the message.
"""

from __future__ import annotations

import logging
import time
from collections import defaultdict

from . import state

log = logging.getLogger(__name__)


def reap(farm, now: float | None = None) -> list[tuple[str, int]]:
    """Requeue every frame of ``farm`` whose lease has expired; return the (job id, frame) requeued.

    A frame lost on its last allowed attempt is failed instead. Should the broker refuse the new
    message, the frame is left due so that the next reap tries again.
    """
    now = time.time() if now is None else now
    due = defaultdict(list)
    for job_id, frame in farm.store.due(now):
        due[job_id].append(frame)
    back = []
    for job_id, frames in due.items():
        job = farm.store.get_job(job_id)
        if job is None:
            continue
        changed = farm.store.update(job_id, frames, lambda f, r, job=job: state.expire(r, now, job["max_attempts"]))
        again = sorted(f for f, r in changed.items() if r["state"] in ("queued", "requeued"))
        for f, r in sorted(changed.items()):
            if r["state"] == "requeued":
                log.warning("job %s frame %d requeued: %s", job_id, f, r["note"])
            elif r["state"] == "failed":
                log.error("job %s frame %d failed: %s", job_id, f, r["error"])
        if not again:
            continue
        try:
            farm.send(job, [[f] for f in again])
        except Exception as exc:  # noqa: BLE001 (whatever the broker raised: leave the frames due for the next reap)
            log.warning("job %s: could not requeue frames %s (%s); will try again", job_id, again, type(exc).__name__)
            sent = {f: changed[f] for f in again}
            farm.store.update(job_id, again, lambda f, r, sent=sent: {**r, "state": "retrying", "lease_until": now}
                              if r == sent[f] else None)
            continue
        back += [(job_id, f) for f in again]
    return back
