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

import bisect
import re
from collections.abc import Iterable, Iterator, Sequence
from typing import Any, overload

import numpy as np
from numpy.typing import NDArray

from .errors import FarmcoatError

#: More frames than this in one range is almost surely a typo (``1-1000000000``), not a shot.
MAX_FRAMES = 1_000_000
#: Frame numbers are 32-bit, as the renderers' are: ``99999999999999999999`` is refused, not overflowed.
MIN_FRAME, MAX_FRAME = -(2**31), 2**31 - 1

_ITEM = re.compile(r"(-?[0-9]+)(?:-(-?[0-9]+)(?:[xX](-?[0-9]+))?)?")


class FrameSet(Sequence[int]):
    """Frames named by a range, held as runs ``(start, step, count)``: storage, ``len``, ``in``,
    indexing and :meth:`text` cost O(runs), not O(frames); iterating gives the frames, ascending.

    Equal to any sequence of the same frames (``FrameSet.parse("1-3") == [1, 2, 3]``)."""

    __slots__ = ("_runs", "_offsets", "_starts")

    def __init__(self, runs: Iterable[tuple[int, int, int]]) -> None:
        self._runs: tuple[tuple[int, int, int], ...] = tuple((int(a), int(s), int(n)) for a, s, n in runs if n > 0)
        self._starts: list[int] = [a for a, _, _ in self._runs]
        self._offsets: list[int] = [0]
        for _, _, n in self._runs:
            self._offsets.append(self._offsets[-1] + n)

    @classmethod
    def parse(cls, text: object) -> FrameSet:
        """The frames of a range string (or an int); see :func:`parse_frames` for the errors."""
        return _parse(text)

    @classmethod
    def of(cls, frames: Iterable[int]) -> FrameSet:
        """The frames of any iterable of ints (sorted, duplicates removed)."""
        if isinstance(frames, FrameSet):
            return frames
        return cls._from_sorted(np.unique(np.asarray(list(frames), dtype=np.int64)))

    @classmethod
    def _from_sorted(cls, values: NDArray[np.int64]) -> FrameSet:
        """Runs of consecutive frames of a sorted, unique int array."""
        if len(values) == 0:
            return cls(())
        breaks = np.flatnonzero(np.diff(values) != 1) + 1
        starts = np.concatenate([[0], breaks])
        counts = np.diff(np.concatenate([starts, [len(values)]]))
        return cls(zip(values[starts].tolist(), [1] * len(starts), counts.tolist()))

    @property
    def runs(self) -> tuple[tuple[int, int, int], ...]:
        """``((start, step, count), ...)``, ascending and disjoint."""
        return self._runs

    def __len__(self) -> int:
        return self._offsets[-1]

    def __iter__(self) -> Iterator[int]:
        for a, s, n in self._runs:
            yield from range(a, a + s * n, s)

    def __reversed__(self) -> Iterator[int]:
        for a, s, n in reversed(self._runs):
            yield from range(a + s * (n - 1), a - 1, -s)

    @overload
    def __getitem__(self, i: int) -> int: ...

    @overload
    def __getitem__(self, i: slice) -> list[int]: ...

    def __getitem__(self, i: int | slice) -> int | list[int]:
        if isinstance(i, slice):
            return [self[j] for j in range(*i.indices(len(self)))]
        n = len(self)
        if i < 0:
            i += n
        if not 0 <= i < n:
            raise IndexError("frame index out of range")
        r = bisect.bisect_right(self._offsets, i) - 1
        a, s, _ = self._runs[r]
        return a + s * (i - self._offsets[r])

    def __contains__(self, frame: Any) -> bool:
        try:
            f = int(frame)
        except (TypeError, ValueError, OverflowError):
            return False
        if f != frame:
            return False
        r = bisect.bisect_right(self._starts, f) - 1
        if r < 0:
            return False
        a, s, n = self._runs[r]
        return (f - a) % s == 0 and (f - a) // s < n

    def index(self, frame: Any, start: int = 0, stop: int | None = None) -> int:
        if frame not in self:
            raise ValueError(f"{frame} is not in the frames")
        r = bisect.bisect_right(self._starts, int(frame)) - 1
        a, s, _ = self._runs[r]
        return self._offsets[r] + (int(frame) - a) // s

    def count(self, frame: Any) -> int:
        return 1 if frame in self else 0

    def __eq__(self, other: object) -> bool:
        if isinstance(other, FrameSet):
            return self._runs == other._runs or list(self) == list(other)
        if isinstance(other, (list, tuple, range)):
            return len(other) == len(self) and all(a == b for a, b in zip(self, other))
        return NotImplemented

    def __hash__(self) -> int:
        return hash(self._runs)

    def __repr__(self) -> str:
        return f"FrameSet({self.text()!r})" if self._runs else "FrameSet('')"

    @property
    def first(self) -> int:
        return self[0]

    @property
    def last(self) -> int:
        return self[-1]

    def text(self) -> str:
        """The range string of these frames (``1-48``, ``1-47x2``, ``1,5,10-20``)."""
        parts = []
        for a, s, n in self._runs:
            b = a + s * (n - 1)
            parts.append(str(a) if n == 1 else f"{a},{b}" if n == 2 else f"{a}-{b}" + (f"x{s}" if s > 1 else ""))
        return ",".join(parts)

    def around(self, x: float) -> list[int]:
        """The frames of the set nearest ``x`` from below and from above (one or two of them)."""
        out: list[int] = []
        lo = bisect.bisect_right(self._starts, np.floor(x)) - 1
        for r in {max(lo, 0), min(lo + 1, len(self._runs) - 1)}:
            a, s, n = self._runs[r]
            k = int(np.clip(np.floor((x - a) / s), 0, n - 1))
            out += [a + s * k] + ([a + s * (k + 1)] if k + 1 < n else [])
        below = [f for f in out if f <= x]
        above = [f for f in out if f >= x]
        return sorted(set(([max(below)] if below else []) + ([min(above)] if above else [])))

    def sample(self, n: int) -> list[int]:
        """At most ``n`` frames spread evenly over the set, the first and last among them (every
        frame when there are no more than ``n``)."""
        total = len(self)
        if total <= n:
            return list(self)
        picks = np.unique(np.linspace(0, total - 1, max(n, 2)).round().astype(np.int64))
        return [self[int(i)] for i in picks]


