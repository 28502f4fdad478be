"""The job schema: one pydantic model per section of a job file, each named ``*Spec``.

The models validate and hold what the file says; the domain types that compute with it keep the
plain names (:class:`farmcoat.coat.Roots`, :class:`farmcoat.camera.Camera`, ...).
"""

import difflib
import hashlib
from pathlib import Path
from typing import Annotated, Literal, Optional, Union

import numpy as np
from pydantic import AfterValidator, BeforeValidator, Field, PrivateAttr, model_validator

from ..errors import FarmcoatError
from ..fileio import path_problem
from ..frameranges import FrameSet
from ..keys import KeyCurve
from ..rundir import longest_files
from .lines import where_in_file
from .tracks import KeyVec3, keyframable, value_at
from .vocabulary import (
    UINT32_MAX,
    Colour,
    Count,
    Direction,
    Index,
    InputFile,
    Int,
    JobName,
    Mode,
    Name,
    NonNegative,
    OutputDir,
    Positive,
    Radiance,
    SequencePattern,
    Spec,
    TemplateRef,
    Unit,
    Vec3,
    brief,
    format_number,
    frame_range_text,
    increasing,
    invalid,
    model_paths,
    number,
)


class BodySpec(Spec):
    """The base mesh (the rest pose) and how it moves: a glTF ``animation`` or a mesh ``sequence``."""

    mesh: InputFile = Field(
        description="The body in its rest pose: any mesh file trimesh reads (OBJ, PLY, STL, OFF, ...) or a "
        "glTF (.glb, .gltf) with its skins and morph targets; with ``sequence``, the sequence's reference mesh."
    )
    animation: Optional[Annotated[str, Field(min_length=1)]] = Field(
        None, description="The glTF animation to play, by name (default: the file's first animation, if any)."
    )
    sequence: Optional[SequencePattern] = Field(
        None,
        description="A mesh per frame instead of an animation: a path pattern naming the frame once, such as "
        "``frames/body_{frame:04d}.ply``; every file has the mesh's vertices and triangles.",
    )
    rest_frame: Optional[Int] = Field(
        None,
        description="The frame whose pose is the rest pose, where roots are placed and plans are built "
        "(default: the glTF's bind pose or the reference mesh).",
    )

    @model_validator(mode="after")
    def _one_motion(self):
        if self.animation is not None and self.sequence is not None:
            raise invalid("give animation or sequence, not both", "sequence")
        return self


class RegionSpec(Spec):
    """A subset of vertices: ``indices``, or those within ``radius`` of the point ``near``."""

    indices: Optional[Annotated[list[Index], Field(min_length=1)]] = Field(
        None, description="The region's body vertices, by index."
    )
    near: Optional[Vec3] = Field(
        None, description="The centre of a ball: the region is the rest-pose vertices within ``radius`` of it."
    )
    radius: Optional[Positive] = Field(None, description="The radius of the ball around ``near`` [mesh units].")

    @model_validator(mode="after")
    def _one_kind(self):
        if (self.indices is None) == (self.near is None):
            raise invalid("give either indices or near with radius")
        if (self.near is None) != (self.radius is None):
            raise invalid("near and radius go together")
        return self


ROOT_SELECTORS = ("every", "indices", "mask_file", "spacing", "count")


class RootsSpec(Spec):
    """Where feathers grow: every vertex (no selector), or one selector, optionally within a region."""

    every: Optional[Count] = Field(None, description="A feather on every k-th body vertex (0, k, 2k, ...).")
    indices: Optional[Annotated[list[Index], Field(min_length=1)]] = Field(
        None, description="A feather on each of these body vertices."
    )
    mask_file: Optional[InputFile] = Field(
        None,
        description="A feather on each vertex the mask marks: a ``.npy`` array or a text file of 0s and 1s, "
        "one per body vertex.",
    )
    spacing: Optional[Positive] = Field(
        None,
        description="Roots thinned in vertex order so that no two are closer than this, on the rest pose [mesh units].",
    )
    count: Optional[Count] = Field(
        None, description="This many well-spread roots (farthest-point sampling on the rest pose)."
    )
    region: Optional[RegionSpec] = Field(None, description="Only the roots inside this region of the body.")

    @model_validator(mode="after")
    def _one_selector(self):
        given = [name for name in ROOT_SELECTORS if getattr(self, name) is not None]
        if len(given) > 1:
            raise invalid(f"give one of {', '.join(ROOT_SELECTORS)} (got {' and '.join(given)})", given[1])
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
        raise invalid(f"must be 'all' or a mapping with one of {selectors} (got {brief(value)})")
    return value


