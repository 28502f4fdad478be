"""The results of a golden check: thresholds, one frame's verdict and metrics, the whole report.

Plain data with no image code, so the checker (:mod:`farmcoat.check`) and the HTML report
(:mod:`farmcoat.report`) both build on it without importing each other.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from farmcoat.errors import FarmcoatError

VERDICTS = ("pass", "warn", "fail")


@dataclass(frozen=True)
class Thresholds:
    """Pass/warn/fail limits (idiff-style; differences are absolute, in linear pixel values).

    The defaults of ``fail``, ``failpercent``, ``hardfail`` and ``warn`` are those of the job
    schema's ``check:`` section (:class:`farmcoat.job.CheckSpec`), which also requires
    ``warn <= fail <= hardfail``.

    ``fail``: a pixel "fails" when its largest per-channel |new - golden| exceeds this.
    ``failpercent``: the frame fails when more than this % of pixels fail.
    ``hardfail``: the frame fails when any pixel differs by more than this (``inf``: off).
    ``warn``, ``warnpercent``: the same, for a warning.
    ``flip``: the frame fails when the HDR-FLIP mean exceeds this.
    """

    fail: float = 0.02
    failpercent: float = 1.0
    hardfail: float = 0.5
    warn: float = 0.01
    warnpercent: float = 0.1
    flip: float = 0.01

    def __post_init__(self):
        _validate_thresholds(dataclasses.asdict(self), "thresholds")

    @classmethod
    def from_mapping(cls, values, where: str = "check", base: Thresholds | None = None) -> Thresholds:
        """Thresholds from a mapping (a job's ``check:`` section, or command-line options).

        Keys left out or set to ``None`` keep ``base``'s value (default: the defaults). ``where``
        names the source in error messages, e.g. ``"job.yaml: check"`` or ``"command line"``.
        """
        base = base or cls()
        if values is None:
            return base
        if not isinstance(values, dict):
            raise FarmcoatError(f"{where}: must be a mapping of threshold names to numbers (got {values!r})")
        merged = dataclasses.asdict(base)
        unknown = sorted(set(map(str, values)) - set(merged))
        if unknown:
            raise FarmcoatError(f"{where}: {', '.join(unknown)}: unknown threshold (valid: {', '.join(merged)})")
        merged.update({k: v for k, v in values.items() if v is not None})
        _validate_thresholds(merged, where)
        return cls(**merged)

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


def _validate_thresholds(values: dict, where: str) -> None:
    """Raise a one-line FarmcoatError naming the first bad threshold in ``values``."""
    for name, value in values.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)) or math.isnan(value):
            raise FarmcoatError(f"{where}: {name}: must be a number (got {value!r})")
        if value < 0:
            raise FarmcoatError(f"{where}: {name}: must be >= 0 (got {value!r})")
        if math.isinf(value) and name != "hardfail":
            raise FarmcoatError(f"{where}: {name}: must be finite (got {value!r})")
        if name.endswith("percent") and value > 100:
            raise FarmcoatError(f"{where}: {name}: is a percentage, must be <= 100 (got {value!r})")
        if name == "flip" and value > 1:
            raise FarmcoatError(f"{where}: flip: FLIP errors lie in [0, 1] (got {value!r})")
    if not values["warn"] <= values["fail"] <= values["hardfail"]:
        got = ", ".join(f"{values[k]:g}" for k in ("warn", "fail", "hardfail"))
        raise FarmcoatError(f"{where}: warn, fail, hardfail: need warn <= fail <= hardfail (got {got})")


@dataclass
class FrameResult:
    """The comparison of one frame with its golden.

    Metrics are ``None`` where they could not be computed (a missing file, a size mismatch).
    ``messages`` explain a ``warn`` or ``fail`` verdict. ``error_map`` (the (H, W) FLIP map) and
    ``images`` (report thumbnails, PNG bytes by role) are filled for the report only.
    """

    name: str
    verdict: str = "pass"
    messages: list[str] = field(default_factory=list)
    flip: float | None = None
    rmse: float | None = None
    max_diff: float | None = None
    percent_fail: float | None = None
    percent_warn: float | None = None
    nonfinite: int = 0
    size: tuple[int, int] | None = None  # (width, height) of the new frame
    error_map: np.ndarray | None = field(default=None, repr=False, compare=False)
    images: dict = field(default_factory=dict, repr=False, compare=False)
    heatmap: Path | None = None
    quality: dict | None = None  # the frame's coat-quality figures from the manifest, when measured

    @property
    def measured(self) -> bool:
        """Whether the pixel metrics could be computed."""
        return self.max_diff is not None

    def line(self) -> str:
        """One human-readable line: verdict, name, metrics, reasons."""
        parts = [f"{self.verdict.upper():4} {self.name}"]
        if self.measured:
            parts.append(
                f"flip {self.flip:.4f}, rmse {self.rmse:.3g}, max {self.max_diff:.3g}, "
                f"{self.percent_fail:.3g}% over fail"
            )
        text = ": ".join(parts)
        return text + (" -- " + "; ".join(self.messages) if self.messages else "")


@dataclass
class CheckReport:
    """The result of :func:`check_dirs`: frames worst first, and where the HTML report is."""

    frames: list[FrameResult]
    thresholds: Thresholds
    out_dir: Path
    golden_dir: Path
    report_path: Path | None = None

    @property
    def counts(self) -> dict[str, int]:
        return {v: sum(f.verdict == v for f in self.frames) for v in VERDICTS}

    @property
    def passed(self) -> bool:
        """True when no frame failed (warnings are allowed)."""
        return all(f.verdict != "fail" for f in self.frames)

    @property
    def exit_code(self) -> int:
        """0 when every frame passed or warned, 1 when any failed (bad input raises instead: 2)."""
        return 0 if self.passed else 1

    def summary(self) -> str:
        c = self.counts
        head = "PASS" if self.passed else "FAIL"
        return f"{head}: {len(self.frames)} frames, {c['fail']} failed, {c['warn']} warned, {c['pass']} passed"

    def lines(self) -> list[str]:
        return [f.line() for f in self.frames]
