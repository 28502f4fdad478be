"""Frame ranges in render-farm syntax.

A frame range is a comma-separated list of items, each one of

- ``N``: a single frame, e.g. ``7`` or ``-3``;
- ``A-B``: every frame from A to B inclusive, e.g. ``1-48``, ``-5--1``, ``-10-10``;
- ``A-BxS``: every S-th frame from A, up to and including B when the step lands on it, e.g.
  ``1-48x2`` is 1, 3, ..., 47.

Spaces are ignored. The result is always sorted ascending with duplicates removed, so the order of the
items does not matter (``"10-20,1,5"`` and ``"1,5,10-20"`` are the same frames): frames are computed
independently, so a range names a set of frames, not a schedule.
"""

from __future__ import annotations

import re

import numpy as np

from .errors import FarmcoatError

#: More frames than this in one range is almost surely a typo (``1-1000000000``), not a shot.
MAX_FRAMES = 1_000_000

_ITEM = re.compile(r"(-?\d+)(?:-(-?\d+)(?:[xX](-?\d+))?)?")


def parse_frames(text) -> list[int]:
    """The frames named by ``text`` (a range string as above, or an int), sorted and unique.

    Raises :class:`FarmcoatError` naming the text and what is wrong with it, e.g.
    ``"1-48x0: step must be >= 1"`` or ``"48-1: end before start"``.
    """
    if isinstance(text, bool) or not isinstance(text, (int, str)):
        raise FarmcoatError(f"{text!r}: a frame range must be text such as 1-48 or a frame number")
    if isinstance(text, int):
        return [text]
    compact = "".join(text.split())
    if not compact:
        raise FarmcoatError(f"{text!r}: no frames given (expected e.g. 1-48, 1-48x2 or 1,5,10-20)")
    items = compact.split(",")
    pieces, total = [], 0
    for item in items:
        where = f"{text.strip()}: '{item}'" if len(items) > 1 else text.strip()
        match = _ITEM.fullmatch(item)
        if match is None:
            raise FarmcoatError(f"{where}: not a frame (7), a range (1-48) or a stepped range (1-48x2)")
        start, end, step = match.groups()
        start = int(start)
        end = start if end is None else int(end)
        step = 1 if step is None else int(step)
        if step < 1:
            raise FarmcoatError(f"{where}: step must be >= 1")
        if end < start:
            raise FarmcoatError(f"{where}: end before start")
        total += (end - start) // step + 1
        if total > MAX_FRAMES:
            raise FarmcoatError(f"{where}: more than {MAX_FRAMES} frames")
        pieces.append(np.arange(start, end + 1, step, dtype=np.int64))
    return np.unique(np.concatenate(pieces)).tolist()


def format_frames(frames) -> str:
    """The shortest-by-runs range string for ``frames``; ``parse_frames(format_frames(f))`` gives
    ``sorted(set(f))``.

    Runs of three or more equally spaced frames become ``A-B`` or ``A-BxS``; the rest are listed.
    """
    values = np.unique(np.asarray(list(frames), dtype=np.int64)).tolist()
    if not values:
        raise FarmcoatError("no frames to format")
    parts, i = [], 0
    while i < len(values):
        j = i + 1
        if j + 1 < len(values) and values[j + 1] - values[j] == values[j] - values[i]:
            step = values[j] - values[i]
            while j + 1 < len(values) and values[j + 1] - values[j] == step:
                j += 1
            parts.append(f"{values[i]}-{values[j]}" + (f"x{step}" if step > 1 else ""))
            i = j + 1
        else:
            parts.append(str(values[i]))
            i += 1
    return ",".join(parts)