class FieldSpec(Spec):
    """The field parameters of FIELD.md; all but ``neighbours`` and ``cutoff`` may be keyframed. ``n2``
    is a distance in mesh units."""

    n1: keyframable() = Field(
        0.5, description="Repulsion from the surface: how strongly the field pushes a feather off the body."
    )
    n2: keyframable(gt=0) = Field(
        description="The cut-over distance where repulsion turns to attraction back towards the surface, "
        "about the spacing of the body's vertices [mesh units]."
    )
    k1: keyframable(ge=0) = Field(8.0, description="How fast the normal term decays with distance (a power).")
    k2: keyframable(ge=0) = Field(8.0, description="How fast the tangent term decays with distance (a power).")
    b: keyframable(ge=0) = Field(0.01, description="The weight of the normal term in the width field G.")
    neighbours: Count = Field(10, description="K: how many of the nearest body vertices the field sums.")
    cutoff: Literal["hard", "smooth"] = Field(
        "hard",
        description="Where the K nearest change: ``hard``, FIELD.md's exact sums, or ``smooth``, each term "
        "weighted down to 0 at the (K+1)-th nearest distance, so the field is continuous.",
    )

    def at(self, frame) -> dict:
        """The parameters at ``frame`` as keyword arguments of ``VectorField``."""
        values = {name: value_at(getattr(self, name), frame) for name in ("n1", "n2", "k1", "k2", "b")}
        return {**values, "neighbours": self.neighbours, "cutoff": self.cutoff}


class KeyFrameSpec(Spec):
    """One keyframe of a key vector: the direction feathers point and their length at ``frame``."""

    frame: Int = Field(description="The frame of this keyframe.")
    direction: Direction = Field(
        description="Where the feathers point, in rest-pose world coordinates (projected onto the surface)."
    )
    length: Positive = Field(description="The feathers' length here: the template's scale [mesh units].")


class KeySpec(Spec):
    """A key vector curve at one vertex (``vertex``, or the rest vertex nearest ``near``)."""

    vertex: Optional[Index] = Field(None, description="The key's body vertex, by index.")
    near: Optional[Vec3] = Field(None, description="The key's body vertex: the rest-pose vertex nearest this point.")
    space: Literal["surface", "world"] = Field(
        "surface",
        description="``surface``: the direction turns with the skin as the body moves; ``world``: it stays "
        "fixed in the world, projected onto the skin at each frame.",
    )
    interpolation: Mode = Field(
        "smooth",
        description="Between keyframes: ``step`` (hold), ``linear`` or ``smooth`` (a spline that never "
        "overshoots); directions turn by angle.",
    )
    curve: Annotated[list[KeyFrameSpec], Field(min_length=1), AfterValidator(increasing)] = Field(
        description="The keyframes, frames strictly increasing; one keyframe for a key that stands still."
    )

    @model_validator(mode="after")
    def _one_place(self):
        if (self.vertex is None) == (self.near is None):
            raise invalid("give exactly one of vertex or near")
        return self

    def curve_of(self, label: str) -> KeyCurve:
        """This key as a :class:`KeyCurve` whose errors start with ``label``."""
        return KeyCurve(
            vertex=self.vertex,
            near=self.near,
            space=self.space,
            interpolation=self.interpolation,
            frames=[k.frame for k in self.curve],
            directions=[k.direction for k in self.curve],
            lengths=[k.length for k in self.curve],
            label=label,
        )


class KeysFileSpec(Spec):
    """A file of key vectors alone (for ``farmcoat coat``): ``keys:`` as in a job's coat."""

    keys: Annotated[list[KeySpec], Field(min_length=1)] = Field(description="The key vectors, as in a coat.")


def _unique(items):
    seen = set()
    for i, item in enumerate(items):
        if item in seen:
            raise invalid(f"{item!r} is listed twice", i)
        seen.add(item)
    return items


