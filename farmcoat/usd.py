"""USD out (usd-core): a frame's coats, body and guide curves as a USD stage, and one shot stage
with time samples over a run's frames.

A frame file (``NAME.####.usd``, binary ``usdc`` content) holds, under the default prim ``/Shot``
(kind ``assembly``)::

    /Shot/Body                  UsdGeomMesh (kind ``component``): the body at the frame, vertex normals
    /Shot/Coats                 UsdGeomScope (kind ``group``)
    /Shot/Coats/<coat>          UsdGeomMesh per coat (kind ``component``): vertex normals, primvars
                                feather_id and coat_id (int, uniform: one per face), uv (from the
                                template's ``uv``, when it has one)
    /Shot/Guides/<coat>         UsdGeomBasisCurves (purpose ``guide``: drawn by no renderer, only by a
                                viewer asked for guides): the coat's field lines from its roots, widths
                                tapering along each line
    /Shot/Barbs/<coat>/<kind>   UsdGeomBasisCurves (``barbs`` export, on request): the barbs and
                                rachises (or strands) of the coat's barb-level feathers
                                (:mod:`farmcoat.barbs`; every feather without ``render.lod``), cubic
                                B-splines or linear, widths per vertex, primvar feather_id (uniform)

so the models (``Usd.ModelAPI``) are ``/Shot``, the body and each coat, a valid model hierarchy
(every model's ancestors are groups, no model inside a component); the guides and barbs are no models.
Every value is authored at the frame's time code, and the stage's ``metersPerUnit``, ``upAxis``
(Y), ``timeCodesPerSecond`` and ``framesPerSecond`` (the job's fps) and start and end time codes set.
:func:`assemble` merges a run's frame files into one stage whose attributes carry one time sample
per frame (topology may change between frames: culled coats do). Every write is atomic
(:func:`farmcoat.fileio.atomic_path`); bad input is one :class:`~farmcoat.errors.FarmcoatError` line.
"""

from __future__ import annotations

import functools
import re
from collections.abc import Iterable, Sequence
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np

from ._extras import require
from ._version import __version__
from .errors import FarmcoatError
from .fileio import atomic_path
from .geometry import area_weighted_normals, vertex_normals
from .rundir import RunDir, is_temporary

#: What a frame file can hold (the names of a job's ``export: usd:`` list and of ``--usd``), and
#: what it holds when none are named (barbs only on request: they are many).
EXPORTS = ("coats", "body", "curves", "barbs")
DEFAULT_EXPORTS = ("coats", "body", "curves")
#: Curve types and the bases of cubic curves (UsdGeomBasisCurves' tokens).
CURVE_TYPES = ("linear", "cubic")
CURVE_BASES = ("bezier", "bspline", "catmullRom")
UP_AXES = ("Y", "Z")
ROOT = "/Shot"
_EXTENSIONS = {".usd": "usdc", ".usdc": "usdc", ".usda": "usda"}
_FRAME_FILE = re.compile(r"^(?P<name>.+)\.(?P<frame>-?\d+)\.usdc?$")


@functools.lru_cache(maxsize=1)
def _pxr() -> Any:
    """The pxr modules used here, or one line naming the install extra that brings it."""
    require("pxr", "usd")
    from pxr import Kind, Sdf, Tf, Usd, UsdGeom, Vt

    return SimpleNamespace(Kind=Kind, Sdf=Sdf, Tf=Tf, Usd=Usd, UsdGeom=UsdGeom, Vt=Vt)


# -- checks ------------------------------------------------------------------------------------------
def check_exports(names: str | Iterable[str] | None, where: str = "usd") -> tuple[str, ...]:
    """The export names of ``names`` (a list, or text like ``"coats,body"``; None: :data:`DEFAULT_EXPORTS`),
    refusing an unknown one in one line."""
    if names is None:
        return DEFAULT_EXPORTS
    if isinstance(names, str):
        names = [n.strip() for n in names.split(",") if n.strip()]
    out: list[str] = []
    for name in names:
        if not isinstance(name, str) or name not in EXPORTS:
            raise FarmcoatError(f"{where}: unknown export {name!r:.60} (choose from {', '.join(EXPORTS)})")
        if name not in out:
            out.append(name)
    if not out:
        raise FarmcoatError(f"{where}: no export named (choose from {', '.join(EXPORTS)})")
    return tuple(out)


