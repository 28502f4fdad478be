"""Keyframable values: a plain value or a curve of keyframes, and :func:`value_at` to evaluate either.

A curve is written as a list ``[{frame: 1, value: 0.5}, {frame: 48, value: 2}]`` (linear) or a
mapping ``{interpolation: smooth, curve: [...]}`` (farmcoat.keys describes the interpolation modes;
none overshoots a keyframe value, so bounds checked on the keyframes hold at every frame).
"""

from typing import Annotated, Union

import numpy as np
from pydantic import AfterValidator, Discriminator, Field, Tag, model_validator

from ..keys import interpolate
from .vocabulary import Int, Mode, Real, Spec, Vec3, increasing, invalid, limits, number


class ScalarKey(Spec):
    """One keyframe of a :class:`Track`."""

    frame: Int = Field(description="The keyframe's frame.")
    value: Real = Field(description="The value at that frame.")


class VectorKey(Spec):
    """One keyframe of a :class:`VectorTrack`."""

    frame: Int = Field(description="The keyframe's frame.")
    value: Vec3 = Field(description="The vector at that frame.")


class Track(Spec):
    """A keyframed number: ``curve`` of ``{frame, value}``, interpolated by ``interpolation``."""

    interpolation: Mode = Field(
        "linear",
        description="Between keyframes: ``step`` (hold), ``linear`` or ``smooth`` (a spline that never "
        "overshoots); outside them the first or last value holds.",
    )
    curve: Annotated[list[ScalarKey], Field(min_length=1), AfterValidator(increasing)] = Field(
        description="The keyframes, frames strictly increasing."
    )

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

    curve: Annotated[list[VectorKey], Field(min_length=1), AfterValidator(increasing)] = Field(
        description="The keyframes, frames strictly increasing."
    )


def _bounded_track(problem):
    def check(track):
        for i, key in enumerate(track.curve):
            found = problem(key.value)
            if found:
                raise invalid(found, "curve", i, "value")
        return track

    return AfterValidator(check)


def keyframable(**bounds):
    """A number with ``bounds``, or a :class:`Track` whose every keyframe value obeys them."""
    problem = limits(**bounds)

    def kind(v):  # also called with a validated Track, when serialising
        return "<track>" if isinstance(v, (dict, list, Track)) else "<value>"

    return Annotated[
        Union[
            Annotated[number(**bounds), Tag("<value>")],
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