class CoatSpec(Spec):
    """One coat: a template copied to each root and deformed along the coat's field, oriented by its keys."""

    name: Name = Field(description="The coat's name: in file names, materials, levels of detail and Cryptomatte.")
    template: TemplateRef = Field(
        description="The feather: ``builtin:NAME`` (``farmcoat template`` lists them) or a mesh file, length "
        "along +y, width along x, base at the smallest y."
    )
    roots: Annotated[RootsSpec, BeforeValidator(_roots)] = Field(
        RootsSpec(), description="Where feathers grow (default, or ``all``: on every body vertex)."
    )
    scale: keyframable(gt=0) = Field(1.0, description="Multiplies every feather's length (the keys' lengths).")
    orientation: Literal["heat", "diffusion"] = Field(
        "heat",
        description="How the keys are spread over the surface: ``heat`` (the vector heat method) or "
        "``diffusion`` (the paper's iterative diffusion, for comparison).",
    )
    field: FieldSpec = Field(description="The vector field that bends the feathers (FIELD.md's parameters).")
    deform: Literal["field", "rigid", "levels"] = Field(
        "field",
        description="How feathers are built: ``field`` (along the field's lines, FIELD.md), ``rigid`` (flat "
        "on the root's tangent plane) or ``levels`` (each on its own level set, planned once per shot).",
    )
    max_stem: Optional[Positive] = Field(
        None,
        description="``deform: levels`` only: leave out the feathers whose level would float their base more "
        "than this above the root [feather lengths].",
    )
    untangle: bool = Field(
        False,
        description="``deform: levels`` only: leave out, once per shot, the fewest feathers that leave none "
        "meeting another or inside the body in any key state.",
    )
    keys: Annotated[list[KeySpec], Field(min_length=1)] = Field(
        description="The key vectors: at a few vertices, the direction and length of the feathers there."
    )

    @model_validator(mode="after")
    def _stem_needs_levels(self):
        if self.max_stem is not None and self.deform != "levels":
            raise invalid(f"max_stem needs deform: levels (this coat is deform: {self.deform})", "max_stem")
        if self.untangle and self.deform != "levels":
            raise invalid(f"untangle needs deform: levels (this coat is deform: {self.deform})", "untangle")
        return self

    def scale_at(self, frame) -> float:
        return value_at(self.scale, frame)


class CameraSpec(Spec):
    """A look-at camera; ``fov`` is the horizontal field of view in degrees."""

    origin: KeyVec3 = Field(description="Where the camera is [mesh units].")
    target: KeyVec3 = Field(description="The point the camera looks at [mesh units].")
    up: Direction = Field((0.0, 1.0, 0.0), description="The direction that is up in the picture.")
    fov: keyframable(gt=0, lt=180) = Field(40.0, description="The horizontal field of view [degrees].")

    def at(self, frame) -> dict:
        """``origin``, ``target``, ``up`` (arrays) and ``fov`` at ``frame`` (keywords of scene.Camera)."""
        return {
            "origin": value_at(self.origin, frame),
            "target": value_at(self.target, frame),
            "up": np.asarray(self.up, dtype=np.float64),
            "fov": value_at(self.fov, frame),
        }


class ConstantLightSpec(Spec):
    """Light of one colour from every direction (a uniform sky)."""

    type: Literal["constant"] = Field(description="``constant``.")
    radiance: Radiance = Field((1.0, 1.0, 1.0), description="Its colour and strength (linear RGB).")


class DirectionalLightSpec(Spec):
    """Parallel light from far away (a sun)."""

    type: Literal["directional"] = Field(description="``directional``.")
    direction: Direction = Field(description="The direction the light travels (from the light to the scene).")
    irradiance: Radiance = Field((3.0, 3.0, 3.0), description="Its colour and strength (linear RGB).")


class EnvmapLightSpec(Spec):
    """Light from an environment map around the scene."""

    type: Literal["envmap"] = Field(description="``envmap``.")
    filename: InputFile = Field(description="The environment map: a latitude-longitude image (EXR, HDR, PNG, ...).")
    scale: Positive = Field(1.0, description="Multiplies the map's values.")


