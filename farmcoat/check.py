"""Golden-image regression checking: compare rendered frames with approved ("golden") ones.

Every frame EXR of a run (:attr:`farmcoat.rundir.RunDir.frames_dir`) is compared with the golden
EXR of the same file name:

* **HDR-FLIP** mean error (NVIDIA's ``flip_evaluator``, HDR mode on linear RGB, FLIP's default
  exposure range except on mostly black frames: see :func:`flip_exposures`), perceptual, in [0, 1];
* **RMSE** and **maximum absolute difference** over the colour channels (R, G, B and A if present);
* the **percentage of pixels** whose largest per-channel absolute difference exceeds ``fail``
  (and ``warn``).

Thresholds follow OpenImageIO's ``idiff``: a frame fails when more than ``failpercent`` % of its
pixels differ by more than ``fail``, when any pixel differs by more than ``hardfail``, or when the
FLIP mean exceeds ``flip``; it warns when more than ``warnpercent`` % differ by more than ``warn``.
Structural problems (a frame or golden missing, size or channel-set mismatch, NaN/Inf, an
unreadable file) fail the frame with a message saying what is wrong.

Only colour channels enter the metrics and the NaN/Inf count: AOVs such as depth legitimately hold
large or infinite values on background pixels; they must still match as a channel set.

:func:`bless` accepts a run's frames as the new goldens, with a ``golden.json`` beside them, and
refuses frames that did not render cleanly.
"""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np

from farmcoat import report
from farmcoat._extras import require
from farmcoat.errors import FarmcoatError
from farmcoat.fileio import atomic_path, atomic_write_text, file_sha256
from farmcoat.measure import quality_problems
from farmcoat.render.exr import read_exr
from farmcoat.results import VERDICTS, CheckReport, FrameResult, Thresholds
from farmcoat.rundir import RunDir, exr_files

COLOUR = ("R", "G", "B", "A")
GOLDEN_META = "golden.json"

# HDR-FLIP's exposure range (Andersson et al. 2021): start = log2(x_max / Y_max), stop =
# log2(x_max / Y_median), Y the luminance of the reference, Y_median its upper-middle value floored
# at FLT_EPSILON, x_max where the ACES curve FLIP assumes reaches 0.85. Replicated exactly (the
# tests compare with the library's own choice) so that frames that are mostly exactly black can
# take their median over lit pixels instead (see flip_error).
_LUMA = np.array([0.2126, 0.7152, 0.0722])
_FLT_EPS = float(np.finfo(np.float32).eps)
_ACES = (0.6 * 0.6 * 2.51, 0.6 * 0.03, 0.0, 0.6 * 0.6 * 2.43, 0.6 * 0.59, 0.14)


def _aces_x_max(t: float = 0.85) -> float:
    a, b, c = (_ACES[i] - t * _ACES[i + 3] for i in range(3))
    return (-b + math.sqrt(b * b - 4 * a * c)) / (2 * a)


_X_MAX = _aces_x_max()
# FLIP exits the whole process (C++ exit) when the reference's peak luminance is below
# FLT_EPSILON, its start exposure then passing its stop; stay well clear of it.
_FLIP_MIN_PEAK = 1e-6


def _colour_channels(new: dict, golden: dict) -> list[str]:
    return [c for c in COLOUR if c in new and c in golden]


def _nonfinite_pixels(stack: np.ndarray) -> int:
    return int(np.count_nonzero(~np.isfinite(stack).all(axis=2)))


