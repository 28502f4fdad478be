"""The job file: its schema, loading with YAML line numbers, one-line errors, and the job hash.

A job is one YAML file that says everything about a shot. :func:`load_job` parses it, validates it
against the pydantic models below and returns a :class:`Job`; every problem becomes one
:class:`~farmcoat.errors.FarmcoatError` line ``job.yaml:12: coats[0].field.n2: must be > 0 (got 0)``.
Paths in the file are relative to the file's directory and come out absolute. Files the job reads
(mesh, template, mask, environment map) must exist. Checks that need the mesh itself (vertex in range,
frames inside the animation, a valid template) belong to ``farmcoat validate``, which can name the
place in the file with :meth:`Job.where` / :meth:`Job.error`.

Keyframable values (field parameters, coat scale, camera origin, target and fov) are either a plain
value or a curve, written as a list ``[{frame: 1, value: 0.5}, {frame: 48, value: 2}]`` (linear) or a
mapping ``{interpolation: smooth, curve: [...]}``; :func:`value_at` evaluates either (farmcoat.keys
describes the interpolation modes; none overshoots a keyframe value, so bounds checked on the keyframes
hold at every frame).
"""

import difflib
import hashlib
import json
import os
import re
from pathlib import Path
from typing import Annotated, Literal, Optional, Union

import numpy as np
import yaml
from pydantic import (
    AfterValidator,
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Discriminator,
    Field,
    PlainValidator,
    PrivateAttr,
    Tag,
    ValidationError,
    ValidationInfo,
    model_validator,
)
from pydantic_core import PydanticCustomError

from .errors import FarmcoatError
from .fileio import file_sha256
from .frames import parse_frames
from .keys import KeyCurve, interpolate

# ---------------------------------------------------------------------------------------------------
# Validation helpers. Problems are raised as PydanticCustomError("farmcoat", message, {"at": path}):
# ``at`` is the part of the path below the validated value (a keyframe inside a curve, a key of a
# mapping), so the error can point at the exact YAML line.


def _fail(message: str, *at) -> PydanticCustomError:
    return PydanticCustomError("farmcoat", message, {"at": at})


def _show(value) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _num(x) -> str:
    return str(x) if isinstance(x, int) else f"{x:g}"


def _not_bool(value):
    # pydantic would read true as 1; a boolean where a number belongs is a mistake.
    if isinstance(value, bool):
        raise _fail(f"must be a number (got {str(value).lower()})")
    return value


def _limits(gt=None, ge=None, lt=None, le=None):
    """A function giving the problem with a number (or None) for the given bounds."""
    tests = [
        (gt, ">", lambda x, b: x > b),
        (ge, ">=", lambda x, b: x >= b),
        (lt, "<", lambda x, b: x < b),
        (le, "<=", lambda x, b: x <= b),
    ]

    def problem(x):
        for bound, sym, ok in tests:
            if bound is not None and not ok(x, bound):
                return f"must be {sym} {_num(bound)} (got {_num(x)})"
        return None

    return problem


def _checked(problem):
    def check(x):
        found = problem(x)
        if found:
            raise _fail(found)
        return x

    return AfterValidator(check)


def _number(kind=float, **bounds):
    return Annotated[kind, BeforeValidator(_not_bool), _checked(_limits(**bounds))]


Real = _number()
Int = _number(int)
Positive = _number(gt=0)
NonNegative = _number(ge=0)
Unit = _number(ge=0, le=1)
Index = _number(int, ge=0)
Count = _number(int, ge=1)


def _three(value):
    if not isinstance(value, (list, tuple)) or len(value) != 3:
        raise _fail(f"must be a list of 3 numbers (got {_show(value)})")
    return value


def _nonzero(v):
    if not any(v):
        raise _fail("must not be the zero vector")
    return v


def _components(lo, hi=None):
    def check(v):
        if any(c < lo or (hi is not None and c > hi) for c in v):
            span = f"in [{lo}, {hi}]" if hi is not None else f">= {lo}"
            raise _fail(f"every component must be {span} (got {list(v)})")
        return v

    return AfterValidator(check)


Vec3 = Annotated[tuple[Real, Real, Real], BeforeValidator(_three)]
Direction = Annotated[Vec3, AfterValidator(_nonzero)]
Colour = Annotated[Vec3, _components(0, 1)]
Radiance = Annotated[Vec3, _components(0)]


