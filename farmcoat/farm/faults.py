"""Fault injection at the farm's step boundaries, for tests: ``FARMCOAT_FAULT=POINT[:ACTION[:N]]``.

The points, in the order a frame passes them::

    after-record                 submit, retry or a reaper has written frames as queued/requeued,
                                 before any message is sent
    before-send                  before each message is sent (N counts messages: before-send:kill:3
                                 dies with 2 of them sent)
    after-receive                a worker has been given a message, before it reads it
    before-claim                 the message is checked, the frames are not yet claimed
    after-render-before-finish   the frame is rendered and in the manifest, its state not yet done

ACTION: ``kill`` (SIGKILL this process: the default), ``raise`` (an :class:`InjectedFault`, a
RuntimeError), ``interrupt`` (KeyboardInterrupt, as Ctrl-C). N: fire on the N-th time this process
reaches the point only (default: every time). Several faults are separated by commas. Unset, each
point costs one dictionary lookup.
"""

from __future__ import annotations

import os
import signal
from collections import Counter

ENV = "FARMCOAT_FAULT"
POINTS = ("after-record", "before-send", "after-receive", "before-claim", "after-render-before-finish")

_hits: Counter = Counter()


class InjectedFault(RuntimeError):
    """Raised by a ``raise`` fault."""


def fault(point: str) -> None:
    """Act on ``point`` if ``$FARMCOAT_FAULT`` names it (see the module docstring)."""
    spec = os.environ.get(ENV)
    if not spec:
        return
    for item in spec.split(","):
        name, _, rest = item.strip().partition(":")
        if name != point:
            continue
        action, _, nth = rest.partition(":")
        _hits[point] += 1
        if nth and _hits[point] != int(nth):
            continue
        if action in ("", "kill"):
            os.kill(os.getpid(), signal.SIGKILL)
        elif action == "interrupt":
            raise KeyboardInterrupt(f"fault injected at {point}")
        else:
            raise InjectedFault(f"fault injected at {point}")