class AreaLightSpec(Spec):
    """A square emitter facing its target (a soft box)."""

    type: Literal["area"] = Field(description="``area``.")
    position: Vec3 = Field(description="The centre of the square [mesh units].")
    target: Vec3 = Field((0.0, 0.0, 0.0), description="The point it faces [mesh units].")
    size: Positive = Field(1.0, description="The length of the square's side [mesh units].")
    radiance: Radiance = Field((10.0, 10.0, 10.0), description="Its colour and strength (linear RGB).")

    @model_validator(mode="after")
    def _aimed(self):
        if self.position == self.target:
            raise invalid("position and target are the same point, so the light faces nowhere", "target")
        return self


LightSpec = Annotated[
    Union[ConstantLightSpec, DirectionalLightSpec, EnvmapLightSpec, AreaLightSpec], Field(discriminator="type")
]


class ColourRegionSpec(Spec):
    """The base colour of the feathers rooted in a region of the body (a region as a coat's
    ``roots.region`` gives it)."""

    region: RegionSpec = Field(description="The body region whose feathers take the colour.")
    colour: Colour = Field(description="Their base colour (linear RGB).")


class MaterialSpec(Spec):
    """``colour_map`` (a PNG, JPEG or EXR file) colours each feather by the texture at its root's
    uv on the body (the mesh's OBJ ``vt`` or glTF ``TEXCOORD_0``), mixed over ``colour`` by
    ``colour_map_strength``; on the body material it textures the body itself. 8-bit images are
    sRGB and decoded to linear, EXR is linear (:mod:`farmcoat.render.texture`). ``colour_regions``
    (coat materials) then give the feathers rooted in each region that region's colour, a later
    region over an earlier one. ``variation`` jitters the colour per feather (seeded by the job
    seed). Patterns across a feather need a template with uv (the vaned built-ins):
    ``tip_colour`` over the last ``tip_length`` of the feather (1: a gradient from base to tip),
    ``bars`` dark bands of ``bar_colour`` (default: the base colour at 40 %) ``bar_width`` of each
    period; ``outline`` the width (of the half vane) of a soft, serrated alpha edge and ``barbs``
    stripes along each vane, their gaps ``barb_gap`` transparent, both through Mitsuba's ``mask``
    BSDF. The defaults change nothing."""

    type: Literal["principled", "diffuse", "roughplastic"] = Field(
        "diffuse", description="The BSDF: ``diffuse``, ``principled`` or ``roughplastic``."
    )
    colour: Colour = Field((0.5, 0.5, 0.5), description="The base colour (linear RGB).")
    roughness: Unit = Field(0.5, description="Surface roughness (principled and roughplastic).")
    variation: Unit = Field(0.0, description="How much each feather's colour varies at random (seeded by ``seed``).")
    tip_colour: Optional[Colour] = Field(None, description="The colour of the feathers' tips (linear RGB).")
    tip_length: Unit = Field(
        0.25, description="How much of the feather the tip colour covers (1: a gradient from base to tip)."
    )
    bars: Annotated[int, Field(ge=0, le=64, strict=True)] = Field(
        0, description="The number of dark bands across each feather."
    )
    bar_colour: Optional[Colour] = Field(None, description="The bands' colour (default: the base colour at 40 %).")
    bar_width: Unit = Field(0.35, description="How much of each band's period is dark.")
    outline: Unit = Field(
        0.0, description="The width of a soft, serrated alpha edge, as a share of the half vane (0: none)."
    )
    barbs: Annotated[int, Field(ge=0, le=512, strict=True)] = Field(
        0, description="Barb stripes along each vane, their gaps transparent (0: none)."
    )
    barb_gap: Unit = Field(0.5, description="The transparent share of the space between barb stripes.")
    colour_map: Optional[InputFile] = Field(
        None,
        description="A texture on the body's uv (PNG, JPEG or EXR): each feather takes the colour under its "
        "root; on ``body_material``, the body's own texture.",
    )
    colour_map_strength: Unit = Field(
        1.0, description="How much of the map's colour is mixed over ``colour`` (needs ``colour_map``)."
    )
    colour_regions: list[ColourRegionSpec] = Field(
        [], description="Coat materials: regions of the body whose feathers take a colour of their own."
    )

    @model_validator(mode="after")
    def _mapped(self):
        if self.colour_map is None and self.colour_map_strength != 1.0:
            raise invalid("needs a colour_map (it mixes the map over colour)", "colour_map_strength")
        return self