def _name(value: str) -> str:
    if not re.fullmatch(r"[A-Za-z0-9_.-]+", value) or set(value) == {"."}:
        raise _fail(f"must use only letters, digits, '_', '.' and '-' (got {_show(value)})")
    return value


Name = Annotated[str, AfterValidator(_name)]


def _resolve(value, info: ValidationInfo) -> Path:
    if isinstance(value, bool) or not isinstance(value, (str, Path)) or not str(value).strip():
        raise _fail(f"must be a file path (got {_show(value)})")
    base = Path((info.context or {}).get("base", Path.cwd()))
    return Path(os.path.normpath(base / Path(str(value)).expanduser()))


def _input_file(value, info: ValidationInfo) -> Path:
    path = _resolve(value, info)
    if not path.exists():
        raise _fail(f"file not found: {path}")
    if not path.is_file():
        raise _fail(f"not a file: {path}")
    if not os.access(path, os.R_OK):
        raise _fail(f"file is not readable: {path}")
    return path


def _output_dir(value, info: ValidationInfo) -> Path:
    path = _resolve(value, info)
    parent = next(p for p in [path, *path.parents] if p.exists())
    if not parent.is_dir():
        raise _fail(f"exists and is not a directory: {parent}")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise _fail(f"cannot write under {parent}")
    return path


def _template(value, info: ValidationInfo):
    if isinstance(value, str) and value.startswith("builtin:"):
        if not re.fullmatch(r"builtin:[a-z][a-z0-9_]*", value):
            raise _fail(f"a built-in template is builtin:NAME with NAME in lower case (got {_show(value)})")
        return value
    return _input_file(value, info)


def _sequence(value, info: ValidationInfo) -> Path:
    path = _resolve(value, info)
    try:
        first, second = str(path).format(frame=1), str(path).format(frame=2)
    except (KeyError, IndexError, ValueError) as exc:
        raise _fail(f"bad file pattern ({exc}): use {{frame}} or {{frame:04d}} for the frame number") from None
    if first == second:
        raise _fail("the pattern must contain {frame} (e.g. frames/body_{frame:04d}.ply)")
    return path


InputFile = Annotated[Path, PlainValidator(_input_file)]
OutputDir = Annotated[Path, PlainValidator(_output_dir)]
TemplateRef = Annotated[Union[str, Path], PlainValidator(_template)]
SequencePattern = Annotated[Path, PlainValidator(_sequence)]


def _frames_text(value):
    if isinstance(value, int) and not isinstance(value, bool):
        return str(value)
    if not isinstance(value, str):
        raise _fail(f"must be a frame range such as 1-48 or a frame number (got {_show(value)})")
    try:
        parse_frames(value)
    except FarmcoatError as exc:
        raise _fail(str(exc)) from None
    return value.strip()


def _increasing(keys):
    for i in range(1, len(keys)):
        a, b = keys[i - 1].frame, keys[i].frame
        if b <= a:
            if b == a:
                problem = f"is given twice (curve[{i - 1}] and curve[{i}])"
            else:
                problem = f"comes after frame {a} (curve[{i - 1}])"
            raise _fail(f"frame {b} {problem}; keyframe frames must strictly increase", i, "frame")
    return keys


Mode = Literal["step", "linear", "smooth"]


