"""Moving on every frame whose lease ran out: its worker died or hangs, its back-off is over, or its
message was never claimed (never sent, or taken by a worker that died before claiming it).

Every worker runs :func:`reap` every few seconds and ``farmcoat status`` and ``submit`` run it once,
so a farm with any live worker recovers lost frames without a manager process. Several reapers may
find the same frame: the state change is a compare-and-set, only the one that makes it sends the
message. The new state is recorded before the message is sent, with a dispatch lease, so a reaper
killed between the two leaves a frame that the next reap sends again (see :mod:`.state`).
"""

from __future__ import annotations

import logging
from collections import defaultdict

from ..errors import FarmcoatError
from . import state
from .faults import fault

log = logging.getLogger(__name__)


def reap(farm, now: float | None = None) -> list[tuple[str, int]]:
    """Move on every frame of ``farm`` whose lease has expired; return the (job id, frame) sent.

    Running frames whose worker lease ran out are requeued (failed on their last allowed attempt);
    retrying frames whose back-off is over are queued; queued or requeued frames whose message was
    not claimed within their dispatch lease are sent again (once their queue has no message
    waiting). Should the broker refuse a message, the frame is left due so that the next reap tries
    again. A job with a damaged record in the farm state is logged in one line and left alone; the
    other jobs are still reaped.
    """
    now = farm.store.now() if now is None else now
    due = defaultdict(list)
    for job_id, frame in farm.store.due(now):
        due[job_id].append(frame)
    back = []
    for job_id, frames in due.items():
        try:
            back += _reap_job(farm, job_id, frames, now)
        except FarmcoatError as exc:  # a damaged record (see state.read_job): fixing it is a person's job
            log.error("reaper: %s", exc)
    return back


def _reap_job(farm, job_id: str, frames: list[int], now: float) -> list[tuple[str, int]]:
    """:func:`reap` for the due ``frames`` of one job."""
    job = farm.store.get_job(job_id)
    if job is None:
        return []
    dispatch = float(job.get("dispatch_lease", state.DISPATCH_LEASE))
    busy: list[bool] = []

    def change(f, r):
        if r is None:
            return None
        if r["state"] in state.LEASED:
            return state.expire(r, now, job["max_attempts"], dispatch)
        if r["state"] in state.DISPATCHED and r["lease_until"] is not None and r["lease_until"] < now:
            if not busy:  # asked once per job, and only when a frame needs it
                waiting = farm.waiting(job["queue"])
                busy.append(bool(waiting))  # unknown (None): send; a duplicate is harmless
            return state.redispatch(r, now, dispatch, busy=busy[0])
        return None

    changed = farm.store.update(job_id, frames, change)
    again = sorted(f for f, r in changed.items() if r["state"] in state.DISPATCHED and r.get("sent_at") == now)
    for f, r in sorted(changed.items()):
        if r["state"] == "requeued" and r.get("sends", 0) and r["queued_at"] == now:
            log.warning("job %s frame %d requeued: %s", job_id, f, r["note"])
        elif r["state"] in state.DISPATCHED and r.get("sent_at") == now and r["queued_at"] != now:
            log.warning("job %s frame %d: not claimed %g s after its message was sent; sent again", job_id, f, dispatch)
        elif r["state"] == "failed":
            log.error("job %s frame %d failed: %s", job_id, f, r["error"])
    if not again:
        return []
    fault("after-record")
    try:
        farm.send(job, [[f] for f in again])
    except Exception as exc:  # noqa: BLE001 (whatever the broker raised: leave the frames due for the next reap)
        log.warning("job %s: could not requeue frames %s (%s); will try again", job_id, again, type(exc).__name__)
        sent = {f: changed[f] for f in again}
        farm.store.update(
            job_id,
            again,
            lambda f, r: {**r, "state": "retrying", "lease_until": now} if r == sent[f] else None,
        )
        return []
    return [(job_id, f) for f in again]