def _number(digits: str, where: str) -> int:
    # A frame number has at most 10 digits: a longer one is out of range, and is never handed to
    # int() (Python refuses to convert more than 4300 digits).
    if len(digits.lstrip("-").lstrip("0")) > 10 or not MIN_FRAME <= int(digits) <= MAX_FRAME:
        shown = digits if len(digits) <= 24 else digits[:21] + "..."
        raise FarmcoatError(f"{where}: {shown} is out of range (frame numbers and steps are {MIN_FRAME}..{MAX_FRAME})")
    return int(digits)


def _parse(text: object) -> FrameSet:
    if isinstance(text, bool) or not isinstance(text, (int, str)):
        raise FarmcoatError(f"{text!r:.60}: a frame range must be text such as 1-48 or a frame number")
    if isinstance(text, int):
        text = str(text)
    compact = "".join(text.split())
    shown = text.strip() if len(text.strip()) <= 60 else text.strip()[:57] + "..."
    if not compact:
        raise FarmcoatError(f"{text!r:.60}: no frames given (expected e.g. 1-48, 1-48x2 or 1,5,10-20)")
    items = compact.split(",")
    runs, total = [], 0
    for item in items:
        brief_item = item if len(item) <= 40 else item[:37] + "..."
        where = f"{shown}: '{brief_item}'" if len(items) > 1 else shown
        match = _ITEM.fullmatch(item)
        if match is None:
            raise FarmcoatError(f"{where}: not a frame (7), a range (1-48) or a stepped range (1-48x2)")
        start, end, step = match.groups()
        start = _number(start, where)
        end = start if end is None else _number(end, where)
        step = 1 if step is None else _number(step, where)
        if step < 1:
            raise FarmcoatError(f"{where}: step must be >= 1")
        if end < start:
            raise FarmcoatError(f"{where}: end before start")
        count = (end - start) // step + 1
        total += count
        if total > MAX_FRAMES:
            raise FarmcoatError(f"{where}: more than {MAX_FRAMES} frames")
        runs.append((start, step if count > 1 else 1, count))
    runs.sort()
    last = None
    for a, s, n in runs:
        if last is not None and a <= last:
            break  # overlapping items: the union, frame by frame (at most MAX_FRAMES of them)
        last = a + s * (n - 1)
    else:
        return FrameSet(runs)
    values = np.unique(np.concatenate([np.arange(a, a + s * n, s, dtype=np.int64) for a, s, n in runs]))
    return FrameSet._from_sorted(values)


def parse_frames(text: object) -> list[int]:
    """The frames named by ``text`` (a range string as above, or an int), sorted and unique.

    Raises :class:`FarmcoatError` naming the text and what is wrong with it, e.g.
    ``"1-48x0: step must be >= 1"`` or ``"48-1: end before start"``. :class:`FrameSet` (``FrameSet.parse``)
    gives the same frames without listing them.
    """
    return list(_parse(text))


def format_frames(frames: Iterable[int]) -> str:
    """The shortest-by-runs range string for ``frames``; ``parse_frames(format_frames(f))`` gives
    ``sorted(set(f))``.

    Runs of three or more equally spaced frames become ``A-B`` or ``A-BxS``; the rest are listed.
    """
    if isinstance(frames, FrameSet) and len(frames):
        return frames.text()  # O(runs)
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