class _Spec(BaseModel):
    """Base of every job model: unknown keys are refused with a suggestion, numbers must be finite."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)

    @model_validator(mode="before")
    @classmethod
    def _known_keys(cls, data):
        if isinstance(data, dict):
            fields = list(cls.model_fields)
            for key in data:
                if key not in cls.model_fields:
                    close = difflib.get_close_matches(str(key), fields, n=1)
                    hint = f"did you mean '{close[0]}'?" if close else "known keys: " + ", ".join(fields)
                    raise _fail(f"unknown key {str(key)!r} ({hint})", key)
        return data


# ---------------------------------------------------------------------------------------------------
# Keyframable values


class ScalarKey(_Spec):
    frame: Int
    value: Real


class VectorKey(_Spec):
    frame: Int
    value: Vec3


class Track(_Spec):
    """A keyframed number: ``curve`` of ``{frame, value}``, interpolated by ``interpolation``."""

    interpolation: Mode = "linear"
    curve: Annotated[list[ScalarKey], Field(min_length=1), AfterValidator(_increasing)]

    @model_validator(mode="before")
    @classmethod
    def _from_list(cls, data):
        return {"curve": data} if isinstance(data, list) else data

    def at(self, frame):
        """The value at ``frame`` (a number or an array of frames)."""
        frames, values = [k.frame for k in self.curve], [k.value for k in self.curve]
        return interpolate(frames, values, frame, self.interpolation)


class VectorTrack(Track):
    """A keyframed 3-vector."""

    curve: Annotated[list[VectorKey], Field(min_length=1), AfterValidator(_increasing)]


def _bounded_track(problem):
    def check(track):
        for i, key in enumerate(track.curve):
            found = problem(key.value)
            if found:
                raise _fail(found, "curve", i, "value")
        return track

    return AfterValidator(check)


def _keyframable(**bounds):
    """A number with ``bounds``, or a :class:`Track` whose every keyframe value obeys them."""
    problem = _limits(**bounds)

    def kind(v):  # also called with a validated Track, when serialising
        return "<track>" if isinstance(v, (dict, list, Track)) else "<value>"

    return Annotated[
        Union[
            Annotated[_number(**bounds), Tag("<value>")],
            Annotated[Track, _bounded_track(problem), Tag("<track>")],
        ],
        Discriminator(kind),
    ]


def _vector_kind(v):
    curve = isinstance(v, list) and v and all(isinstance(x, dict) for x in v)
    return "<track>" if curve or isinstance(v, (dict, VectorTrack)) else "<value>"


KeyVec3 = Annotated[
    Union[Annotated[Vec3, Tag("<value>")], Annotated[VectorTrack, Tag("<track>")]],
    Discriminator(_vector_kind),
]


def value_at(param, frame):
    """A keyframable value at ``frame``: a number gives itself (float), a 3-vector an array (3,), a
    track its interpolated value (clamped outside its keyframes). ``frame`` may also be an array of
    frames, giving one value per frame."""
    if isinstance(param, Track):
        value = param.at(frame)
        return float(value) if value.ndim == 0 else value
    if isinstance(param, (tuple, list)):
        return np.broadcast_to(np.asarray(param, dtype=np.float64), np.shape(frame) + (3,)).copy()
    return float(param) if np.ndim(frame) == 0 else np.full(np.shape(frame), float(param))


# ---------------------------------------------------------------------------------------------------
# The job schema


class Body(_Spec):
    """The base mesh (the rest pose) and how it moves: a glTF ``animation`` or a mesh ``sequence``."""

    mesh: InputFile
    animation: Optional[Annotated[str, Field(min_length=1)]] = None
    sequence: Optional[SequencePattern] = None
    rest_frame: Optional[Int] = None

    @model_validator(mode="after")
    def _one_motion(self):
        if self.animation is not None and self.sequence is not None:
            raise _fail("give animation or sequence, not both", "sequence")
        return self


class Region(_Spec):
    """A subset of vertices: ``indices``, or those within ``radius`` of the point ``near``."""

    indices: Optional[Annotated[list[Index], Field(min_length=1)]] = None
    near: Optional[Vec3] = None
    radius: Optional[Positive] = None

    @model_validator(mode="after")
    def _one_kind(self):
        if (self.indices is None) == (self.near is None):
            raise _fail("give either indices or near with radius")
        if (self.near is None) != (self.radius is None):
            raise _fail("near and radius go together")
        return self


ROOT_SELECTORS = ("every", "indices", "mask_file", "spacing", "count")


class Roots(_Spec):
    """Where feathers grow: every vertex (no selector), or one selector, optionally within a region."""

    every: Optional[Count] = None
    indices: Optional[Annotated[list[Index], Field(min_length=1)]] = None
    mask_file: Optional[InputFile] = None
    spacing: Optional[Positive] = None
    count: Optional[Count] = None
    region: Optional[Region] = None

    @model_validator(mode="after")
    def _one_selector(self):
        given = [name for name in ROOT_SELECTORS if getattr(self, name) is not None]
        if len(given) > 1:
            raise _fail(f"give one of {', '.join(ROOT_SELECTORS)} (got {' and '.join(given)})", given[1])
        return self

    @property
    def mode(self) -> str:
        """``all`` or the name of the selector given."""
        return next((name for name in ROOT_SELECTORS if getattr(self, name) is not None), "all")


def _roots(value):
    if value is None or value == "all":
        return {}
    if isinstance(value, str):
        selectors = ", ".join(ROOT_SELECTORS)
        raise _fail(f"must be 'all' or a mapping with one of {selectors} (got {_show(value)})")
    return value


class FieldParams(_Spec):
    """The field parameters of FIELD.md; all but ``neighbours`` may be keyframed. ``n2`` is a distance
    in mesh units."""

    n1: _keyframable() = 0.5
    n2: _keyframable(gt=0)
    k1: _keyframable(ge=0) = 8.0
    k2: _keyframable(ge=0) = 8.0
    b: _keyframable(ge=0) = 0.01
    neighbours: Count = 10

    def at(self, frame) -> dict:
        """The parameters at ``frame`` as keyword arguments of ``VectorField``."""
        values = {name: value_at(getattr(self, name), frame) for name in ("n1", "n2", "k1", "k2", "b")}
        return {**values, "neighbours": self.neighbours}


class KeyFrame(_Spec):
    frame: Int
    direction: Direction
    length: Positive


class Key(_Spec):
    """A key vector curve at one vertex (``vertex``, or the rest vertex nearest ``near``)."""

    vertex: Optional[Index] = None
    near: Optional[Vec3] = None
    space: Literal["surface", "world"] = "surface"
    interpolation: Mode = "smooth"
    curve: Annotated[list[KeyFrame], Field(min_length=1), AfterValidator(_increasing)]

    @model_validator(mode="after")
    def _one_place(self):
        if (self.vertex is None) == (self.near is None):
            raise _fail("give exactly one of vertex or near")
        return self

    def curve_of(self, label: str) -> KeyCurve:
        """This key as a :class:`KeyCurve` whose errors start with ``label``."""
        return KeyCurve(vertex=self.vertex, near=self.near, space=self.space, interpolation=self.interpolation,
                        frames=[k.frame for k in self.curve], directions=[k.direction for k in self.curve],
                        lengths=[k.length for k in self.curve], label=label)


class KeysFile(_Spec):
    """A file of key vectors alone (for ``farmcoat coat``): ``keys:`` as in a job's coat."""

    keys: Annotated[list[Key], Field(min_length=1)]