def _usd_format(path: Path, where: str) -> str:
    fmt = _EXTENSIONS.get(path.suffix.lower())
    if fmt is None:
        raise FarmcoatError(f"{where}: {path}: a USD file needs a .usd, .usdc or .usda name")
    return fmt


def _inside(path: Path, root: Path | None, where: str) -> Path:
    """``path`` (relative ones taken under ``root``), refused when it resolves outside ``root``."""
    path = Path(path)
    if root is None:
        return path
    root = Path(root)
    if not path.is_absolute():
        path = root / path
    real, top = path.resolve(), root.resolve()
    if not real.is_relative_to(top):
        raise FarmcoatError(f"{where}: {path} resolves to {real}, outside the output directory {top}")
    return path


def frame_usd_path(rundir: RunDir, name: str, frame: int) -> Path:
    """Where frame ``frame`` of job ``name`` writes its USD file: the run directory's ``usd`` kind
    of path, or (while the layout has none) the coat file's path with a ``.usd`` extension."""
    paths = rundir.frame_paths(name, frame)
    if "usd" in paths:
        return paths["usd"]
    return paths["coat"].with_suffix(".usd")


# -- building blocks -----------------------------------------------------------------------------------
def _time(frame: float | None) -> Any:
    Usd = _pxr().Usd
    return Usd.TimeCode.Default() if frame is None else Usd.TimeCode(float(frame))


def _set_kind(prim: Any, kind: str) -> None:
    """Make ``prim`` (a prim or a schema object) a model of ``kind`` (a ``Kind.Tokens`` name)."""
    pxr = _pxr()
    prim = prim.GetPrim() if hasattr(prim, "GetPrim") else prim
    pxr.Usd.ModelAPI(prim).SetKind(getattr(pxr.Kind.Tokens, kind))


def _set_extent(boundable: Any, points: np.ndarray, time: Any) -> None:
    if len(points):
        lo, hi = points.min(axis=0), points.max(axis=0)
        boundable.CreateExtentAttr().Set([tuple(map(float, lo)), tuple(map(float, hi))], time)


def define_mesh(
    stage: Any, path: str, vertices, faces, normals=None, frame: float | None = None, double_sided: bool = False
) -> Any:
    """A triangle UsdGeomMesh at ``path`` (no subdivision, right-handed, vertex normals)."""
    pxr = _pxr()
    UsdGeom, Vt = pxr.UsdGeom, pxr.Vt
    V = np.ascontiguousarray(vertices, dtype=np.float32).reshape(-1, 3)
    F = np.ascontiguousarray(faces, dtype=np.int32).reshape(-1, 3)
    t = _time(frame)
    mesh = UsdGeom.Mesh.Define(stage, path)
    mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
    mesh.CreateOrientationAttr(UsdGeom.Tokens.rightHanded)
    mesh.CreateDoubleSidedAttr(bool(double_sided))
    mesh.CreatePointsAttr().Set(Vt.Vec3fArray.FromNumpy(V), t)
    mesh.CreateFaceVertexCountsAttr().Set(Vt.IntArray.FromNumpy(np.full(len(F), 3, np.int32)), t)
    mesh.CreateFaceVertexIndicesAttr().Set(Vt.IntArray.FromNumpy(F.reshape(-1)), t)
    if normals is not None:
        N = np.ascontiguousarray(normals, dtype=np.float32).reshape(-1, 3)
        mesh.CreateNormalsAttr().Set(Vt.Vec3fArray.FromNumpy(N), t)
        mesh.SetNormalsInterpolation(UsdGeom.Tokens.vertex)
    _set_extent(mesh, V, t)
    return mesh


def _primvar(prim: Any, name: str, type_name: Any, interpolation: str, values: Any, frame: float | None) -> Any:
    pv = _pxr().UsdGeom.PrimvarsAPI(prim).CreatePrimvar(name, type_name, interpolation)
    pv.Set(values, _time(frame))
    return pv


