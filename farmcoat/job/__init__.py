"""The job file: its schema, loading with YAML line numbers, one-line errors, overrides and the job hash.

A job is one YAML file that says everything about a shot. :func:`load_job` parses it, validates it
against the ``*Spec`` models of :mod:`farmcoat.job.schema` and returns a :class:`Job`; every problem
becomes one :class:`~farmcoat.errors.FarmcoatError` line ``job.yaml:12: coats[0].field.n2: must be > 0
(got 0)``. Paths in the file are relative to the file's directory and come out absolute. Files the
job reads (mesh, template, mask, environment map) must exist. Checks that need the mesh itself
(vertex in range, frames inside the animation, a valid template) belong to ``farmcoat validate``,
which can name the place in the file with :meth:`Job.where` / :meth:`Job.error`.

Keyframable values (field parameters, coat scale, camera origin, target and fov) are either a plain
value or a curve (:mod:`farmcoat.job.tracks`); :func:`value_at` evaluates either.

The package: ``vocabulary`` (validated numbers, paths, the base model), ``tracks`` (keyframes),
``schema`` (the models), ``yamltext`` (the safe YAML loader: no alias bombs, bounded nesting, one line
for every bad byte or scalar), ``lines`` and ``loader`` (YAML with line numbers, one-line errors),
``overrides`` (``--set``), ``hashing`` (the job hash).
"""

from __future__ import annotations

from .._extras import require

require("yaml", "jobs")
require("pydantic", "jobs")

from .hashing import job_hash  # noqa: E402 (after the extra's check)
from .loader import load_job, load_keys_file, read_mask  # noqa: E402
from .overrides import parse_override  # noqa: E402
from .schema import (  # noqa: E402
    ROOT_SELECTORS,
    AreaLightSpec,
    BodySpec,
    CameraSpec,
    CheckSpec,
    CoatSpec,
    ColourRegionSpec,
    ConstantLightSpec,
    DirectionalLightSpec,
    EnvmapLightSpec,
    ExportSpec,
    FieldSpec,
    Job,
    KeyFrameSpec,
    KeysFileSpec,
    KeySpec,
    LightSpec,
    LodSpec,
    MaterialSpec,
    QualitySpec,
    RegionSpec,
    RenderSpec,
    RootsSpec,
)
from .tracks import Track, VectorTrack, value_at  # noqa: E402

__all__ = [
    "ROOT_SELECTORS",
    "AreaLightSpec",
    "BodySpec",
    "CameraSpec",
    "CheckSpec",
    "CoatSpec",
    "ColourRegionSpec",
    "ConstantLightSpec",
    "DirectionalLightSpec",
    "EnvmapLightSpec",
    "ExportSpec",
    "FieldSpec",
    "Job",
    "KeyFrameSpec",
    "KeySpec",
    "KeysFileSpec",
    "LightSpec",
    "LodSpec",
    "MaterialSpec",
    "QualitySpec",
    "RegionSpec",
    "RenderSpec",
    "RootsSpec",
    "Track",
    "VectorTrack",
    "job_hash",
    "load_job",
    "load_keys_file",
    "parse_override",
    "read_mask",
    "value_at",
]