class LodSpec(Spec):
    """Level of detail of one coat (:mod:`farmcoat.lod`): each feather is drawn by its largest
    projected size over the shot (its bounding sphere's diameter in pixels) as a plain card below
    ``alpha_px``, a card with the material's alpha (outline, barb stripes) from ``alpha_px`` and
    barb curves from ``barb_px`` (null: never). ``barbs`` per vane (0: the material's ``barbs``,
    or 32 without), filling ``barb_width`` of the space between them (default: ``1 - barb_gap``
    of a material with barbs, else 0.6); ``curve`` ``bspline`` (smooth) or ``linear`` (cheaper)."""

    alpha_px: NonNegative = Field(
        16.0, description="From this projected size a feather is a card with the material's alpha [pixels]."
    )
    barb_px: Optional[Positive] = Field(
        256.0, description="From this projected size a feather is barb curves (null: never) [pixels]."
    )
    barbs: Annotated[int, Field(ge=0, le=512, strict=True)] = Field(
        0, description="Barb curves per vane (0: the material's ``barbs``, or 32 without)."
    )
    barb_width: Optional[number(gt=0, le=1)] = Field(
        None,
        description="The share of the space between barbs they fill (default: ``1 - barb_gap`` of a material "
        "with barbs, else 0.6).",
    )
    curve: Literal["bspline", "linear"] = Field(
        "bspline", description="The curves' kind: ``bspline`` (smooth) or ``linear`` (cheaper)."
    )

    @model_validator(mode="after")
    def _ordered(self):
        if self.barb_px is not None and self.alpha_px > self.barb_px:
            got = f"{format_number(self.alpha_px)} > {format_number(self.barb_px)}"
            raise invalid(f"alpha_px must not exceed barb_px ({got})", "alpha_px")
        return self