def write_curves(
    stage: Any,
    path: str,
    polylines: Sequence[Any],
    widths: Any,
    curve_type: str = "linear",
    basis: str = "bspline",
    frame: float | None = None,
) -> Any:
    """UsdGeomBasisCurves at ``path`` from ``polylines`` (a list of (n_i, 3) arrays).

    ``widths``: one number (constant), one per curve (uniform), one per vertex (vertex) or, for
    cubic curves, one per varying point (varying); the interpolation is chosen by
    ``UsdGeomBasisCurves.ComputeInterpolationForSize`` and a size it refuses is one line. Cubic
    curves take ``basis`` (bezier, bspline or catmullRom) and need at least 4 vertices each
    (bezier: 3k + 1); linear ones need 2. Curves are non-periodic.
    """
    pxr = _pxr()
    UsdGeom, Vt = pxr.UsdGeom, pxr.Vt
    if curve_type not in CURVE_TYPES:
        raise FarmcoatError(f"curves: unknown type {curve_type!r} (choose from {', '.join(CURVE_TYPES)})")
    if curve_type == "cubic" and basis not in CURVE_BASES:
        raise FarmcoatError(f"curves: unknown basis {basis!r} (choose from {', '.join(CURVE_BASES)})")
    lines = []
    for i, line in enumerate(polylines):
        try:
            P = np.asarray(line, dtype=np.float64)
        except (TypeError, ValueError):
            raise FarmcoatError(f"curves: curve {i} is not numeric") from None
        if P.ndim != 2 or P.shape[1] != 3:
            raise FarmcoatError(f"curves: curve {i} must be an (n, 3) array of points, got shape {P.shape}")
        if not np.isfinite(P).all():
            raise FarmcoatError(f"curves: curve {i} has NaN or infinite points")
        least = 2 if curve_type == "linear" else 4
        if len(P) < least:
            raise FarmcoatError(f"curves: curve {i} has {len(P)} vertices; a {curve_type} curve needs at least {least}")
        if curve_type == "cubic" and basis == "bezier" and (len(P) - 1) % 3:
            raise FarmcoatError(f"curves: curve {i} has {len(P)} vertices; a bezier curve needs 3k + 1")
        lines.append(P)
    counts = np.array([len(P) for P in lines], dtype=np.int32)
    points = np.concatenate(lines) if lines else np.zeros((0, 3))
    W = np.atleast_1d(np.asarray(widths, dtype=np.float64)).reshape(-1)
    if not np.isfinite(W).all() or (W < 0).any():
        raise FarmcoatError("curves: widths must be finite and not negative")
    t = _time(frame)
    curves = UsdGeom.BasisCurves.Define(stage, path)
    curves.CreateTypeAttr(curve_type)
    curves.CreateBasisAttr(basis)
    curves.CreateWrapAttr(UsdGeom.Tokens.nonperiodic)
    curves.CreateCurveVertexCountsAttr().Set(Vt.IntArray.FromNumpy(counts), t)
    curves.CreatePointsAttr().Set(Vt.Vec3fArray.FromNumpy(points.astype(np.float32)), t)
    interpolation = curves.ComputeInterpolationForSize(len(W), t)
    if len(W) == len(points) and len(points) > 1:
        interpolation = UsdGeom.Tokens.vertex  # for linear curves vertex and varying are the same size
    if not interpolation:
        sizes = {
            "constant": 1,
            "uniform": len(counts),
            "varying": curves.ComputeVaryingDataSize(t),
            "vertex": len(points),
        }
        raise FarmcoatError(
            f"curves: {len(W)} widths fit no interpolation of {len(counts)} {curve_type} curves "
            f"({', '.join(f'{k} {v}' for k, v in sizes.items())})"
        )
    curves.CreateWidthsAttr().Set(Vt.FloatArray.FromNumpy(W.astype(np.float32)), t)
    curves.SetWidthsInterpolation(interpolation)
    if len(points):
        # the extent of curves includes their half widths
        half = float(W.max()) / 2
        lo, hi = points.min(axis=0) - half, points.max(axis=0) + half
        curves.GetExtentAttr().Set([tuple(map(float, lo)), tuple(map(float, hi))], t)
    return curves


def field_lines(grown: Any, step: float | None = None, count: int = 20) -> tuple[list[np.ndarray], np.ndarray]:
    """A grown coat's field lines from its roots (as :meth:`farmcoat.coat.GrownCoat.write_field_lines`
    traces them) and per-vertex widths that taper from a twentieth of the mean feather size to a tenth of that."""
    size = float(grown.scales[grown.roots].mean() * float(grown.spec.scale)) if len(grown.roots) else 1.0
    if step is None:
        step = size / 10
    lines = grown.field.trace(grown.surface.vertices[grown.roots], step, count) if len(grown.roots) else []
    taper = np.linspace(1.0, 0.1, count) * size / 20
    return [np.asarray(L) for L in lines], np.tile(taper, len(lines))


