"""The job file's JSON Schema, for editors: with ``# yaml-language-server: $schema=...`` at the top
of a job, YAML editors complete and check it as it is typed.

pydantic writes the schema of the models; a few of the job file's shorthands are read by
validators before the models see them, so they are added here: a keyframe track may be its list
of keys alone (``origin: [{frame: 1, value: [...]}, ...]``), ``frames`` may be a frame number, and
a coat's ``roots`` may be ``all`` (or left empty). The schema is looser than :func:`load_job` in
what only the loader can check (files exist, ranges parse, keys resolve); it never refuses a job
that loads.
"""

from __future__ import annotations

import copy
import json
from typing import Any

from .schema import Job

__all__ = ["SCHEMA_ID", "job_json_schema", "job_json_schema_text"]

#: Where the schema says it comes from (``$id``).
SCHEMA_ID = "https://farmcoat.invalid/job.schema.json"


def _track_or_keys(track: dict[str, Any]) -> dict[str, Any]:
    """A track's schema that also takes its list of keys alone (``Track._from_list``)."""
    keys = copy.deepcopy(track["properties"]["curve"])
    keys.pop("title", None)
    shorthand = {**keys, "description": "The track's keys alone: a list of {frame, value}."}
    return {
        "title": track.get("title"),
        "description": track.get("description"),
        "anyOf": [{k: v for k, v in track.items() if k not in ("title", "description")}, shorthand],
    }


def job_json_schema() -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of a job file."""
    schema = Job.model_json_schema(mode="validation")
    defs = schema["$defs"]
    for name in ("Track", "VectorTrack"):
        defs[name] = _track_or_keys(defs[name])
    frames = schema["properties"]["frames"]
    frames.pop("type")
    frames["anyOf"] = [{"type": "string"}, {"type": "integer"}]
    frames.setdefault("description", "The frames: a range such as 1-48, 1-48x2 or 1,5,10-20, or one frame number.")
    roots = defs["CoatSpec"]["properties"]["roots"]
    placement = {k: roots.pop(k) for k in list(roots) if k not in ("title", "description", "default")}
    roots["anyOf"] = [placement, {"const": "all"}, {"type": "null"}]
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", "$id": SCHEMA_ID, **schema}


def job_json_schema_text() -> str:
    """:func:`job_json_schema` as JSON text, keys sorted, ending in a newline."""
    return json.dumps(job_json_schema(), indent=2, sort_keys=True) + "\n"