class RenderSpec(Spec):
    """How each frame is rendered: the renderer, the image, the camera, the lights and the materials."""

    renderer: Literal["mitsuba", "povray"] = Field("mitsuba", description="``mitsuba`` (Mitsuba 3) or ``povray``.")
    variant: Literal["auto", "llvm_ad_rgb", "cuda_ad_rgb", "scalar_rgb"] = Field(
        "auto",
        description="Mitsuba's variant: ``auto`` prefers CUDA, then LLVM, then scalar (``farmcoat doctor`` "
        "says which it picks).",
    )
    width: Count = Field(320, description="The image's width [pixels].")
    height: Count = Field(240, description="The image's height [pixels].")
    spp: number(int, ge=1, le=UINT32_MAX) = Field(  # Mitsuba's sample count is a uint32
        16, description="Samples per pixel."
    )
    integrator: Literal["path", "direct", "volpath"] = Field("path", description="Mitsuba's integrator.")
    max_depth: Count = Field(6, description="The longest light path, in bounces (the path integrators).")
    half: bool = Field(True, description="Colours and normals as 16-bit floats in the EXR (depth is always 32-bit).")
    aovs: Annotated[
        list[Literal["depth", "normal", "feather_id", "cryptomatte", "motion", "position"]], AfterValidator(_unique)
    ] = Field([], description="Extra EXR layers: any of depth, normal, feather_id, cryptomatte, motion, position.")
    channel_names: Literal["openexr", "nuke"] = Field(
        "openexr",
        description="EXR channel names: ``openexr`` (``Z``, ``N.X``, ...) or ``nuke`` (``depth.Z``, ``N.X``, "
        "``P.X``, ``motion.X``, ...).",
    )
    exr_parts: Literal["single", "multipart"] = Field(
        "single",
        description="EXR layout: ``single`` (one part) or ``multipart`` (one part per layer: rgba, depth, N, P, "
        "motion, id, each Cryptomatte layer).",
    )
    exr_compression: Literal["zip", "zips", "piz", "dwaa", "dwab", "none", "rle"] = Field(
        "zip",
        description="The beauty's EXR compression (OpenEXR's names; dwaa and dwab are lossy and need "
        "exr_parts: multipart when there are AOVs). Data layers (depth, normals, position, motion, "
        "ids, Cryptomatte) are always ZIP.",
    )
    colorspace: Literal["lin_rec709_scene", "acescg"] = Field(
        "lin_rec709_scene",
        description="The beauty's colour space in the EXR: lin_rec709_scene (the renders' own: linear, "
        "Rec.709 primaries, D65) or acescg (converted to ACES AP1 primaries); written as the "
        "chromaticities and colorInteropID attributes.",
    )
    visible_only: bool = Field(False, description="Grow only the feathers the camera can see (frustum culling).")
    visible_margin: NonNegative = Field(
        0.1, description="How much wider than the picture culling keeps feathers (0.1: 10 %)."
    )
    camera: CameraSpec = Field(description="The camera.")
    lights: Annotated[list[LightSpec], Field(min_length=1)] = Field(
        [ConstantLightSpec(type="constant")], description="The lights, each chosen by its ``type``."
    )
    body_material: MaterialSpec = Field(MaterialSpec(), description="The body's material.")
    coat_materials: dict[str, MaterialSpec] = Field(
        {}, description="Each coat's material, by coat name (default: the material's defaults)."
    )
    lod: dict[str, LodSpec] = Field(
        {},
        description="Level of detail, by coat name: cards, cards with alpha or barb curves by projected size "
        "(a coat without one is drawn as cards with its material).",
    )
    png: bool = Field(False, description="Also write a tone-mapped PNG beside each EXR.")

    @model_validator(mode="after")
    def _curves_drawn(self):
        if self.renderer != "mitsuba":
            for name, lod in self.lod.items():
                if lod.barb_px is not None:
                    message = f"barb curves need the mitsuba renderer (set barb_px: null for {self.renderer})"
                    raise invalid(message, "lod", name, "barb_px")
        return self

    @model_validator(mode="after")
    def _data_lossless(self):
        # A single-part EXR has one compression for every channel: a lossy one would round the AOVs.
        if self.exr_compression in ("dwaa", "dwab") and self.exr_parts == "single" and self.aovs:
            raise invalid(
                f"{self.exr_compression} is lossy and a single-part EXR would apply it to the AOVs "
                f"({', '.join(self.aovs)}): set exr_parts: multipart (data parts stay ZIP) or a lossless compression",
                "exr_compression",
            )
        return self

    @model_validator(mode="after")
    def _body_unregioned(self):
        if self.body_material.colour_regions:
            raise invalid(
                "colour_regions colour a coat's feathers by their roots; the body takes a colour_map",
                "body_material",
                "colour_regions",
            )
        return self

    def materials(self) -> dict:
        """The materials the job gives, by their place under ``render``: ``("body_material",)`` and
        ``("coat_materials", NAME)`` for each coat that has one."""
        places = {("body_material",): self.body_material}
        places.update({("coat_materials", name): m for name, m in self.coat_materials.items()})
        return places

    @model_validator(mode="after")
    def _image_fits(self):
        # Mitsuba indexes an image's values (pixels x channels, with the film's weight) with 32 bits.
        channels = 5 + sum(AOV_CHANNELS[a] for a in self.aovs)
        values = self.width * self.height * channels
        if values > UINT32_MAX:
            raise invalid(
                f"{self.width}x{self.height} pixels x {channels} channels is {values:,} values, more than "
                f"the {UINT32_MAX:,} a Mitsuba image can hold",
                "width",
            )
        return self


#: Values per pixel of each AOV.
AOV_CHANNELS = {
    "depth": 1,
    "normal": 3,
    "feather_id": 1,
    "cryptomatte": 9 * 16,
    "motion": 3,
    "position": 3,
}  # cryptomatte: a 4x4-finer data pass


class CheckSpec(Spec):
    """Golden-image thresholds: a frame warns when more than ``warnpercent`` % of pixels differ by
    more than ``warn``, fails when more than ``failpercent`` % differ by more than ``fail``, fails
    outright when any pixel differs by more than ``hardfail``, and fails when the HDR-FLIP mean
    exceeds ``flip``."""

    fail: NonNegative = Field(0.02, description="The per-pixel difference that counts as failing.")
    failpercent: number(ge=0, le=100) = Field(1.0, description="Pixels allowed over ``fail`` [%].")
    hardfail: NonNegative = Field(0.5, description="Any pixel differing by more than this fails the frame.")
    warn: NonNegative = Field(0.01, description="The per-pixel difference that counts as a warning.")
    warnpercent: number(ge=0, le=100) = Field(0.1, description="Pixels allowed over ``warn`` before a warning [%].")
    flip: NonNegative = Field(0.01, description="The largest HDR-FLIP mean a frame may have.")

    @model_validator(mode="after")
    def _ordered(self):
        if not self.warn <= self.fail <= self.hardfail:
            got = ", ".join(format_number(x) for x in (self.warn, self.fail, self.hardfail))
            raise invalid(f"need warn <= fail <= hardfail (got {got})")
        return self