class Coat(_Spec):
    name: Name
    template: TemplateRef
    roots: Annotated[Roots, BeforeValidator(_roots)] = Roots()
    scale: _keyframable(gt=0) = 1.0
    orientation: Literal["heat", "diffusion"] = "heat"
    field: FieldParams
    deform: Literal["field", "rigid"] = "field"
    keys: Annotated[list[Key], Field(min_length=1)]

    def scale_at(self, frame) -> float:
        return value_at(self.scale, frame)


class Camera(_Spec):
    """A look-at camera; ``fov`` is the horizontal field of view in degrees."""

    origin: KeyVec3
    target: KeyVec3
    up: Direction = (0.0, 1.0, 0.0)
    fov: _keyframable(gt=0, lt=180) = 40.0

    def at(self, frame) -> dict:
        """``origin``, ``target``, ``up`` (arrays) and ``fov`` at ``frame`` (keywords of scene.Camera)."""
        return {
            "origin": value_at(self.origin, frame),
            "target": value_at(self.target, frame),
            "up": np.asarray(self.up, dtype=np.float64),
            "fov": value_at(self.fov, frame),
        }


class ConstantLight(_Spec):
    type: Literal["constant"]
    radiance: Radiance = (1.0, 1.0, 1.0)


class DirectionalLight(_Spec):
    type: Literal["directional"]
    direction: Direction
    irradiance: Radiance = (3.0, 3.0, 3.0)


class EnvmapLight(_Spec):
    type: Literal["envmap"]
    filename: InputFile
    scale: Positive = 1.0


class AreaLight(_Spec):
    type: Literal["area"]
    position: Vec3
    target: Vec3 = (0.0, 0.0, 0.0)
    size: Positive = 1.0
    radiance: Radiance = (10.0, 10.0, 10.0)

    @model_validator(mode="after")
    def _aimed(self):
        if self.position == self.target:
            raise _fail("position and target are the same point, so the light faces nowhere", "target")
        return self


Light = Annotated[Union[ConstantLight, DirectionalLight, EnvmapLight, AreaLight], Field(discriminator="type")]