def _name(text: str, taken: set[str]) -> str:
    """A valid, unused prim name for ``text``."""
    Tf = _pxr().Tf
    base = Tf.MakeValidIdentifier(str(text)) or "coat"
    name, n = base, 2
    while name in taken:
        name, n = f"{base}_{n}", n + 1
    taken.add(name)
    return name


def _template_uv(template: Any, corners: int) -> tuple[np.ndarray, str] | None:
    """The template's UVs as (values, interpolation): (J, 2) per vertex, or (T, 3, 2) per triangle corner."""
    uv = getattr(template, "uv", None)
    if uv is None:
        return None
    uv = np.asarray(uv, dtype=np.float64)
    J, T = len(template.vertices), len(template.faces)
    if uv.shape == (J, 2):
        return uv, "vertex"
    if uv.shape in ((T, 3, 2), (T * 3, 2)):
        return uv.reshape(-1, 2), "faceVarying"
    raise FarmcoatError(
        f"{template.name}: uv must be ({J}, 2) per vertex or ({T}, 3, 2) per triangle corner, got shape {uv.shape}"
    )


def _coat_parts(coats: Any) -> tuple[Any, list[Any]]:
    """The frame's whole coat and each coat's template (None for a plain Coat)."""
    if hasattr(coats, "grown"):
        return coats.coat(), [g.spec.template for g in coats.grown]
    if all(hasattr(coats, a) for a in ("vertices", "faces", "feather_id", "coat_id", "names")):
        return coats, [None] * len(coats.names)
    raise FarmcoatError(f"usd: expected a Coat or FrameCoats, got {type(coats).__name__}")


