"""The run directory: the one module that knows its layout and its manifest.

A run directory (a job's ``output``, or ``--out``) holds::

    frames/NAME.####.exr   (and .png)   the rendered frames
    coats/NAME.####.ply                 the coats, when asked for (or when the job has no render)
    usd/NAME.####.usd                   the coats and body as USD, when the job's export: asks
    logs/NAME.####.log                  one log per frame
    manifest.json                       the job's hash and versions, and one record per frame
    .manifest.lock                      taken while the manifest is merged

Frame records are merged into the manifest under an exclusive lock, so frames finishing in several
processes (local workers, farm workers, SLURM array tasks) all land. Every file is written
atomically (:mod:`farmcoat.fileio`): a killed write leaves only a ``.NAME.*.tmp*`` file, which
:meth:`RunDir.remove_partial` and :meth:`RunDir.stale_temps` find.
"""

from __future__ import annotations

import json
import re
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, cast

from .errors import FarmcoatError
from .fileio import atomic_write_text, file_lock, temporary_name
from .frameranges import MIN_FRAME

MANIFEST = "manifest.json"
LOCK = ".manifest.lock"
#: kind of output -> (folder, extension)
LAYOUT = {
    "exr": ("frames", ".exr"),
    "png": ("frames", ".png"),
    "coat": ("coats", ".ply"),
    "log": ("logs", ".log"),
    "usd": ("usd", ".usd"),
}
#: What the golden check's heatmap of a frame adds to the frame's name (in a report's folder, farmcoat.report).
HEATMAP = ".diff.png"


def longest_files(name: str) -> list[Path]:
    """The longest paths, relative to a run directory, of the files farmcoat writes for a job named
    ``name``: the temporaries of the atomic writes (:func:`farmcoat.fileio.temporary_name`) of each
    output of the widest frame number, and of the golden check's heatmap of it."""
    outputs = RunDir("").frame_paths(name, MIN_FRAME)
    files = [*outputs.values(), Path(outputs["exr"].stem + HEATMAP)]
    return [file.parent / temporary_name(file) for file in files]


def exr_files(folder: Path) -> dict[str, Path]:
    """The EXR files of a folder by name, leaving out the temporaries of writes in progress."""
    # Names starting with "." are atomic_path temporaries.
    return {p.name: p for p in sorted(Path(folder).glob("*.exr")) if not p.name.startswith(".")}


def is_temporary(path: Path) -> bool:
    """Whether ``path`` is the temporary of an atomic write (see :func:`farmcoat.fileio.atomic_path`)."""
    return path.name.startswith(".") and ".tmp" in path.name