Percent = number(ge=0, le=100)


class ExportSpec(Spec):
    """What each frame writes beside its EXR: ``usd``, any of ``coats``, ``body``, ``curves`` (field
    lines), ``barbs`` (the barb curves of the barb-level feathers, :mod:`farmcoat.barbs`), as one
    USD stage per frame (``farmcoat assemble`` merges them); ``meters_per_unit`` is the stage's
    unit (farmcoat's meshes carry none)."""

    usd: Optional[
        Annotated[list[Literal["coats", "body", "curves", "barbs"]], Field(min_length=1), AfterValidator(_unique)]
    ] = Field(None, description="What each frame's USD stage holds: any of coats, body, curves, barbs.")
    meters_per_unit: Positive = Field(1.0, description="The stage's unit: metres per mesh unit.")


class QualitySpec(Spec):
    """Coat quality, measured on every frame with exact tests (:mod:`farmcoat.measure`) and recorded
    in the manifest; ``farmcoat check`` fails a frame whose figures exceed a threshold given here
    (one left out is not checked). ``max_body_crossings`` bounds the feathers (all coats) with a
    triangle crossing the body surface, vertices inside or not (a shallow dip of a triangle edge
    through the skin). ``pop_threshold`` (feather lengths) is where a tip's motion in its root's
    skin frame between frames counts as a pop."""

    max_pairs: Optional[Index] = Field(None, description="The most intersecting feather pairs a frame may have.")
    max_body_crossings: Optional[Index] = Field(
        None, description="The most feathers (all coats) a frame may have with a triangle crossing the body surface."
    )
    max_inside_percent: Optional[Percent] = Field(
        None, description="The largest share of feather vertices inside the body [%]."
    )
    max_pop: Optional[NonNegative] = Field(
        None, description="The farthest a tip may move in its root's skin frame between frames [feather lengths]."
    )
    max_bald_percent: Optional[Percent] = Field(
        None, description="The largest share of the body's area that no feather covers [%]."
    )
    pop_threshold: Positive = Field(0.1, description="Tip motion that counts as a pop [feather lengths].")


