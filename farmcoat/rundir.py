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

The manifest is checked when read (:meth:`RunDir.read_manifest`): one that is not a manifest (over
:data:`MAX_MANIFEST_BYTES`, not JSON, not a mapping, a field of the wrong type, a frame key that is
not a frame number) is one :class:`FarmcoatError` line naming ``manifest.json`` and the field, for
every command that reads it (check, preview, bless, assemble), with one exception: a run (``run``,
``frame``, ``submit`` and the farm's tasks) treats a frame *record* that is not one as absent, since
it only learns from it whether the frame is up to date, and computes the frame again and replaces
the record (a record of no frame of the job is dropped at the next merge). A manifest that is not
one as a whole is refused by a run too: the folder may not be a run directory at all. An output a
record names that resolves outside the run directory (``/etc/passwd``, ``../x``, a link out) is no
output of the run: it counts as missing (so the frame is not up to date).

No command writes a user-named output (``assemble --usd``, ``preview --sheet``, ``bless --golden``,
...) over the run's own files: :meth:`RunDir.refuse_own`.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, cast

from .errors import FarmcoatError
from .fileio import atomic_write_text, file_lock, temporary_name
from .frameranges import MIN_FRAME

MANIFEST = "manifest.json"
LOCK = ".manifest.lock"
#: The folder of the run's shot plans (farmcoat.shotplan).
PLAN_FOLDER = "plan"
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


#: What a run directory holds of its own: no other output may be written there (:meth:`RunDir.refuse_own`).
RESERVED = (MANIFEST, LOCK, f"{PLAN_FOLDER}/", *dict.fromkeys(f"{folder}/" for folder, _ in LAYOUT.values()))
#: The largest manifest read: a frame's record is about a kilobyte, so this holds tens of
#: thousands of frames, and a larger file is not a manifest (nor read into memory whole).
MAX_MANIFEST_BYTES = 64 * 2**20
#: The manifest's job-level fields that commands read, and the JSON types they may have.
_HEADER_FIELDS: dict[str, tuple[type, ...]] = {
    "job": (str,),
    "job_hash": (str,),
    "farmcoat": (str,),
    "variant": (str, type(None)),
    "check": (dict, type(None)),
    "quality": (dict, type(None)),
    "plan": (dict,),
}
#: A frame record's fields that commands read, and the JSON types they may have.
_RECORD_FIELDS: dict[str, tuple[type, ...]] = {
    "status": (str,),
    "input_hash": (str,),
    "outputs": (dict,),
    "error": (str, type(None)),
    "failure": (str,),
    "variant": (str, type(None)),
    "quality": (dict,),
}
_FRAME_KEY = re.compile(r"0|-?[1-9][0-9]*")  # str(frame), as merge writes it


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
        # Absolute once, against the current directory: every path made from it is then the same
        # file in any process and in any function that takes paths relative to the run directory.
        self.root = Path(root).absolute()
        self._real_dirs: dict[str, str] = {}  # folder -> where it resolves (see output)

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
    def read_manifest(self, required: bool = False, strict: bool = True) -> dict[str, Any]:
        """The manifest (``{}`` when there is none, unless ``required``), checked: one line naming
        ``manifest.json`` and the field when it is not a manifest (see the module's docstring).
        Not ``strict`` (a run's reading): its job-level fields go unchecked (the run writes its
        own) and frame records that are not records are left out, as if absent."""
        path = self.manifest_path
        if not path.is_file():
            if required:
                raise FarmcoatError(f"{path}: file: not found (written by `farmcoat run`)")
            return {}
        try:
            with path.open("rb") as fh:
                raw = fh.read(MAX_MANIFEST_BYTES + 1)  # bounded: never a huge file into memory
        except OSError as exc:
            raise FarmcoatError(f"{path}: file: not readable ({exc.strerror or exc})") from None
        if len(raw) > MAX_MANIFEST_BYTES:
            raise FarmcoatError(f"{path}: file: larger than {MAX_MANIFEST_BYTES >> 20} MiB, not a manifest")
        try:
            data = json.loads(raw.decode("utf-8"))
        except (UnicodeDecodeError, ValueError, RecursionError) as exc:
            # ValueError: bad JSON, or an integer of more digits than Python converts
            raise FarmcoatError(f"{path}: file: not readable JSON ({' '.join(str(exc).split())[:200]})") from None
        if not isinstance(data, dict):
            raise FarmcoatError(f"{path}: must be a mapping of the job's fields and frames, not {_kind(data)}")
        frames = data.get("frames", {})
        if not isinstance(frames, dict):
            raise FarmcoatError(f"{path}: frames: must be a mapping of frame number to record, not {_kind(frames)}")
        problem = _field_problem(data, _HEADER_FIELDS, "") if strict else None
        if problem:
            raise FarmcoatError(f"{path}: {problem}")
        for key, record in list(frames.items()):
            problem = record_problem(key, record)
            if problem and strict:
                raise FarmcoatError(f"{path}: {problem}")
            if problem:
                del frames[key]
        return data

    def records(self, strict: bool = True) -> dict[str, dict[str, Any]]:
        """The per-frame records of the manifest, by frame number as text (``strict``: as for
        :meth:`read_manifest`)."""
        return cast("dict[str, dict[str, Any]]", self.read_manifest(strict=strict).get("frames", {}))

    def record(self, frame: int) -> dict[str, Any] | None:
        """Frame ``frame``'s record as a run reads it (None: none, or one that is not a record),
        read under the manifest's lock (so never half-merged)."""
        with file_lock(self.root / LOCK):
            return self.records(strict=False).get(str(frame))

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
            previous = self.records(strict=False)  # a record that is not one is replaced or dropped
            frames = {f: r for f, r in previous.items() if keep is None or keep(int(f), r)}
            frames.update({str(f): r for f, r in records.items()})
            manifest = {**header, "frames": frames}
            atomic_write_text(self.manifest_path, json.dumps(manifest, indent=2, sort_keys=True) + "\n")
        return manifest

    def output(self, record: Mapping[str, Any], kind: str) -> Path | None:
        """The file of ``kind`` that a (checked) ``record`` names as its output; None when it names
        none, or one that resolves outside the run directory (no output of this run: missing)."""
        rel = record.get("outputs", {}).get(kind)
        if not rel:
            return None
        # Text, not pathlib, and each folder resolved once (a run's thousands of outputs share a
        # few), the file itself only when it is a link: a few microseconds and one lstat an output.
        path = os.path.join(self.root, rel)
        folder, name = os.path.split(path)
        real = (
            os.path.realpath(path)
            if name in ("", "..") or os.path.islink(path)
            else os.path.join(self._real_dir(folder), name)
        )
        root = self._real_dir(str(self.root))
        inside = real == root or real.startswith(root.rstrip(os.sep) + os.sep)
        return Path(path) if inside else None

    def _real_dir(self, folder: str) -> str:
        real = self._real_dirs.get(folder)
        if real is None:
            real = self._real_dirs[folder] = os.path.realpath(folder)
        return real

    def is_done(self, record: Mapping[str, Any] | None, input_hash: str) -> bool:
        """A frame is done when its record has status done, the same input hash, and its outputs
        exist in the run directory."""
        if not record or record.get("status") != "done" or record.get("input_hash") != input_hash:
            return False
        kinds = record.get("outputs", {})
        return all((path := self.output(record, kind)) is not None and path.is_file() for kind in kinds)

    def refuse_own(self, path: str | Path, where: str) -> Path:
        """``path``, refused in one line when writing it would overwrite the run's own files: the
        manifest and its lock, any file the manifest records as an output, anything in (or being)
        one of the run's folders (``frames/``, ``coats/``, ``usd/``, ``logs/``)."""
        real, root = Path(path).resolve(), self.root.resolve()
        records = self.records(strict=False).values()
        recorded = {p.resolve() for r in records for k in r.get("outputs", {}) if (p := self.output(r, k)) is not None}
        if real in recorded or any(real.is_relative_to(root / name) for name in RESERVED):
            raise FarmcoatError(
                f"{where}: {path}: would overwrite the files of the run in {self.root} (its {', '.join(RESERVED)} "
                "and every output its manifest records); choose a path elsewhere"
            )
        return Path(path)

    # -- listings ------------------------------------------------------------------------------------
    def done_exrs(self) -> list[Path]:
        """The EXR frames of the run in frame order: those the manifest records as done, or, without
        a manifest, every ``frames/*.exr``."""
        records = self.records()
        if records:
            found = (self.output(r, "exr") for r in records.values() if r.get("status") == "done")
            paths = [p for p in found if p is not None]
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


def record_problem(key: str, record: object) -> str | None:
    """What is wrong with frame record ``key`` of a manifest (``frames.KEY.FIELD: ...``), or None."""
    if not _FRAME_KEY.fullmatch(key):
        return f"frames: {key!r:.60} is not a frame number"
    if not isinstance(record, dict):
        return f"frames.{key}: must be a mapping (the frame's record), not {_kind(record)}"
    problem = _field_problem(record, _RECORD_FIELDS, f"frames.{key}.")
    if problem:
        return problem
    for kind, rel in record.get("outputs", {}).items():
        field = f"frames.{key}.outputs.{kind if kind.isprintable() else repr(kind):.60}"
        if not isinstance(rel, str):
            return f"{field}: must be a path (text), not {_kind(rel)}"
        if "\0" in rel:
            return f"{field}: {rel!r:.80} holds a NUL character, not a path"
    return None


def _field_problem(mapping: Mapping[str, Any], fields: Mapping[str, tuple[type, ...]], prefix: str) -> str | None:
    """The first of ``fields`` whose value in ``mapping`` is of none of its JSON types, as a message."""
    for field, types in fields.items():
        if field in mapping and not isinstance(mapping[field], types):
            wanted = " or ".join(_KINDS[t] for t in types)
            return f"{prefix}{field}: must be {wanted}, not {_kind(mapping[field])}"
    return None


_KINDS = {dict: "a mapping", list: "a list", str: "text", bool: "true or false", type(None): "null"}


def _kind(value: object) -> str:
    """What JSON calls ``value``'s type, in words."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return _KINDS.get(type(value), type(value).__name__)
    return "a number"