class RunDir:
    """A run directory at ``root``: paths, the manifest, and what is up to date."""

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)

    def __repr__(self) -> str:
        return f"RunDir({str(self.root)!r})"

    @property
    def manifest_path(self) -> Path:
        return self.root / MANIFEST

    @property
    def frames_dir(self) -> Path:
        return self.root / LAYOUT["exr"][0]

    # -- paths ---------------------------------------------------------------------------------------
    def frame_paths(self, name: str, frame: int) -> dict[str, Path]:
        """Where frame ``frame`` of job ``name`` writes each kind of output (``exr``, ``png``, ``coat``, ``log``)."""
        stem = f"{name}.{frame:04d}"
        return {kind: self.root / folder / f"{stem}{ext}" for kind, (folder, ext) in LAYOUT.items()}

    def checked_frame_paths(self, name: str, frame: int, source: object = "job") -> dict[str, Path]:
        """:meth:`frame_paths`, each checked to resolve inside the run directory, so that neither a
        job's names nor a symbolic link under the directory can send a write elsewhere."""
        root = self.root.resolve()
        paths = self.frame_paths(name, frame)
        for kind, path in paths.items():
            real = path.resolve()
            if not real.is_relative_to(root):
                raise FarmcoatError(
                    f"{source}: output: frame {frame}'s {kind} file {path} resolves to {real}, "
                    f"outside the output directory {root}"
                )
        return paths

    def relative(self, path: Path) -> str:
        """``path`` relative to the run directory, as the manifest records outputs."""
        return Path(path).relative_to(self.root).as_posix()

    # -- the manifest ----------------------------------------------------------------------------------
    def read_manifest(self, required: bool = False) -> dict[str, Any]:
        """The manifest (``{}`` when there is none, unless ``required``); one-line errors when it is
        unreadable or not a manifest."""
        path = self.manifest_path
        if not path.is_file():
            if required:
                raise FarmcoatError(f"{path}: file: not found (written by `farmcoat run`)")
            return {}
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise FarmcoatError(f"{path}: file: not readable JSON ({exc})") from None
        if not isinstance(data, dict) or not isinstance(data.get("frames", {}), dict):
            raise FarmcoatError(f"{path}: frames: must be a mapping of frame number to status")
        return data

    def records(self) -> dict[str, dict[str, Any]]:
        """The per-frame records of the manifest, by frame number as text."""
        return cast("dict[str, dict[str, Any]]", self.read_manifest().get("frames", {}))

    def record(self, frame: int) -> dict[str, Any] | None:
        """Frame ``frame``'s record, read under the manifest's lock (so never half-merged)."""
        with file_lock(self.root / LOCK):
            return self.records().get(str(frame))

    def merge(
        self,
        header: Mapping[str, Any],
        records: Mapping[int, dict[str, Any]],
        keep: Callable[[int, dict[str, Any]], bool] | None = None,
    ) -> dict[str, Any]:
        """Merge per-frame ``records`` into the manifest under its lock and write it atomically.

        ``header`` replaces the manifest's job-level fields; earlier records for which ``keep(frame,
        record)`` is false (records of another version of the job) are dropped. Returns the manifest.
        """
        with file_lock(self.root / LOCK):
            previous = self.records()
            frames = {f: r for f, r in previous.items() if keep is None or keep(int(f), r)}
            frames.update({str(f): r for f, r in records.items()})
            manifest = {**header, "frames": frames}
            atomic_write_text(self.manifest_path, json.dumps(manifest, indent=2, sort_keys=True) + "\n")
        return manifest

    def is_done(self, record: Mapping[str, Any] | None, input_hash: str) -> bool:
        """A frame is done when its record has status done, the same input hash, and its outputs exist."""
        if not record or record.get("status") != "done" or record.get("input_hash") != input_hash:
            return False
        return all((self.root / rel).is_file() for rel in record.get("outputs", {}).values())

    # -- listings ------------------------------------------------------------------------------------
    def done_exrs(self) -> list[Path]:
        """The EXR frames of the run in frame order: those the manifest records as done, or, without
        a manifest, every ``frames/*.exr``."""
        records = self.records()
        if records:
            paths = [
                self.root / r["outputs"]["exr"]
                for r in records.values()
                if r.get("status") == "done" and "exr" in r.get("outputs", {})
            ]
        else:
            paths = list(exr_files(self.frames_dir).values())
        if not paths:
            raise FarmcoatError(f"{self.frames_dir}: no EXR frames to preview")
        return sorted(paths, key=_frame_order)

    def stale_temps(self, paths: Mapping[str, Path]) -> list[Path]:
        """Temporary files that a killed earlier attempt at writing ``paths`` left."""
        return [
            tmp for path in paths.values() if path.parent.is_dir() for tmp in path.parent.glob(f".{path.name}.*.tmp*")
        ]

    def remove_partial(self) -> None:
        """Remove the temporaries of every write killed mid-way (after Ctrl-C of a run)."""
        for tmp in self.root.rglob(".*.tmp*"):
            tmp.unlink(missing_ok=True)


def frame_label(path: str | Path) -> str:
    """The frame number in an EXR name (the last run of digits: ``frame_0012.exr`` -> ``12``), else the stem."""
    digits = re.findall(r"(?:(?<=\.)-)?\d+", Path(path).stem)
    return str(int(digits[-1])) if digits else Path(path).stem


def _frame_order(path: Path) -> tuple[int, int, str]:
    label = frame_label(path)
    return (0, int(label), path.name) if label.lstrip("-").isdigit() else (1, 0, path.name)