def _write_coats(stage: Any, coat: Any, templates: list[Any], frame: float | None) -> None:
    pxr = _pxr()
    Sdf, Vt, UsdGeom = pxr.Sdf, pxr.Vt, pxr.UsdGeom
    _set_kind(UsdGeom.Scope.Define(stage, f"{ROOT}/Coats"), "group")  # a model's ancestors must all be groups
    taken: set[str] = set()
    V = np.asarray(coat.vertices, dtype=np.float64)
    F = np.asarray(coat.faces, dtype=np.int64)
    for c, coat_name in enumerate(coat.names):
        mine = np.flatnonzero(np.asarray(coat.coat_id) == c)
        used = np.unique(F[mine]) if len(mine) else np.zeros(0, np.int64)
        remap = np.zeros(len(V), dtype=np.int64)
        remap[used] = np.arange(len(used))
        Vc, Fc = V[used], remap[F[mine]]
        path = f"{ROOT}/Coats/{_name(coat_name, taken)}"
        mesh = define_mesh(
            stage, path, Vc, Fc, area_weighted_normals(Vc, Fc) if len(Fc) else None, frame, double_sided=True
        )
        mesh.GetPrim().SetCustomDataByKey("farmcoat:coat_name", str(coat_name))
        _set_kind(mesh, "component")
        ints = Sdf.ValueTypeNames.IntArray
        _primvar(
            mesh,
            "feather_id",
            ints,
            UsdGeom.Tokens.uniform,
            Vt.IntArray.FromNumpy(np.asarray(coat.feather_id)[mine].astype(np.int32)),
            frame,
        )
        _primvar(
            mesh,
            "coat_id",
            ints,
            UsdGeom.Tokens.uniform,
            Vt.IntArray.FromNumpy(np.asarray(coat.coat_id)[mine].astype(np.int32)),
            frame,
        )
        template = templates[c] if c < len(templates) else None
        uv = _template_uv(template, len(Fc) * 3) if template is not None else None
        if uv is not None and template is not None and len(used):
            values, interpolation = uv
            J = len(template.vertices)
            if interpolation == "vertex":
                # vertex k of a coat from Coat.from_feathers is template vertex k % J
                st = values[(used - used.min()) % J]
            else:
                st = np.tile(values, (len(Fc) // len(template.faces), 1))
            _primvar(
                mesh,
                "uv",
                Sdf.ValueTypeNames.TexCoord2fArray,
                interpolation,
                Vt.Vec2fArray.FromNumpy(st.astype(np.float32)),
                frame,
            )


def _new_stage(fps: float, meters_per_unit: float, up_axis: str, start: float | None, end: float | None) -> Any:
    pxr = _pxr()
    Usd, UsdGeom = pxr.Usd, pxr.UsdGeom
    if up_axis not in UP_AXES:
        raise FarmcoatError(f"usd: up axis {up_axis!r} (choose from {', '.join(UP_AXES)})")
    if not (isinstance(fps, (int, float)) and np.isfinite(fps) and fps > 0):
        raise FarmcoatError(f"usd: fps must be a positive number, got {fps!r}")
    if not (isinstance(meters_per_unit, (int, float)) and np.isfinite(meters_per_unit) and meters_per_unit > 0):
        raise FarmcoatError(f"usd: meters per unit must be a positive number, got {meters_per_unit!r}")
    stage = Usd.Stage.CreateInMemory()
    UsdGeom.SetStageMetersPerUnit(stage, float(meters_per_unit))
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y if up_axis == "Y" else UsdGeom.Tokens.z)
    stage.SetTimeCodesPerSecond(float(fps))
    stage.SetFramesPerSecond(float(fps))
    if start is not None and end is not None:
        stage.SetStartTimeCode(float(start))
        stage.SetEndTimeCode(float(end))
    root = UsdGeom.Xform.Define(stage, ROOT)
    _set_kind(root, "assembly")  # here for the shot too: assemble merges /Shot's attributes, not its metadata
    stage.SetDefaultPrim(root.GetPrim())
    return stage


def _export(stage: Any, path: Path, where: str, data: dict[str, Any]) -> Path:
    fmt = _usd_format(path, where)
    layer = stage.GetRootLayer()
    layer.customLayerData = {"farmcoat": {"version": __version__, **{k: v for k, v in data.items() if v is not None}}}
    with atomic_path(path) as tmp:
        if not layer.Export(str(tmp), args={"format": fmt}):
            raise FarmcoatError(f"{where}: {path}: USD could not write the file")
    return path


# -- frame files -----------------------------------------------------------------------------------------
def frame_stage(
    coats: Any,
    body: tuple[Any, Any] | None = None,
    frame: float | None = None,
    fps: float = 24.0,
    exports: str | Iterable[str] | None = None,
    meters_per_unit: float = 1.0,
    up_axis: str = "Y",
    curves: dict[str, tuple[Sequence[Any], Any]] | None = None,
    barbs: dict[str, dict[str, Any]] | None = None,
) -> Any:
    """One frame as an in-memory USD stage (see the module's docstring for its prims).

    ``coats``: a :class:`farmcoat.coat.Coat` or a :class:`farmcoat.pipeline.FrameCoats` (whose body
    and frame number are used unless ``body`` or ``frame`` are given). ``exports``: which of
    :data:`EXPORTS` to write (default all). ``curves``: ``{name: (polylines, widths)}`` written as
    ``/Shot/Guides/<name>`` (default for FrameCoats: each coat's field lines). ``barbs``:
    ``{coat: {kind: (Curves, feather ids)}}`` as :func:`farmcoat.render.curves.coat_curves` gives
    them (default for FrameCoats: with its default settings).
    """
    pxr = _pxr()
    exports = check_exports(exports)
    if hasattr(coats, "grown"):
        body = (coats.vertices, coats.faces) if body is None else body
        frame = coats.frame if frame is None else frame
        if curves is None and "curves" in exports:
            curves = {g.spec.name: field_lines(g) for g in coats.grown if len(g.roots)}
        if barbs is None and "barbs" in exports:
            from .render.curves import coat_curves

            barbs = coat_curves(coats)
    stage = _new_stage(fps, meters_per_unit, up_axis, frame, frame)
    if "coats" in exports:
        coat, templates = _coat_parts(coats)
        _write_coats(stage, coat, templates, frame)
        stage.GetPrimAtPath(ROOT).CreateAttribute(
            "farmcoat:coatNames",
            pxr.Sdf.ValueTypeNames.StringArray,
            custom=True,
            variability=pxr.Sdf.VariabilityUniform,
        ).Set([str(n) for n in coat.names])
    if "body" in exports and body is not None:
        V = np.asarray(body[0], dtype=np.float64)
        F = np.asarray(body[1], dtype=np.int64)
        _set_kind(define_mesh(stage, f"{ROOT}/Body", V, F, vertex_normals(V, F), frame), "component")
    if "curves" in exports and curves:
        pxr.UsdGeom.Scope.Define(stage, f"{ROOT}/Guides")
        taken: set[str] = set()
        for name, (lines, widths) in curves.items():
            guide = write_curves(stage, f"{ROOT}/Guides/{_name(name, taken)}", lines, widths, frame=frame)
            # guides, not hair: Hydra, Blender and renderers leave guide-purpose prims out
            guide.CreatePurposeAttr(pxr.UsdGeom.Tokens.guide)
    if "barbs" in exports and barbs:
        _write_barbs(stage, barbs, frame)
    return stage


def _write_barbs(stage: Any, barbs: dict[str, dict[str, Any]], frame: float | None) -> None:
    """``/Shot/Barbs/<coat>/<kind>``: each kind of a coat's curves as one BasisCurves."""
    pxr = _pxr()
    pxr.UsdGeom.Scope.Define(stage, f"{ROOT}/Barbs")
    taken: set[str] = set()
    for name, kinds in barbs.items():
        scope = f"{ROOT}/Barbs/{_name(name, taken)}"
        pxr.UsdGeom.Scope.Define(stage, scope)
        for kind, (curves, ids) in kinds.items():
            cubic = curves.basis == "bspline"
            prim = write_curves(
                stage,
                f"{scope}/{_name(kind, set())}",
                curves.points,
                2.0 * curves.radii.reshape(-1),  # USD widths are diameters
                curve_type="cubic" if cubic else "linear",
                basis="bspline",
                frame=frame,
            )
            ints = pxr.Sdf.ValueTypeNames.IntArray
            values = pxr.Vt.IntArray.FromNumpy(np.asarray(ids, dtype=np.int32))
            _primvar(prim, "feather_id", ints, pxr.UsdGeom.Tokens.uniform, values, frame)


def write_frame_usd(
    path: str | Path,
    coats: Any,
    body: tuple[Any, Any] | None = None,
    frame: float | None = None,
    fps: float = 24.0,
    exports: str | Iterable[str] | None = None,
    root: str | Path | None = None,
    meters_per_unit: float = 1.0,
    up_axis: str = "Y",
    curves: dict[str, tuple[Sequence[Any], Any]] | None = None,
    barbs: dict[str, dict[str, Any]] | None = None,
) -> Path:
    """Write :func:`frame_stage` to ``path`` atomically (``.usd``/``.usdc``: binary crate, ``.usda``:
    text); ``root``: the output directory ``path`` must resolve inside. Returns the path."""
    path = _inside(Path(path), Path(root) if root is not None else None, "usd")
    _usd_format(path, "usd")
    if frame is None and hasattr(coats, "grown"):
        frame = coats.frame
    stage = frame_stage(coats, body, frame, fps, exports, meters_per_unit, up_axis, curves, barbs)
    return _export(stage, path, "usd", {"frame": frame})


# -- the shot ----------------------------------------------------------------------------------------------
def frame_files(run_dir: str | Path, name: str | None = None) -> dict[int, Path]:
    """A run's per-frame USD files by frame: those the manifest records (``outputs: usd``), else
    the files named ``NAME.####.usd`` where :func:`frame_usd_path` puts them (``name``: the job's,
    default the manifest's; needed only when several jobs share the folder)."""
    rundir = RunDir(run_dir)
    if not rundir.root.is_dir():
        raise FarmcoatError(f"{rundir.root}: not a directory (a run's output directory)")
    manifest = rundir.read_manifest()
    name = name or manifest.get("job")
    found: dict[int, Path] = {}
    for frame, record in manifest.get("frames", {}).items():
        path = rundir.output(record, "usd") if record.get("status") == "done" else None
        if path is not None:
            found[int(frame)] = path
    if found:
        return dict(sorted(found.items()))
    folder = frame_usd_path(rundir, name or "x", 0).parent
    names: set[str] = set()
    if folder.is_dir():
        for p in sorted(folder.iterdir()):
            m = _FRAME_FILE.match(p.name)
            if m is None or is_temporary(p) or not p.is_file():
                continue
            if name is None or m["name"] == name:
                names.add(m["name"])
                found[int(m["frame"])] = p
    if len(names) > 1:
        raise FarmcoatError(f"{folder}: USD frames of several jobs ({', '.join(sorted(names))}); name the job")
    return dict(sorted(found.items()))


def _merge_layer(out: Any, layer: Any, frame: int, present: dict[str, set[int]]) -> None:
    """Copy ``layer``'s prims into ``out`` (first sight: the whole spec) and add its time samples."""
    Sdf = _pxr().Sdf

    def visit(spec: Any, copied: bool = False) -> None:
        path = spec.path
        if path != Sdf.Path.absoluteRootPath:
            present.setdefault(str(path), set()).add(frame)
            if not copied and out.GetPrimAtPath(path) is None:
                Sdf.CopySpec(layer, path, out, path)
                copied = True  # the children and their samples came along
            for attr in [] if copied else spec.attributes:
                target = out.GetAttributeAtPath(attr.path)
                if target is None:
                    Sdf.CopySpec(layer, attr.path, out, attr.path)
                    continue
                for t in layer.ListTimeSamplesForPath(attr.path):
                    out.SetTimeSample(attr.path, t, layer.QueryTimeSample(attr.path, t))
        for child in spec.nameChildren:
            visit(child, copied)

    visit(layer.pseudoRoot)


def assemble(
    run_dir: str | Path, out_usd: str | Path, name: str | None = None, frames: Iterable[int] | None = None
) -> Path:
    """Merge a run's per-frame USD files into one stage at ``out_usd`` (relative: inside the run
    directory, which it must resolve inside, never over one of the run's own files:
    :meth:`~farmcoat.rundir.RunDir.refuse_own`) whose attributes have one time sample per frame; prims
    missing at some frames are made invisible there. The stage's time codes span the frames, and
    its ``timeCodesPerSecond``, ``metersPerUnit`` and ``upAxis`` are the frame files' (which must
    agree). Returns the path."""
    pxr = _pxr()
    Sdf, Usd, UsdGeom = pxr.Sdf, pxr.Usd, pxr.UsdGeom
    root = Path(run_dir)
    out_path = RunDir(root).refuse_own(_inside(Path(out_usd), root, "assemble --usd"), "assemble --usd")
    _usd_format(out_path, "assemble --usd")
    files = frame_files(root, name)
    if frames is not None:
        wanted = set(frames)
        missing = sorted(wanted - set(files))
        if missing:
            raise FarmcoatError(f"{root}: no USD file for frame {missing[0]} (written by `farmcoat run --usd`)")
        files = {f: p for f, p in files.items() if f in wanted}
    if not files:
        raise FarmcoatError(f"{root}: no USD frames to assemble (write them with `farmcoat run --usd`)")
    first = None
    present: dict[str, set[int]] = {}
    stage: Any = None
    for frame, path in files.items():
        try:
            # anonymous: never a cached layer of an earlier version of the file
            layer = Sdf.Layer.OpenAsAnonymous(str(path))
        except pxr.Tf.ErrorException as exc:
            raise FarmcoatError(f"{path}: not a readable USD file ({str(exc).strip().splitlines()[-1]})") from None
        if layer is None:
            raise FarmcoatError(f"{path}: not a readable USD file")
        meta = (layer.timeCodesPerSecond, layer.pseudoRoot.GetInfo("metersPerUnit"), layer.pseudoRoot.GetInfo("upAxis"))
        if first is None:
            first = meta
            stage = _new_stage(meta[0], meta[1] or 1.0, str(meta[2] or "Y"), min(files), max(files))
            stage.GetRootLayer().defaultPrim = layer.defaultPrim or ROOT.strip("/")
        elif meta != first:
            raise FarmcoatError(
                f"{path}: timeCodesPerSecond, metersPerUnit or upAxis {meta} differ from the first frame's {first}"
            )
        _merge_layer(stage.GetRootLayer(), layer, frame, present)
    everywhere = set(files)
    for prim_path, seen in present.items():
        prim = stage.GetPrimAtPath(prim_path)
        if seen != everywhere and prim and prim.IsA(UsdGeom.Imageable):
            vis = UsdGeom.Imageable(prim).CreateVisibilityAttr()
            for f in sorted(everywhere):
                vis.Set(UsdGeom.Tokens.inherited if f in seen else UsdGeom.Tokens.invisible, Usd.TimeCode(f))
    return _export(
        stage, out_path, "assemble --usd", {"frames": pxr.Vt.IntArray(sorted(files)), "run": str(root.resolve())}
    )
