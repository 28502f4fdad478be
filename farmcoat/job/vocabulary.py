"""The vocabulary of the job schema: validated numbers, vectors, names, paths and the base model.

Problems are raised as ``PydanticCustomError("farmcoat", message, {"at": path})`` (:func:`invalid`):
``at`` is the part of the path below the validated value (a keyframe inside a curve, a key of a
mapping), so the error can point at the exact YAML line.
"""

import difflib
import os
import re
from pathlib import Path
from typing import Annotated, Literal, Union

from pydantic import (
    AfterValidator,
    BaseModel,
    BeforeValidator,
    ConfigDict,
    PlainValidator,
    ValidationInfo,
    model_validator,
)
from pydantic_core import PydanticCustomError

from ..errors import FarmcoatError
from ..fileio import NAME_MAX, path_problem
from ..frameranges import FrameSet
from ..rundir import longest_files


def invalid(message: str, *at) -> PydanticCustomError:
    return PydanticCustomError("farmcoat", message, {"at": at})


def brief(value) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def format_number(x) -> str:
    return str(x) if isinstance(x, int) else f"{x:g}"


def _not_bool(value):
    # pydantic would read true as 1; a boolean where a number belongs is a mistake.
    if isinstance(value, bool):
        raise invalid(f"must be a number (got {str(value).lower()})")
    return value


def limits(gt=None, ge=None, lt=None, le=None):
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
                return f"must be {sym} {format_number(bound)} (got {format_number(x)})"
        return None

    return problem


def _checked(problem):
    def check(x):
        found = problem(x)
        if found:
            raise invalid(found)
        return x

    return AfterValidator(check)


def number(kind=float, **bounds):
    return Annotated[kind, BeforeValidator(_not_bool), _checked(limits(**bounds))]


#: Whole numbers in a job are 32-bit, as Mitsuba's counts, sizes and frame numbers are: a bigger
#: one is a typo or an attack (``max_depth: 4294967297``, ``width: 1e30``), not a shot.
INT32_MIN, INT32_MAX, UINT32_MAX = -(2**31), 2**31 - 1, 2**32 - 1

Real = number()
Int = number(int, ge=INT32_MIN, le=INT32_MAX)
Positive = number(gt=0)
NonNegative = number(ge=0)
Unit = number(ge=0, le=1)
Index = number(int, ge=0, le=INT32_MAX)
Count = number(int, ge=1, le=INT32_MAX)


def _three(value):
    if not isinstance(value, (list, tuple)) or len(value) != 3:
        raise invalid(f"must be a list of 3 numbers (got {brief(value)})")
    return value


def _nonzero(v):
    if not any(v):
        raise invalid("must not be the zero vector")
    return v


def _components(lo, hi=None):
    def check(v):
        if any(c < lo or (hi is not None and c > hi) for c in v):
            span = f"in [{lo}, {hi}]" if hi is not None else f">= {lo}"
            raise invalid(f"every component must be {span} (got {list(v)})")
        return v

    return AfterValidator(check)


Vec3 = Annotated[tuple[Real, Real, Real], BeforeValidator(_three)]
Direction = Annotated[Vec3, AfterValidator(_nonzero)]
Colour = Annotated[Vec3, _components(0, 1)]
Radiance = Annotated[Vec3, _components(0)]


def _name(value: str) -> str:
    if not re.fullmatch(r"[A-Za-z0-9_.-]+", value) or set(value) == {"."}:
        raise invalid(f"must use only letters, digits, '_', '.' and '-' (got {brief(value)})")
    return value


Name = Annotated[str, AfterValidator(_name)]


def _job_name(value: str) -> str:
    # The job's name starts the name of every file a frame writes: one too long for them would fail
    # at the first write, as if the disk had failed (and a farm would retry it).
    longest = max((file.name for file in longest_files(value)), key=len)
    added = len(longest) - len(value)  # a Name is ASCII: characters are bytes
    if len(longest) > NAME_MAX:
        shown = longest.replace(value, "NAME", 1)
        raise invalid(
            f"is {len(value)} characters, more than the {NAME_MAX - added} that fit: a file name holds "
            f"{NAME_MAX} bytes and farmcoat's longest, {shown}, adds {added} to the name"
        )
    return value


JobName = Annotated[Name, AfterValidator(_job_name)]


def _resolve(value, info: ValidationInfo) -> Path:
    if isinstance(value, bool) or not isinstance(value, (str, Path)) or not str(value).strip():
        raise invalid(f"must be a file path (got {brief(value)})")
    base = Path((info.context or {}).get("base", Path.cwd()))
    path = Path(os.path.normpath(base / Path(str(value)).expanduser()))
    problem = path_problem(path)
    if problem:
        raise invalid(problem)
    return path


def _input_file(value, info: ValidationInfo) -> Path:
    path = _resolve(value, info)
    if not path.exists():
        raise invalid(f"file not found: {path}")
    if not path.is_file():
        raise invalid(f"not a file: {path}")
    if not os.access(path, os.R_OK):
        raise invalid(f"file is not readable: {path}")
    return path


def _output_dir(value, info: ValidationInfo) -> Path:
    path = _resolve(value, info)
    parent = next(p for p in [path, *path.parents] if p.exists())
    if not parent.is_dir():
        raise invalid(f"exists and is not a directory: {parent}")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise invalid(f"cannot write under {parent}")
    return path


def _template(value, info: ValidationInfo):
    if isinstance(value, str) and value.startswith("builtin:"):
        if not re.fullmatch(r"builtin:[a-z][a-z0-9_]*", value):
            raise invalid(f"a built-in template is builtin:NAME with NAME in lower case (got {brief(value)})")
        return value
    return _input_file(value, info)


def _sequence(value, info: ValidationInfo) -> Path:
    from ..animation.sequence import pattern_problem

    path = _resolve(value, info)
    problem = pattern_problem(str(path))
    if problem:
        raise invalid(problem)
    return path


InputFile = Annotated[Path, PlainValidator(_input_file)]
OutputDir = Annotated[Path, PlainValidator(_output_dir)]
TemplateRef = Annotated[Union[str, Path], PlainValidator(_template)]
SequencePattern = Annotated[Path, PlainValidator(_sequence)]


def frame_range_text(value):
    if isinstance(value, int) and not isinstance(value, bool):
        value = str(value)
    if not isinstance(value, str):
        raise invalid(f"must be a frame range such as 1-48 or a frame number (got {brief(value)})")
    try:
        FrameSet.parse(value)
    except FarmcoatError as exc:
        raise invalid(str(exc)) from None
    return value.strip()


def increasing(keys):
    for i in range(1, len(keys)):
        a, b = keys[i - 1].frame, keys[i].frame
        if b <= a:
            if b == a:
                problem = f"is given twice (curve[{i - 1}] and curve[{i}])"
            else:
                problem = f"comes after frame {a} (curve[{i - 1}])"
            raise invalid(f"frame {b} {problem}; keyframe frames must strictly increase", i, "frame")
    return keys


Mode = Literal["step", "linear", "smooth"]


class Spec(BaseModel):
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
                    raise invalid(f"unknown key {str(key)!r} ({hint})", key)
        return data


def model_paths(obj):
    if isinstance(obj, BaseModel):
        for name in type(obj).model_fields:
            yield from model_paths(getattr(obj, name))
    elif isinstance(obj, (list, tuple)):
        for item in obj:
            yield from model_paths(item)
    elif isinstance(obj, dict):
        for item in obj.values():
            yield from model_paths(item)
    elif isinstance(obj, Path):
        yield obj