class Material(_Spec):
    """``variation`` jitters the colour per feather (seeded by the job seed)."""

    type: Literal["principled", "diffuse", "roughplastic"] = "diffuse"
    colour: Colour = (0.5, 0.5, 0.5)
    roughness: Unit = 0.5
    variation: Unit = 0.0


def _unique(items):
    seen = set()
    for i, item in enumerate(items):
        if item in seen:
            raise _fail(f"{item!r} is listed twice", i)
        seen.add(item)
    return items


class Render(_Spec):
    renderer: Literal["mitsuba", "povray"] = "mitsuba"
    variant: Literal["auto", "llvm_ad_rgb", "cuda_ad_rgb", "scalar_rgb"] = "auto"
    width: Count = 320
    height: Count = 240
    spp: Count = 16
    integrator: Literal["path", "direct", "volpath"] = "path"
    max_depth: Count = 6
    half: bool = True
    aovs: Annotated[list[Literal["depth", "normal", "feather_id"]], AfterValidator(_unique)] = []
    visible_only: bool = False
    visible_margin: NonNegative = 0.1
    camera: Camera
    lights: Annotated[list[Light], Field(min_length=1)] = [ConstantLight(type="constant")]
    body_material: Material = Material()
    coat_materials: dict[str, Material] = {}
    png: bool = False


class Check(_Spec):
    """Golden-image thresholds: a frame warns when more than ``warnpercent`` % of pixels differ by
    more than ``warn``, fails when more than ``failpercent`` % differ by more than ``fail``, fails
    outright when any pixel differs by more than ``hardfail``, and fails when the HDR-FLIP mean
    exceeds ``flip``."""

    fail: NonNegative = 0.02
    failpercent: _number(ge=0, le=100) = 1.0
    hardfail: NonNegative = 0.5
    warn: NonNegative = 0.01
    warnpercent: _number(ge=0, le=100) = 0.1
    flip: NonNegative = 0.01

    @model_validator(mode="after")
    def _ordered(self):
        if not self.warn <= self.fail <= self.hardfail:
            got = ", ".join(_num(x) for x in (self.warn, self.fail, self.hardfail))
            raise _fail(f"need warn <= fail <= hardfail (got {got})")
        return self


class Job(_Spec):
    """A validated job. Load one with :func:`load_job`."""

    name: Name
    frames: Annotated[str, BeforeValidator(_frames_text)] = "1"
    fps: Positive = 24.0
    output: OutputDir
    seed: Index = 0
    body: Body
    coats: Annotated[list[Coat], Field(min_length=1)]
    render: Optional[Render] = None
    check: Check = Check()

    _path: Optional[Path] = PrivateAttr(None)
    _shown: str = PrivateAttr("job")
    _lines: dict = PrivateAttr(default_factory=dict)
    _source: str = PrivateAttr("")
    _overrides: dict = PrivateAttr(default_factory=dict)

    @model_validator(mode="after")
    def _consistent(self):
        names = [coat.name for coat in self.coats]
        for i, name in enumerate(names):
            if name in names[:i]:
                first = names.index(name)
                raise _fail(f"coat name {name!r} is used twice (also coats[{first}])", "coats", i, "name")
        if self.render is not None:
            for name in self.render.coat_materials:
                if name not in names:
                    close = difflib.get_close_matches(name, names, n=1)
                    hint = f"did you mean '{close[0]}'?" if close else "coats: " + ", ".join(names)
                    raise _fail(f"no coat is named {name!r} ({hint})", "render", "coat_materials", name)
            self._check_camera()
        return self

    def _check_camera(self):
        frames = np.asarray(self.frame_list(), dtype=np.float64)
        cam = self.render.camera.at(frames)
        view = cam["target"] - cam["origin"]
        length = np.linalg.norm(view, axis=1)
        side = np.linalg.norm(np.cross(view, cam["up"]), axis=1)
        for problem, bad in (
            ("origin and target are the same point", length <= 0),
            ("up is parallel to the view direction", side <= 1e-9 * length * np.linalg.norm(cam["up"])),
        ):
            if bad.any():
                raise _fail(f"{problem} at frame {int(frames[np.argmax(bad)])}", "render", "camera")

    # -- where things are ------------------------------------------------------------------------

    @property
    def path(self) -> Optional[Path]:
        """The job file (absolute), or None for a job not loaded from a file."""
        return self._path

    @property
    def overrides(self) -> dict:
        """The ``--set`` overrides applied on top of the file (dotted key -> value)."""
        return dict(self._overrides)

    @property
    def source_text(self) -> str:
        """The job file's text as loaded."""
        return self._source

    @property
    def source_hash(self) -> str:
        """sha256 of :attr:`source_text`."""
        return hashlib.sha256(self._source.encode("utf-8")).hexdigest()

    def where(self, *path) -> str:
        """``job.yaml:LINE: dotted.path`` for a field path such as ``("coats", 0, "keys", 1, "vertex")``
        (the line of the deepest part of the path that is written in the file)."""
        return _where(self._shown, self._lines, tuple(path))

    def error(self, message: str, *path) -> FarmcoatError:
        """A :class:`FarmcoatError` for a problem at a field path: ``raise job.error("...", "coats", 0)``."""
        return FarmcoatError(f"{self.where(*path)}: {message}")

    # -- derived values --------------------------------------------------------------------------

    def frame_list(self) -> list[int]:
        """The job's frames, sorted and unique."""
        return parse_frames(self.frames)

    def key_curves(self, coat_index: int) -> list[KeyCurve]:
        """The key curves of one coat, labelled with their place in the job file."""
        keys = self.coats[coat_index].keys
        return [key.curve_of(self.where("coats", coat_index, "keys", i)) for i, key in enumerate(keys)]

    def input_files(self) -> list[Path]:
        """Every file the job reads (mesh, templates, masks, environment maps, and the sequence files of
        its frames that exist), sorted."""
        files = {p for p in _model_paths(self) if p not in (self.output, self.body.sequence)}
        if self.body.sequence is not None:
            frames = self.frame_list() + ([self.body.rest_frame] if self.body.rest_frame is not None else [])
            pattern = str(self.body.sequence)
            files |= {p for p in (Path(pattern.format(frame=f)) for f in frames) if p.is_file()}
        return sorted(files)