def _upper_median(values: np.ndarray) -> float:
    return float(np.partition(values, values.size // 2)[values.size // 2])


def flip_exposures(reference: np.ndarray) -> dict:
    """FLIP's default exposure range for a linear RGB reference (H, W, 3), as FLIP parameters.

    Where most pixels are exactly black (no geometry, no light), the median luminance is 0 and
    FLIP would sweep 24 stops: every difference in near-black pixels then counts fully (+1e-5 on
    a black background measured a FLIP mean of 0.64) and a 1080p frame takes 13 times as long
    (50 s instead of 3.8 s, 2 busy cores). There the median is taken over the lit pixels.
    """
    y = reference.astype(np.float64).reshape(-1, 3) @ _LUMA
    median = _upper_median(y)
    if median <= 0:
        median = _upper_median(y[y > 0])
    return {"startExposure": math.log2(_X_MAX / y.max()), "stopExposure": math.log2(_X_MAX / max(median, _FLT_EPS))}


def _flip():
    """NVIDIA's flip_evaluator, imported on first use (and named by its extra when missing)."""
    require("flip_evaluator", "render")
    import flip_evaluator

    return flip_evaluator


def flip_error(golden_rgb: np.ndarray, new_rgb: np.ndarray) -> tuple[np.ndarray, float]:
    """HDR-FLIP between two linear RGB images (H, W, 3): ``(error map (H, W), mean)``.

    Negative values are clipped (HDR-FLIP takes non-negative radiance). Exposures are
    :func:`flip_exposures` of the golden. If the golden is black, the new image serves as the
    reference (FLIP derives its exposures from the reference); two black images are identical
    to the eye (mean 0).
    """
    golden_rgb = np.ascontiguousarray(np.clip(golden_rgb, 0, None), dtype=np.float32)
    new_rgb = np.ascontiguousarray(np.clip(new_rgb, 0, None), dtype=np.float32)
    peaks = [float((img.astype(np.float64) @ _LUMA).max()) for img in (golden_rgb, new_rgb)]
    if max(peaks) < _FLIP_MIN_PEAK:
        return np.zeros(golden_rgb.shape[:2], np.float32), 0.0
    ref, test = (golden_rgb, new_rgb) if peaks[0] >= _FLIP_MIN_PEAK else (new_rgb, golden_rgb)
    flip = _flip()
    error, mean, _ = flip.evaluate(ref, test, "HDR", applyMagma=False, parameters=flip_exposures(ref))
    return np.asarray(error, np.float32).reshape(ref.shape[:2]), float(mean)


def _channel_problem(new: dict, golden: dict) -> str | None:
    missing, extra = sorted(set(golden) - set(new)), sorted(set(new) - set(golden))
    if not missing and not extra:
        return None
    parts = []
    if missing:
        parts.append(f"new lacks {', '.join(missing)}")
    if extra:
        parts.append(f"golden lacks {', '.join(extra)}")
    return "channel sets differ: " + "; ".join(parts)


def compare_images(new: dict, golden: dict, thresholds: Thresholds | None = None, name: str = "") -> FrameResult:
    """Compare two images given as ``{channel: (H, W) array}`` (as :func:`read_exr` returns).

    Returns a :class:`FrameResult` with metrics, the FLIP error map and the verdict.
    """
    th = thresholds or Thresholds()
    result = FrameResult(name=name)
    problems = []
    channel_problem = _channel_problem(new, golden)
    if channel_problem:
        problems.append(channel_problem)
    colour = _colour_channels(new, golden)
    if not all(c in colour for c in "RGB"):
        problems.append("no R, G, B colour channels in both images")
        return _finish(result, problems, [])
    n = np.stack([np.asarray(new[c], np.float32) for c in colour], axis=2)
    g = np.stack([np.asarray(golden[c], np.float32) for c in colour], axis=2)
    result.size = (n.shape[1], n.shape[0])
    if n.shape != g.shape:
        problems.append(f"size {n.shape[1]}x{n.shape[0]} differs from golden {g.shape[1]}x{g.shape[0]}")
        return _finish(result, problems, [])
    result.nonfinite = _nonfinite_pixels(n)
    if result.nonfinite:
        problems.append(f"new image has {result.nonfinite} pixels with NaN/Inf in {', '.join(colour)}")
    golden_bad = _nonfinite_pixels(g)
    if golden_bad:
        problems.append(f"golden has {golden_bad} pixels with NaN/Inf in {', '.join(colour)}")
    # Measure what is left once non-finite values are zeroed, so the report still shows a diff.
    n = np.nan_to_num(n, nan=0.0, posinf=0.0, neginf=0.0)
    g = np.nan_to_num(g, nan=0.0, posinf=0.0, neginf=0.0)
    diff = np.abs(n.astype(np.float64) - g)
    pixel = diff.max(axis=2)
    result.rmse = float(np.sqrt(np.mean(diff**2)))
    result.max_diff = float(pixel.max())
    result.percent_fail = float(100.0 * np.count_nonzero(pixel > th.fail) / pixel.size)
    result.percent_warn = float(100.0 * np.count_nonzero(pixel > th.warn) / pixel.size)
    result.error_map, result.flip = flip_error(g[..., :3], n[..., :3])

    if result.percent_fail > th.failpercent:
        problems.append(
            f"{result.percent_fail:.3g}% of pixels differ by more than {th.fail:g} (allowed {th.failpercent:g}%)"
        )
    hard = int(np.count_nonzero(pixel > th.hardfail))
    if hard:
        problems.append(f"{hard} pixels differ by more than hardfail {th.hardfail:g} (max {result.max_diff:.3g})")
    if result.flip > th.flip:
        problems.append(f"FLIP mean {result.flip:.4f} exceeds {th.flip:g}")
    warnings = []
    if result.percent_warn > th.warnpercent:
        warnings.append(
            f"{result.percent_warn:.3g}% of pixels differ by more than warn {th.warn:g} (allowed {th.warnpercent:g}%)"
        )
    return _finish(result, problems, warnings)


def _finish(result: FrameResult, problems: list[str], warnings: list[str]) -> FrameResult:
    result.verdict = "fail" if problems else ("warn" if warnings else "pass")
    result.messages = problems or warnings
    return result


def _check_quality(result: FrameResult, manifest: dict, figures: dict | None) -> None:
    """Fail a frame whose coat-quality figures exceed the job's ``quality:`` thresholds (as recorded
    in the manifest), so a coat regression is caught even when the image would pass."""
    if figures is None:
        return
    result.quality = figures
    found = [f"coat quality: {p}" for p in quality_problems(figures, manifest.get("quality") or {})]
    if found:
        earlier = result.messages if result.verdict == "fail" else []
        result.verdict, result.messages = "fail", [*earlier, *found]


def _severity(result: FrameResult) -> tuple:
    """Sort key, worst first: failures, then warnings; structural failures before measured
    ones; then by FLIP mean and the share of failing pixels."""
    return (
        -VERDICTS.index(result.verdict),
        result.measured,
        -(result.flip or 0.0),
        -(result.percent_fail or 0.0),
        result.name,
    )


def thresholds_for(out_dir, overrides: dict | None = None) -> Thresholds:
    """The thresholds for checking a run: the job's ``check:`` section (copied into
    the run's manifest as ``"check"``) if any, else the defaults, then ``overrides`` (e.g.
    command-line options; ``None`` values are ignored)."""
    out_dir = Path(out_dir)
    manifest = RunDir(out_dir).read_manifest()
    base = Thresholds.from_mapping(manifest.get("check"), where=f"{RunDir(out_dir).manifest_path}: check")
    return Thresholds.from_mapping(overrides, where="command line", base=base)


def check_dirs(out_dir, golden_dir, thresholds: Thresholds | None = None, report_dir=None) -> CheckReport:
    """Compare every frame of the run in ``out_dir`` with the golden of the same name in ``golden_dir``.

    ``thresholds`` defaults to :func:`thresholds_for` ``(out_dir)``. Writes per-frame diff
    heatmaps and ``report.html`` into ``report_dir`` (default ``OUT/check/``). Raises
    :class:`FarmcoatError` for bad input (missing folders, nothing to compare).
    """
    out_dir, golden_dir = Path(out_dir), Path(golden_dir)
    frames_dir = RunDir(out_dir).frames_dir
    if not frames_dir.is_dir():
        raise FarmcoatError(f"{frames_dir}: folder: not found (expected the rendered frames of a run)")
    if not golden_dir.is_dir():
        raise FarmcoatError(f"{golden_dir}: folder: golden directory not found")
    th = thresholds if thresholds is not None else thresholds_for(out_dir)
    run = RunDir(out_dir)
    report_dir = run.refuse_own(report_dir, "check --report") if report_dir is not None else out_dir / "check"
    new_files, golden_files = exr_files(frames_dir), exr_files(golden_dir)
    if not new_files and not golden_files:
        raise FarmcoatError(f"{frames_dir}: frames: no EXR frames here nor in {golden_dir}; nothing to check")

    manifest = run.read_manifest()
    measured = {
        exr.name: r["quality"]
        for r in manifest.get("frames", {}).values()
        if "quality" in r and (exr := run.output(r, "exr")) is not None
    }
    results = []
    for name in sorted(set(new_files) | set(golden_files)):
        new, new_problem = _load(new_files.get(name))
        golden, golden_problem = _load(golden_files.get(name))
        if name not in golden_files:
            golden_problem = f"no golden {golden_dir / name} for this new frame (bless it if intended)"
        if name not in new_files:
            new_problem = f"new frame {frames_dir / name} is missing (its golden exists)"
        problems = [p for p in (new_problem, golden_problem) if p]
        result = _finish(FrameResult(name=name), problems, []) if problems else compare_images(new, golden, th, name)
        _check_quality(result, manifest, measured.get(name))
        results.append(report.attach_images(result, new, golden, report_dir))
    results.sort(key=_severity)
    checked = CheckReport(frames=results, thresholds=th, out_dir=out_dir, golden_dir=golden_dir)
    checked.report_path = report.write_html(checked, report_dir / "report.html")
    return checked


def _load(path: Path | None) -> tuple[dict | None, str | None]:
    """Read an EXR: ``(channels, None)``, or ``(None, why not)`` when unreadable; no path: both None."""
    if path is None:
        return None, None
    try:
        return read_exr(path), None
    except FarmcoatError as exc:
        return None, str(exc)


def _bless_problem(run: RunDir, key: str, entry: dict) -> tuple[str | None, Path | None]:
    """Why frame ``key`` of the manifest cannot be blessed (None if it can), and its EXR path."""
    if entry.get("status") != "done":
        error = f": {entry['error']}" if entry.get("error") else ""
        return f"frame {key}: status {entry.get('status')!r}{error}", None
    path = run.output(entry, "exr")
    if path is None:
        return f"frame {key}: no EXR output recorded in the run directory", None
    if not path.is_file():
        return f"frame {key}: {path} is missing", None
    try:
        channels = read_exr(path)
    except FarmcoatError as exc:
        return f"frame {key}: {exc}", None
    colour = [c for c in COLOUR if c in channels]
    if colour:
        bad = _nonfinite_pixels(np.stack([channels[c] for c in colour], axis=2))
        if bad:
            return f"frame {key}: {path.name} has {bad} pixels with NaN/Inf", None
    return None, path


def _frame_order(key: str) -> tuple:
    return (0, int(key), "") if key.isdigit() else (1, 0, key)


def _blessed_frames(meta_path: Path) -> dict:
    """The per-golden records of an existing ``golden.json`` (kept for frames not re-blessed)."""
    try:
        frames = json.loads(meta_path.read_text(encoding="utf-8")).get("frames", {})
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, AttributeError):
        return {}  # absent or corrupt: rewritten from this bless
    return frames if isinstance(frames, dict) else {}


def bless(out_dir, golden_dir, metadata: dict | None = None, frames=None) -> list[Path]:
    """Accept a run's frames as the goldens of ``golden_dir``; return the golden paths written.

    ``frames`` (frame numbers; default every frame in the run's manifest) must all have
    rendered cleanly (status ``done``, EXR present and readable, no NaN/Inf in colour), otherwise
    nothing is written and :class:`FarmcoatError` lists every refused frame. Each EXR is copied
    atomically; ``golden.json`` records farmcoat version, Mitsuba variant, spp, seed and job hash
    from the manifest (plus ``metadata``) and each golden's frame, job hash and SHA-256.
    """
    out_dir, golden_dir = Path(out_dir), Path(golden_dir)
    run = RunDir(out_dir)
    manifest_path = run.manifest_path
    manifest = run.read_manifest(required=True)
    entries = manifest.get("frames", {})
    if golden_dir.exists() and not golden_dir.is_dir():
        raise FarmcoatError(f"{golden_dir}: golden: exists and is not a folder")
    run.refuse_own(golden_dir, "bless --golden")
    keys = sorted(entries, key=_frame_order) if frames is None else [str(f) for f in frames]
    unknown = [k for k in keys if k not in entries]
    if unknown:
        raise FarmcoatError(f"{manifest_path}: frames: {', '.join(unknown)} not in this run")
    if not keys:
        raise FarmcoatError(f"{manifest_path}: frames: no frames to bless")
    checked = [(k, *_bless_problem(run, k, entries[k])) for k in keys]
    refused = [problem for _, problem, _ in checked if problem]
    if refused:
        raise FarmcoatError(f"{manifest_path}: frames: refusing to bless, not rendered cleanly: {'; '.join(refused)}")

    meta_path = golden_dir / GOLDEN_META
    previous = _blessed_frames(meta_path)
    written = []
    for key, _, src in checked:
        dst = golden_dir / src.name
        with atomic_path(dst) as tmp:
            shutil.copyfile(src, tmp)
        previous[dst.name] = {
            "frame": int(key) if key.isdigit() else key,
            "job_hash": manifest.get("job_hash"),
            "sha256": file_sha256(dst),
        }
        written.append(dst)
    record = {k: manifest.get(k) for k in ("job", "job_hash", "farmcoat", "variant", "spp", "seed")}
    # The variant is recorded per frame (each worker picks its own); name those blessed.
    variants = sorted({entries[k].get("variant") for k in keys if entries[k].get("variant")})
    record["variant"] = record["variant"] or ", ".join(variants) or None
    record.update(metadata or {})
    record["frames"] = dict(sorted(previous.items()))
    try:
        text = json.dumps(record, indent=2, sort_keys=False) + "\n"
    except TypeError as exc:
        raise FarmcoatError(f"bless: metadata: not JSON-serialisable ({exc})") from None
    atomic_write_text(meta_path, text)
    return written
