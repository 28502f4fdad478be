"""The job hash: the validated job in canonical JSON together with the contents of every file it reads."""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

from pydantic import BaseModel

from ..fileio import file_sha256
from .schema import Job

#: Fields added after 0.1.0, by model: hashed only when a job sets them to something other than their
#: default, so a job written before them keeps its hash (and its finished frames stay up to date).
LATER_FIELDS = {
    "Job": {"quality", "export"},
    "RenderSpec": {"channel_names", "exr_parts", "exr_compression", "colorspace", "lod"},
    "FieldSpec": {"cutoff"},
    "CoatSpec": {"max_stem", "untangle"},
    "QualitySpec": {"max_body_crossings"},
    "MaterialSpec": {
        "tip_colour",
        "tip_length",
        "bars",
        "bar_colour",
        "bar_width",
        "outline",
        "barbs",
        "barb_gap",
        "colour_map",
        "colour_map_strength",
        "colour_regions",
    },
}


def _tag(name: str) -> str:
    """A model's name in the hash: as it was before the schema types were named ``*Spec``, so that
    the same job keeps the same hash (and its frames stay up to date)."""
    return "FieldParams" if name == "FieldSpec" else name.removesuffix("Spec")


def _canonical(obj, base: Path):
    """The model as plain JSON values, paths relative to the job file (so moving a job directory
    does not change its hash; file contents are hashed separately)."""
    if isinstance(obj, BaseModel):
        later = LATER_FIELDS.get(type(obj).__name__, ())
        fields = {
            name: _canonical(getattr(obj, name), base)
            for name, info in type(obj).model_fields.items()
            if not (name in later and getattr(obj, name) == info.default)
        }
        return {"@": _tag(type(obj).__name__), **fields}
    if isinstance(obj, (list, tuple)):
        return [_canonical(item, base) for item in obj]
    if isinstance(obj, dict):
        return {str(k): _canonical(v, base) for k, v in obj.items()}
    if isinstance(obj, Path):
        return Path(os.path.relpath(obj, base)).as_posix()
    return obj


def job_hash(job: Job) -> str:
    """sha256 (hex) of the validated job in canonical JSON together with the contents of every file
    it reads: the same job and inputs give the same hash in any process, on any machine."""
    base = job.path.parent if job.path is not None else Path.cwd()
    files = {Path(os.path.relpath(p, base)).as_posix(): file_sha256(p) for p in job.input_files()}
    document = {"job": _canonical(job, base), "files": files}
    blob = json.dumps(document, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(blob.encode("utf-8")).hexdigest()