# ---------------------------------------------------------------------------------------------------
# Loading


class _LineLoader(yaml.SafeLoader):
    """A SafeLoader that refuses a key given twice in one mapping (PyYAML silently keeps the last)."""

    def construct_mapping(self, node, deep=False):
        seen = {}
        for key_node, _ in node.value:
            if isinstance(key_node, yaml.ScalarNode) and key_node.tag != "tag:yaml.org,2002:merge":
                key = key_node.value
                if key in seen:
                    problem = f"duplicate key '{key}' (first given on line {seen[key]})"
                    raise yaml.constructor.ConstructorError(None, None, problem, key_node.start_mark)
                seen[key] = key_node.start_mark.line + 1
        return super().construct_mapping(node, deep)


def _record_lines(node, path: tuple, lines: dict, active: set) -> None:
    """The 1-based line of every mapping key and sequence item under ``node``, by path."""
    if id(node) in active:  # an alias that contains itself
        return
    active.add(id(node))
    if isinstance(node, yaml.MappingNode):
        for key, value in node.value:
            if isinstance(key, yaml.ScalarNode):
                lines.setdefault(path + (key.value,), key.start_mark.line + 1)
                _record_lines(value, path + (key.value,), lines, active)
    elif isinstance(node, yaml.SequenceNode):
        for i, item in enumerate(node.value):
            lines.setdefault(path + (i,), item.start_mark.line + 1)
            _record_lines(item, path + (i,), lines, active)
    active.discard(id(node))


def _parse_yaml(text: str, shown: str):
    loader = _LineLoader(text)
    try:
        node = loader.get_single_node()
        data = loader.construct_document(node) if node is not None else None
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = f"{shown}:{mark.line + 1}:{mark.column + 1}" if mark else shown
        context = f" ({exc.context})" if exc.context and exc.problem else ""
        raise FarmcoatError(f"{where}: bad YAML: {exc.problem or exc.context}{context}") from None
    except yaml.YAMLError as exc:
        raise FarmcoatError(f"{shown}: bad YAML: {exc}") from None
    finally:
        loader.dispose()
    lines = {}
    if node is not None:
        _record_lines(node, (), lines, set())
    return data, lines


def _dotted(path: tuple) -> str:
    out = ""
    for part in path:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


def _where(shown: str, lines: dict, path: tuple) -> str:
    line = next((lines[path[:n]] for n in range(len(path), 0, -1) if path[:n] in lines), None)
    place = f"{shown} ({line})" if isinstance(line, str) else f"{shown}:{line}" if line else shown
    return f"{place}: {_dotted(path)}" if path else place