class Job(Spec):
    """A shot: the body and how it moves, its coats, the frames and how they are rendered and
    checked. Load one, validated, with :func:`load_job`."""

    name: JobName = Field(description="The job's name: it starts the name of every file a frame writes.")
    frames: Annotated[str, BeforeValidator(frame_range_text)] = Field(
        "1", description="The frames: a range such as 1-48, 1-48x2 or 1,5,10-20, or one frame number."
    )
    fps: Positive = Field(24.0, description="Frames per second: frame f is at time f / fps of a glTF animation.")
    output: OutputDir = Field(description="The run directory the frames, logs and manifest go to.")
    seed: Index = Field(0, description="Seeds the renderer's sampler and the colour variation.")
    body: BodySpec = Field(description="The body the coats grow on, and how it moves.")
    coats: Annotated[list[CoatSpec], Field(min_length=1)] = Field(description="The coats, grown in this order.")
    render: Optional[RenderSpec] = Field(
        None, description="How frames are rendered (none: each frame writes its coats as PLY instead)."
    )
    check: CheckSpec = Field(CheckSpec(), description="The thresholds of ``farmcoat check`` against golden images.")
    quality: Optional[QualitySpec] = Field(
        None, description="Measure every frame's coat quality, record it, and fail ``farmcoat check`` above these."
    )
    export: Optional[ExportSpec] = Field(None, description="What each frame writes beside its EXR (USD).")

    _path: Optional[Path] = PrivateAttr(None)
    _shown: str = PrivateAttr("job")
    _lines: dict = PrivateAttr(default_factory=dict)
    _source: str = PrivateAttr("")
    _overrides: dict = PrivateAttr(default_factory=dict)

    @model_validator(mode="after")
    def _paths_fit(self):
        # As the name's: a path too long for the files a frame writes would fail at the first write.
        for file in longest_files(self.name):
            problem = path_problem(self.output / file)
            if problem:
                raise invalid(f"too long for the files written under it ({file.as_posix()}): {problem}", "output")
        return self

    @model_validator(mode="after")
    def _consistent(self):
        names = [coat.name for coat in self.coats]
        for i, name in enumerate(names):
            if name in names[:i]:
                first = names.index(name)
                raise invalid(f"coat name {name!r} is used twice (also coats[{first}])", "coats", i, "name")
        if self.render is not None:
            for section in ("coat_materials", "lod"):
                for name in getattr(self.render, section):
                    if name not in names:
                        close = difflib.get_close_matches(name, names, n=1)
                        hint = f"did you mean '{close[0]}'?" if close else "coats: " + ", ".join(names)
                        raise invalid(f"no coat is named {name!r} ({hint})", "render", section, name)
            self._check_camera()
        return self

    def _check_camera(self):
        frames = np.asarray(self.camera_probe_frames(), dtype=np.float64)
        cam = self.render.camera.at(frames)
        view = cam["target"] - cam["origin"]
        length = np.linalg.norm(view, axis=1)
        side = np.linalg.norm(np.cross(view, cam["up"]), axis=1)
        for problem, bad in (
            ("origin and target are the same point", length <= 0),
            ("up is parallel to the view direction", side <= 1e-9 * length * np.linalg.norm(cam["up"])),
        ):
            if bad.any():
                raise invalid(f"{problem} at frame {int(frames[np.argmax(bad)])}", "render", "camera")

    def camera_probe_frames(self, frames=None, limit: int = 4096) -> list[int]:
        """The frames at which to check the camera: every frame of ``frames`` (default: the job's)
        when there are at most ``limit``; else ``limit`` frames spread evenly, the first and the
        last, and the frames on either side of each camera keyframe. Bounded, so that
        ``frames: 1-1000000`` validates in moments."""
        frames = self.frame_set() if frames is None else FrameSet.of(frames)
        if len(frames) <= limit or self.render is None:
            return list(frames)
        keys = set()
        camera = self.render.camera
        for track in (camera.origin, camera.target, camera.fov):
            for key in getattr(track, "curve", ())[:limit]:
                keys.update(frames.around(key.frame))
        return sorted(keys.union(frames.sample(limit)))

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
        return where_in_file(self._shown, self._lines, tuple(path))

    def error(self, message: str, *path) -> FarmcoatError:
        """A :class:`FarmcoatError` for a problem at a field path: ``raise job.error("...", "coats", 0)``."""
        return FarmcoatError(f"{self.where(*path)}: {message}")

    # -- derived values --------------------------------------------------------------------------

    def frame_list(self) -> list[int]:
        """The job's frames, sorted and unique."""
        return list(self.frame_set())

    def frame_set(self) -> FrameSet:
        """The job's frames as a :class:`FrameSet` (O(ranges), however many frames)."""
        return FrameSet.parse(self.frames)

    def key_curves(self, coat_index: int) -> list[KeyCurve]:
        """The key curves of one coat, labelled with their place in the job file."""
        keys = self.coats[coat_index].keys
        return [key.curve_of(self.where("coats", coat_index, "keys", i)) for i, key in enumerate(keys)]

    def input_files(self) -> list[Path]:
        """Every file the job reads, sorted: the files its fields name (mesh, templates, masks,
        environment and colour maps), a glTF body's external buffers, and every file of its mesh
        sequence, those outside the job's frames too (which exist sets the sequence's frame range,
        and a frame's motion reads the next). A glTF that cannot be read is one line naming
        ``body.mesh``."""
        files = {p for p in model_paths(self) if p not in (self.output, self.body.sequence)}
        mesh = self.body.mesh
        if mesh.suffix.lower() in (".gltf", ".glb"):
            from ..animation.gltf import gltf_input_files

            try:
                buffers = gltf_input_files(mesh)
            except FarmcoatError as exc:
                raise self.error(str(exc), "body", "mesh") from None
            # Under the mesh's folder as the job names it, not as symbolic links resolve: the hash
            # keys files by their path from the job file, the same on every machine.
            files.update(mesh.parent / buffer.relative_to(mesh.parent.resolve()) for buffer in buffers)
        if self.body.sequence is not None:
            from ..animation.sequence import sequence_frames

            pattern = str(self.body.sequence)
            files.update(Path(pattern.format(frame=f)) for f in sequence_frames(pattern))
        return sorted(files)