def _file_path(data, err) -> tuple:
    """The path in the file of a pydantic error: its location (less union tags and keys added by
    validators, which are not in the file) plus the error's own ``at``."""
    loc = tuple(err["loc"]) + tuple((err.get("ctx") or {}).get("at", ()))
    path, cur = [], data
    for part in loc:
        if isinstance(cur, dict) and part in cur:
            cur = cur[part]
        elif isinstance(cur, list) and isinstance(part, int) and 0 <= part < len(cur):
            cur = cur[part]
        else:
            continue
        path.append(part)
    if err["type"] == "missing" and isinstance(loc[-1], str):
        path.append(loc[-1])
    return tuple(path)


def _choices_hint(expected: str, got) -> str:
    choices = re.findall(r"'([^']*)'", expected)
    close = difflib.get_close_matches(str(got), choices, n=1) if isinstance(got, str) else []
    return f" (did you mean '{close[0]}'?)" if close else ""


def _message(err) -> str:
    kind, ctx, got = err["type"], err.get("ctx") or {}, err.get("input")
    if kind == "farmcoat":
        return err["msg"]
    if kind == "missing":
        return "required, but missing"
    if kind == "literal_error":
        return f"must be {ctx['expected']} (got {_show(got)}){_choices_hint(ctx['expected'], got)}"
    if kind == "union_tag_invalid":
        expected = ctx["expected_tags"]
        return f"unknown type {ctx['tag']!r}: must be {expected}{_choices_hint(expected, ctx['tag'])}"
    if kind == "union_tag_not_found":
        return f"needs a {ctx['discriminator']} key"
    if kind in ("too_short", "too_long"):
        word = "at least" if kind == "too_short" else "at most"
        n = ctx["min_length"] if kind == "too_short" else ctx["max_length"]
        return f"needs {word} {n} item{'s' if n != 1 else ''} (got {ctx['actual_length']})"
    if kind == "extra_forbidden":
        return "unknown key"
    if kind == "value_error":
        return err["msg"].removeprefix("Value error, ")
    plain = {
        ("int_type", "int_parsing", "int_from_float"): "must be a whole number",
        ("float_type", "float_parsing"): "must be a number",
        ("finite_number",): "must be a finite number",
        ("bool_type", "bool_parsing"): "must be true or false",
        ("string_type",): "must be text",
        ("list_type", "tuple_type"): "must be a list",
        ("dict_type", "model_type", "model_attributes_type"): "must be a mapping of keys",
    }
    for kinds, text in plain.items():
        if kind in kinds:
            return f"{text} (got {_show(got)})"
    return err["msg"]


def _one_line(exc: ValidationError, data, lines: dict, shown: str) -> FarmcoatError:
    errors = exc.errors()
    first = errors[0]
    more = f" (and {len(errors) - 1} more problem{'s' if len(errors) > 2 else ''})" if len(errors) > 1 else ""
    return FarmcoatError(f"{_where(shown, lines, _file_path(data, first))}: {_message(first)}{more}")


def _read_yaml(path, what: str, expected: str = ""):
    """The YAML mapping in ``path`` with the line of every key: ``(data, lines, shown)``."""
    path = Path(path)
    shown = str(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise FarmcoatError(f"{shown}: cannot read the {what}: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise FarmcoatError(f"{shown}: the {what} is not UTF-8 text") from None
    data, lines = _parse_yaml(text, shown)
    if not isinstance(data, dict):
        got = "empty" if data is None else f"a {type(data).__name__}, not a mapping of keys"
        raise FarmcoatError(f"{shown}:1: the {what} is {got}{expected}")
    return data, lines, shown, text


def parse_override(text: str) -> tuple[str, object]:
    """``KEY=VALUE`` from the command line: a dotted key (list items by number) and a YAML value."""
    key, sep, value = str(text).partition("=")
    if not sep or not key.strip():
        raise FarmcoatError(f"--set {text}: expected KEY=VALUE, e.g. render.spp=4 or coats.0.field.n1=0.6")
    try:
        return key.strip(), yaml.safe_load(value)
    except yaml.YAMLError as exc:
        raise FarmcoatError(f"--set {text}: the value is not valid YAML ({exc})") from None


def _apply_overrides(data: dict, lines: dict, overrides: dict) -> None:
    """Set each dotted key of ``overrides`` in the parsed job (creating mappings on the way)."""
    for dotted, value in overrides.items():
        parts = [int(p) if p.lstrip("-").isdigit() else p for p in str(dotted).split(".")]
        node = data
        for depth, part in enumerate(parts[:-1]):
            where = ".".join(map(str, parts[: depth + 1]))
            if isinstance(node, list):
                if not (isinstance(part, int) and -len(node) <= part < len(node)):
                    raise FarmcoatError(f"--set {dotted}: there is no {where} in the job")
                child = node[part]
            else:
                child = node.get(part)
            if child is None and isinstance(node, dict):
                child = node[part] = {}
            if not isinstance(child, (dict, list)):
                raise FarmcoatError(f"--set {dotted}: {where} is not a mapping or list in the job")
            node = child
        last = parts[-1]
        if isinstance(node, list):
            if not (isinstance(last, int) and -len(node) <= last < len(node)):
                raise FarmcoatError(f"--set {dotted}: no item {last} in the list")
        node[last] = value
        lines[tuple(parts)] = f"--set {dotted}"


def load_job(path, overrides: dict | None = None) -> Job:
    """Read, parse and validate the job file at ``path``. Raises one-line :class:`FarmcoatError`.

    ``overrides`` maps dotted keys to values set on top of the file before validation (``--set``
    on the command line), e.g. ``{"render.spp": 4, "coats.0.field.n1": 0.6}``.
    """
    data, lines, shown, text = _read_yaml(path, "job file", " (expected name:, body:, coats:, ...)")
    if overrides:
        _apply_overrides(data, lines, overrides)
    absolute = Path(os.path.abspath(path))
    try:
        job = Job.model_validate(data, context={"base": absolute.parent})
    except ValidationError as exc:
        raise _one_line(exc, data, lines, shown) from None
    job._path, job._shown, job._lines, job._source = absolute, shown, lines, text
    job._overrides = dict(overrides or {})
    return job


def load_keys_file(path) -> list[KeyCurve]:
    """The key curves of a keys file (``keys:`` in a job's key syntax), labelled with their lines."""
    data, lines, shown, _ = _read_yaml(path, "keys file", " (expected keys:)")
    try:
        spec = KeysFile.model_validate(data)
    except ValidationError as exc:
        raise _one_line(exc, data, lines, shown) from None
    return [key.curve_of(_where(shown, lines, ("keys", i))) for i, key in enumerate(spec.keys)]


def read_mask(path, vertex_count: int, where: str | None = None) -> np.ndarray:
    """A root mask file (``.npy``, or text of whitespace-separated 0/1) as a bool array (vertex_count,).

    ``where`` names the field in errors (e.g. ``job.where("coats", 0, "roots", "mask_file")``).
    """
    where = where or str(path)
    try:
        if str(path).endswith(".npy"):
            values = np.load(path, allow_pickle=False)
        else:
            values = np.loadtxt(path, ndmin=1)
    except (OSError, ValueError) as exc:
        raise FarmcoatError(f"{where}: cannot read the mask {path}: {exc}") from None
    values = np.asarray(values).reshape(-1)
    if values.shape[0] != vertex_count:
        raise FarmcoatError(
            f"{where}: the mask has {values.shape[0]} values but the mesh has {vertex_count} vertices"
        )
    if not np.all((values == 0) | (values == 1)):
        raise FarmcoatError(f"{where}: the mask must hold only 0 and 1")
    return values.astype(bool)


# ---------------------------------------------------------------------------------------------------
# Hashing


def _model_paths(obj):
    if isinstance(obj, BaseModel):
        for name in type(obj).model_fields:
            yield from _model_paths(getattr(obj, name))
    elif isinstance(obj, (list, tuple)):
        for item in obj:
            yield from _model_paths(item)
    elif isinstance(obj, dict):
        for item in obj.values():
            yield from _model_paths(item)
    elif isinstance(obj, Path):
        yield obj


def _canonical(obj, base: Path):
    """The model as plain JSON values, paths relative to the job file (so moving a job directory
    does not change its hash; file contents are hashed separately)."""
    if isinstance(obj, BaseModel):
        fields = {name: _canonical(getattr(obj, name), base) for name in type(obj).model_fields}
        return {"@": type(obj).__name__, **fields}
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
