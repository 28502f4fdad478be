"""USD out, read back with usd-core: counts, primvars, interpolations, curves, time samples, stage
metadata, usdchecker's validators, and bad inputs."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

pxr = pytest.importorskip("pxr", reason="usd-core (farmcoat[usd]) is not installed")

from pxr import Kind, Sdf, Usd, UsdGeom  # noqa: E402

import farmcoat as fc  # noqa: E402
from farmcoat import usd  # noqa: E402
from farmcoat.coat import CoatInputs, Roots, Surface, grow  # noqa: E402
from farmcoat.errors import FarmcoatError  # noqa: E402
from farmcoat.pipeline import FrameCoats  # noqa: E402
from farmcoat.rundir import RunDir  # noqa: E402

from .meshes import load  # noqa: E402


# -- fixtures ------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def body():
    return load("spot")


def _grown(body, count, name, template="contour", offset=(0.0, 0.0, 0.0)):
    V, F = body
    surface = Surface(np.asarray(V) + offset, F, "spot.obj")
    spec = CoatInputs(fc.Template.builtin(template), [0], [[0, 0, -0.05]], roots=Roots.thinned(count=count), name=name)
    return grow(surface, spec)


def frame_coats(body, frame, counts=(40, 25), offset=(0.0, 0.0, 0.0)):
    V, F = body
    names = ("body feathers", "tail")
    grown = [_grown(body, n, names[i], ("contour", "flight")[i], offset) for i, n in enumerate(counts) if n]
    return FrameCoats(frame, np.asarray(V) + offset, F, grown)


@pytest.fixture(scope="module")
def frame3(body):
    return frame_coats(body, 3)


@pytest.fixture(scope="module")
def written(frame3, tmp_path_factory):
    path = tmp_path_factory.mktemp("usd") / "shot.0003.usd"
    usd.write_frame_usd(path, frame3, fps=30.0, meters_per_unit=0.01)
    return path


def open_stage(path) -> Usd.Stage:
    stage = Usd.Stage.Open(str(path))
    assert stage, path
    return stage


# -- a usdchecker-style validation -----------------------------------------------------------------------
def validation_errors(stage: Usd.Stage) -> list[str]:
    """What usdchecker reports: UsdValidation's registered validators (usd-core >= 24.11), else
    UsdUtils.ComplianceChecker, else the same rules checked by hand."""
    try:
        from pxr import UsdValidation
    except ImportError:
        UsdValidation = None
    if UsdValidation is not None:
        context = UsdValidation.ValidationContext(UsdValidation.ValidationRegistry().GetOrLoadAllValidators())
        return [
            f"{e.GetName()}: {e.GetMessage()}"
            for e in context.Validate(stage)
            if e.GetType() == UsdValidation.ValidationErrorType.Error
        ]
    from pxr import UsdUtils

    if hasattr(UsdUtils, "ComplianceChecker"):
        checker = UsdUtils.ComplianceChecker()
        checker.CheckCompliance(stage.GetRootLayer().realPath)
        return list(checker.GetErrors()) + list(checker.GetFailedChecks())
    return hand_checks(stage)


def hand_checks(stage: Usd.Stage) -> list[str]:
    """The stage-metadata rules and geometric consistency, by hand."""
    errors = []
    if not stage.GetDefaultPrim():
        errors.append("no defaultPrim")
    if not stage.HasAuthoredMetadata("metersPerUnit"):
        errors.append("no metersPerUnit")
    if not stage.HasAuthoredMetadata("upAxis"):
        errors.append("no upAxis")
    for prim in stage.Traverse():
        if prim.IsA(UsdGeom.Mesh):
            mesh = UsdGeom.Mesh(prim)
            for t in mesh.GetPointsAttr().GetTimeSamples() or [Usd.TimeCode.Default()]:
                ok, why = UsdGeom.Mesh.ValidateTopology(
                    mesh.GetFaceVertexIndicesAttr().Get(t),
                    mesh.GetFaceVertexCountsAttr().Get(t),
                    len(mesh.GetPointsAttr().Get(t)),
                )
                if not ok:
                    errors.append(f"{prim.GetPath()}: {why}")
                sizes = {
                    "constant": 1,
                    "uniform": len(mesh.GetFaceVertexCountsAttr().Get(t)),
                    "vertex": len(mesh.GetPointsAttr().Get(t)),
                    "varying": len(mesh.GetPointsAttr().Get(t)),
                    "faceVarying": len(mesh.GetFaceVertexIndicesAttr().Get(t)),
                }
                for pv in UsdGeom.PrimvarsAPI(prim).GetAuthoredPrimvars():
                    size = len(pv.Get(t)) // pv.GetElementSize()
                    if size != sizes[pv.GetInterpolation()]:
                        errors.append(
                            f"{prim.GetPath()}: primvar {pv.GetName()} has {size} values, "
                            f"not the {sizes[pv.GetInterpolation()]} of {pv.GetInterpolation()}"
                        )
        if prim.IsA(UsdGeom.Boundable) and not UsdGeom.Boundable(prim).GetExtentAttr().HasAuthoredValue():
            errors.append(f"{prim.GetPath()}: no extent")
    return errors


def test_hand_checks_catch_a_broken_stage():
    stage = Usd.Stage.CreateInMemory()
    mesh = UsdGeom.Mesh.Define(stage, "/M")
    mesh.CreatePointsAttr([(0, 0, 0), (1, 0, 0), (0, 1, 0)])
    mesh.CreateFaceVertexCountsAttr([3])
    mesh.CreateFaceVertexIndicesAttr([0, 1, 7])
    UsdGeom.PrimvarsAPI(mesh).CreatePrimvar("feather_id", Sdf.ValueTypeNames.IntArray, "uniform").Set([1, 2])
    found = hand_checks(stage)
    assert any("defaultPrim" in e for e in found) and any("upAxis" in e for e in found)
    assert any("/M" in e and "index" in e.lower() for e in found), found
    assert any("feather_id has 2 values" in e for e in found) and any("no extent" in e for e in found)
    assert validation_errors(stage)  # the real validators refuse it too


def models_and_purposes(stage: Usd.Stage) -> tuple[dict[str, str], dict[str, str]]:
    """The stage's model hierarchy and purposes: ``{path: kind}`` of every prim with a kind, after checking
    that each is a model (so the hierarchy is valid: its ancestors are groups, no component holds it),
    and ``{path: computed purpose}`` of every imageable prim below /Shot."""
    kinds, purposes = {}, {}
    for prim in stage.Traverse():
        kind = Usd.ModelAPI(prim).GetKind()
        if kind:
            assert prim.IsModel(), f"{prim.GetPath()}: kind {kind} but not a model (a broken model hierarchy)"
            kinds[str(prim.GetPath())] = kind
        if prim.IsA(UsdGeom.Imageable) and prim.GetPath() != Sdf.Path("/Shot"):
            purposes[str(prim.GetPath())] = UsdGeom.Imageable(prim).ComputePurpose()
    return kinds, purposes


def check_models(stage: Usd.Stage, coats: list[str], guides: bool = True) -> None:
    """The frame layout's models and purposes: /Shot an assembly, the body and each coat a component
    beneath it (the coats in a group), nothing else a model; guides of purpose guide, all else default."""
    kinds, purposes = models_and_purposes(stage)
    assert kinds == {
        "/Shot": Kind.Tokens.assembly,
        "/Shot/Body": Kind.Tokens.component,
        "/Shot/Coats": Kind.Tokens.group,
        **{f"/Shot/Coats/{c}": Kind.Tokens.component for c in coats},
    }
    root = stage.GetPrimAtPath("/Shot")
    assert root.IsGroup() and stage.GetPrimAtPath("/Shot/Coats").IsGroup()
    assert all(stage.GetPrimAtPath(p).IsComponent() for p, k in kinds.items() if k == Kind.Tokens.component)
    curves = [f"/Shot/Guides/{c}" for c in coats] if guides else []
    for path in curves:
        assert UsdGeom.Imageable(stage.GetPrimAtPath(path)).GetPurposeAttr().Get() == UsdGeom.Tokens.guide
    assert {p for p, purpose in purposes.items() if purpose == UsdGeom.Tokens.guide} == set(curves)
    assert {p: purposes[p] for p in ["/Shot/Body", *(f"/Shot/Coats/{c}" for c in coats)]} == dict.fromkeys(
        ["/Shot/Body", *(f"/Shot/Coats/{c}" for c in coats)], UsdGeom.Tokens.default_
    )


# -- a frame file ------------------------------------------------------------------------------------------
def test_frame_file_is_binary_with_the_stage_metadata(written):
    assert written.read_bytes()[:8] == b"PXR-USDC"
    stage = open_stage(written)
    assert stage.GetTimeCodesPerSecond() == 30.0 and stage.GetFramesPerSecond() == 30.0
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.y
    assert UsdGeom.GetStageMetersPerUnit(stage) == pytest.approx(0.01)
    assert stage.GetStartTimeCode() == stage.GetEndTimeCode() == 3.0
    assert stage.GetDefaultPrim().GetPath() == Sdf.Path("/Shot")
    assert stage.GetRootLayer().customLayerData["farmcoat"]["frame"] == 3
    assert not [p for p in written.parent.iterdir() if p.name.startswith(".")]  # no temporaries left


def test_frame_file_passes_usdchecker_validation(written):
    stage = open_stage(written)
    assert validation_errors(stage) == []
    assert hand_checks(stage) == []


def test_guides_are_guides_and_the_models_a_valid_hierarchy(written):
    # Field lines of purpose default are drawn as hair by Hydra and Blender; a stage without kinds
    # has no models for an asset browser or a model-hierarchy validator.
    check_models(open_stage(written), ["body_feathers", "tail"])


def test_one_mesh_per_coat_with_ids_normals_and_uv(written, frame3):
    stage = open_stage(written)
    whole = frame3.coat()
    meshes = {
        p.GetCustomDataByKey("farmcoat:coat_name"): UsdGeom.Mesh(p)
        for p in stage.GetPrimAtPath("/Shot/Coats").GetChildren()
    }
    assert sorted(meshes) == ["body feathers", "tail"]
    assert stage.GetPrimAtPath("/Shot").GetAttribute("farmcoat:coatNames").Get() == ["body feathers", "tail"]
    t = Usd.TimeCode(3)
    for c, (name, grown) in enumerate(zip(whole.names, frame3.grown)):
        mesh = meshes[name]
        assert mesh.GetPrim().GetPath().name == ("body_feathers", "tail")[c]
        tpl = grown.spec.template
        M, J = grown.feathers.shape[:2]
        points = np.asarray(mesh.GetPointsAttr().Get(t))
        counts = np.asarray(mesh.GetFaceVertexCountsAttr().Get(t))
        indices = np.asarray(mesh.GetFaceVertexIndicesAttr().Get(t)).reshape(-1, 3)
        mine = whole.coat_id == c
        assert len(points) == M * J and len(counts) == mine.sum() == M * len(tpl.faces)
        assert (counts == 3).all()
        np.testing.assert_allclose(points, grown.feathers.reshape(-1, 3), atol=1e-6)
        np.testing.assert_array_equal(indices, grown.coat().faces)
        assert mesh.GetSubdivisionSchemeAttr().Get() == UsdGeom.Tokens.none
        assert mesh.GetDoubleSidedAttr().Get() is True
        primvars = UsdGeom.PrimvarsAPI(mesh)
        fid, cid = primvars.GetPrimvar("feather_id"), primvars.GetPrimvar("coat_id")
        for pv in (fid, cid):
            assert pv.HasAuthoredValue() and pv.GetInterpolation() == UsdGeom.Tokens.uniform
            assert pv.GetTypeName() == Sdf.ValueTypeNames.IntArray
        np.testing.assert_array_equal(fid.Get(t), whole.feather_id[mine])
        np.testing.assert_array_equal(cid.Get(t), np.full(mine.sum(), c))
        normals = np.asarray(mesh.GetNormalsAttr().Get(t))
        assert mesh.GetNormalsInterpolation() == UsdGeom.Tokens.vertex and normals.shape == points.shape
        np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-5)
        uv = primvars.GetPrimvar("uv")
        assert uv.GetInterpolation() == UsdGeom.Tokens.vertex
        assert uv.GetTypeName() == Sdf.ValueTypeNames.TexCoord2fArray
        np.testing.assert_allclose(np.asarray(uv.Get(t)), np.tile(tpl.uv, (M, 1)), atol=1e-6)
        lo, hi = np.asarray(mesh.GetExtentAttr().Get(t))
        np.testing.assert_allclose(lo, points.min(0), atol=1e-5)
        np.testing.assert_allclose(hi, points.max(0), atol=1e-5)


def test_feather_ids_are_the_coat_files(written, frame3):
    """The USD ids are those of the whole coat (the PLY and the EXR's feather-id pass)."""
    stage = open_stage(written)
    fids = [
        np.asarray(UsdGeom.PrimvarsAPI(p).GetPrimvar("feather_id").Get(3))
        for p in stage.GetPrimAtPath("/Shot/Coats").GetChildren()
    ]
    np.testing.assert_array_equal(np.concatenate(fids), frame3.coat().feather_id)


def test_the_body(written, body):
    stage = open_stage(written)
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/Shot/Body"))
    V, F = body
    np.testing.assert_allclose(np.asarray(mesh.GetPointsAttr().Get(3)), V, atol=1e-6)
    np.testing.assert_array_equal(np.asarray(mesh.GetFaceVertexIndicesAttr().Get(3)), np.asarray(F).reshape(-1))
    assert len(mesh.GetNormalsAttr().Get(3)) == len(V)


def test_field_lines_as_basis_curves(written, frame3):
    stage = open_stage(written)
    for grown, name in zip(frame3.grown, ("body_feathers", "tail")):
        curves = UsdGeom.BasisCurves(stage.GetPrimAtPath(f"/Shot/Guides/{name}"))
        assert curves, name
        counts = np.asarray(curves.GetCurveVertexCountsAttr().Get(3))
        assert len(counts) == len(grown.roots) and (counts == 20).all()
        points = np.asarray(curves.GetPointsAttr().Get(3))
        assert len(points) == counts.sum()
        np.testing.assert_allclose(points[::20], grown.surface.vertices[grown.roots], atol=1e-5)  # from the roots
        assert curves.GetTypeAttr().Get() == UsdGeom.Tokens.linear
        assert curves.GetWrapAttr().Get() == UsdGeom.Tokens.nonperiodic
        widths = curves.GetWidthsAttr().Get(3)
        assert curves.GetWidthsInterpolation() == UsdGeom.Tokens.vertex and len(widths) == len(points)
        assert curves.ComputeInterpolationForSize(len(widths), 3) in (UsdGeom.Tokens.vertex, UsdGeom.Tokens.varying)
        assert (np.asarray(widths) > 0).all()


# -- write_curves ----------------------------------------------------------------------------------------------
def _curves(stage, widths, curve_type="linear", basis="bspline", lengths=(4, 7, 5)):
    rng = np.random.default_rng(1)
    lines = [np.cumsum(rng.normal(size=(n, 3)), axis=0) for n in lengths]
    return lines, usd.write_curves(stage, "/C", lines, widths, curve_type=curve_type, basis=basis)


@pytest.mark.parametrize(
    ("curve_type", "basis", "size", "interpolation"),
    [
        ("linear", "bspline", 1, "constant"),
        ("linear", "bspline", 3, "uniform"),
        ("linear", "bspline", 16, "vertex"),
        ("cubic", "bspline", 16, "vertex"),
        ("cubic", "bspline", 10, "varying"),  # bspline non-periodic: n - 3 segments, n - 2 varying values
        ("cubic", "catmullRom", 10, "varying"),
    ],
)
def test_write_curves_chooses_the_widths_interpolation(curve_type, basis, size, interpolation):
    stage = Usd.Stage.CreateInMemory()
    lines, curves = _curves(stage, np.full(size, 0.01), curve_type, basis)
    assert list(curves.GetCurveVertexCountsAttr().Get()) == [4, 7, 5]
    assert curves.GetWidthsInterpolation() == interpolation
    assert curves.GetTypeAttr().Get() == curve_type and curves.GetBasisAttr().Get() == basis
    assert len(curves.GetWidthsAttr().Get()) == size
    if interpolation != "vertex":
        assert curves.ComputeInterpolationForSize(size, Usd.TimeCode.Default()) == interpolation
    extent = np.asarray(curves.GetExtentAttr().Get())
    points = np.concatenate(lines)
    assert (extent[0] <= points.min(0)).all() and (extent[1] >= points.max(0)).all()


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"widths": np.full(5, 0.01)}, "fit no interpolation"),
        ({"widths": [0.01], "curve_type": "ribbon"}, "unknown type"),
        ({"widths": [0.01], "curve_type": "cubic", "basis": "hermite"}, "unknown basis"),
        ({"widths": [-1.0]}, "not negative"),
        ({"widths": [float("nan")]}, "finite"),
        ({"widths": [0.01], "lines": [np.zeros((1, 3))]}, "at least 2"),
        ({"widths": [0.01], "lines": [np.zeros((3, 3))], "curve_type": "cubic"}, "at least 4"),
        ({"widths": [0.01], "lines": [np.zeros((5, 3))], "curve_type": "cubic", "basis": "bezier"}, "3k + 1"),
        ({"widths": [0.01], "lines": [np.zeros((4, 2))]}, "(n, 3)"),
        ({"widths": [0.01], "lines": [np.full((4, 3), np.inf)]}, "NaN or infinite"),
    ],
)
def test_write_curves_refuses_bad_curves(kwargs, message):
    stage = Usd.Stage.CreateInMemory()
    lines = kwargs.pop("lines", [np.zeros((4, 3)), np.ones((7, 3))])
    with pytest.raises(FarmcoatError, match=message.replace("(", r"\(").replace(")", r"\)").replace("+", r"\+")) as e:
        usd.write_curves(stage, "/C", lines, **kwargs)
    assert "\n" not in str(e.value)


# -- exports, paths and other bad input -------------------------------------------------------------------
def test_exports_choose_what_is_written(frame3, tmp_path):
    path = usd.write_frame_usd(tmp_path / "c.0003.usd", frame3, exports="coats")
    stage = open_stage(path)
    assert stage.GetPrimAtPath("/Shot/Coats") and not stage.GetPrimAtPath("/Shot/Body")
    assert not stage.GetPrimAtPath("/Shot/Guides")
    stage = open_stage(usd.write_frame_usd(tmp_path / "b.0003.usd", frame3, exports=["body", "curves"]))
    assert not stage.GetPrimAtPath("/Shot/Coats") and stage.GetPrimAtPath("/Shot/Body")
    assert usd.check_exports(None) == usd.DEFAULT_EXPORTS == tuple(e for e in usd.EXPORTS if e != "barbs")
    assert usd.check_exports("coats, body,coats") == ("coats", "body")


@pytest.mark.parametrize("names", ["coats,alembic", ["coats", "cryptomatte"], "", [3]])
def test_unknown_exports_are_one_line(frame3, tmp_path, names):
    with pytest.raises(FarmcoatError, match="export") as e:
        usd.write_frame_usd(tmp_path / "x.usd", frame3, exports=names)
    assert "\n" not in str(e.value)
    assert not list(tmp_path.iterdir())


def test_paths_outside_the_output_directory_are_refused(frame3, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    with pytest.raises(FarmcoatError, match="outside the output directory"):
        usd.write_frame_usd(out / ".." / "escape.usd", frame3, root=out)
    (out / "link").symlink_to(tmp_path)
    with pytest.raises(FarmcoatError, match="outside the output directory"):
        usd.write_frame_usd(out / "link" / "escape.usd", frame3, root=out)
    with pytest.raises(FarmcoatError, match="outside the output directory"):
        usd.write_frame_usd("/tmp/escape.usd", frame3, root=out)
    assert usd.write_frame_usd("inside.usda", frame3, root=out, exports="body") == out / "inside.usda"
    assert (out / "inside.usda").read_text().startswith("#usda")
    assert not (tmp_path / "escape.usd").exists()


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"path": "coat.ply"}, r"\.usd, \.usdc or \.usda"),
        ({"fps": 0}, "fps"),
        ({"fps": float("nan")}, "fps"),
        ({"meters_per_unit": -1}, "meters per unit"),
        ({"up_axis": "X"}, "up axis"),
        ({"coats": "not a coat"}, "expected a Coat or FrameCoats"),
    ],
)
def test_bad_frame_arguments_are_one_line(frame3, tmp_path, kwargs, message):
    args = {"path": "f.usd", "coats": frame3, **kwargs}
    path = tmp_path / args.pop("path")
    with pytest.raises(FarmcoatError, match=message) as e:
        usd.write_frame_usd(path, args.pop("coats"), **args)
    assert "\n" not in str(e.value) and not path.exists()


def test_a_failed_write_leaves_nothing(frame3, tmp_path, monkeypatch):
    target = tmp_path / "f.0003.usd"
    target.write_bytes(b"previous")

    def boom(*_a, **_k):
        raise RuntimeError("killed mid-write")

    monkeypatch.setattr(Sdf.Layer, "Export", boom)
    with pytest.raises(RuntimeError):
        usd.write_frame_usd(target, frame3)
    assert target.read_bytes() == b"previous"
    assert [p.name for p in tmp_path.iterdir()] == ["f.0003.usd"]


def test_a_plain_coat_has_no_uv_and_a_template_uv_of_corners_is_face_varying(frame3, tmp_path):
    plain = frame3.coat()
    stage = open_stage(usd.write_frame_usd(tmp_path / "p.usd", plain, frame=1, exports="coats"))
    for prim in stage.GetPrimAtPath("/Shot/Coats").GetChildren():
        pvs = UsdGeom.PrimvarsAPI(prim)
        assert not pvs.HasPrimvar("uv") and pvs.GetPrimvar("feather_id").HasAuthoredValue()
    grown = frame3.grown[1]
    tpl = grown.spec.template
    corners = tpl.uv[tpl.faces]  # (T, 3, 2): one uv per triangle corner
    original = tpl.uv
    try:
        tpl.uv = corners
        one = FrameCoats(2, frame3.vertices, frame3.faces, [grown])
        stage = open_stage(usd.write_frame_usd(tmp_path / "fv.usd", one, exports="coats"))
        uv = UsdGeom.PrimvarsAPI(stage.GetPrimAtPath("/Shot/Coats/tail")).GetPrimvar("uv")
        assert uv.GetInterpolation() == UsdGeom.Tokens.faceVarying
        assert len(uv.Get(2)) == 3 * len(grown.coat().faces)
        assert validation_errors(stage) == []
        tpl.uv = np.zeros((2, 2))
        with pytest.raises(FarmcoatError, match="uv must be"):
            usd.write_frame_usd(tmp_path / "bad.usd", FrameCoats(2, frame3.vertices, frame3.faces, [grown]))
    finally:
        tpl.uv = original


def test_a_missing_usd_core_names_the_extra(monkeypatch, frame3, tmp_path):
    import sys

    monkeypatch.setitem(sys.modules, "pxr", None)
    usd._pxr.cache_clear()
    try:
        with pytest.raises(fc.FarmcoatError, match=r"farmcoat\[usd\]"):
            usd.write_frame_usd(tmp_path / "x.usd", frame3)
    finally:
        monkeypatch.undo()
        usd._pxr.cache_clear()


# -- the shot: assemble ------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def run(body, tmp_path_factory):
    """A run directory with frames 1-4: frame 3 culls the tail to fewer feathers, frame 4 has no tail."""
    root = tmp_path_factory.mktemp("run") / "out"
    rundir = RunDir(root)
    frames = {
        1: frame_coats(body, 1),
        2: frame_coats(body, 2, offset=(0.1, 0, 0)),
        3: frame_coats(body, 3, counts=(40, 12), offset=(0.2, 0, 0)),
        4: frame_coats(body, 4, counts=(40, 0), offset=(0.3, 0, 0)),
    }
    for f, coats in frames.items():
        usd.write_frame_usd(usd.frame_usd_path(rundir, "shot", f), coats, fps=25.0, root=root)
    return root, frames


def test_assemble_merges_the_frames_into_time_samples(run):
    root, frames = run
    out = usd.assemble(root, "shot.usd")
    assert out == root / "shot.usd" and out.read_bytes()[:8] == b"PXR-USDC"
    stage = open_stage(out)
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (1.0, 4.0)
    assert stage.GetTimeCodesPerSecond() == 25.0 and UsdGeom.GetStageUpAxis(stage) == "Y"
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    assert stage.GetDefaultPrim().GetPath() == Sdf.Path("/Shot")
    assert stage.GetRootLayer().customLayerData["farmcoat"]["frames"] == [1, 2, 3, 4]
    body = UsdGeom.Mesh(stage.GetPrimAtPath("/Shot/Body"))
    assert body.GetPointsAttr().GetTimeSamples() == [1.0, 2.0, 3.0, 4.0]
    for f, coats in frames.items():
        np.testing.assert_allclose(np.asarray(body.GetPointsAttr().Get(f)), coats.vertices, atol=1e-6)
    feathers = UsdGeom.Mesh(stage.GetPrimAtPath("/Shot/Coats/body_feathers"))
    fid = UsdGeom.PrimvarsAPI(feathers).GetPrimvar("feather_id")
    assert fid.GetInterpolation() == UsdGeom.Tokens.uniform
    assert fid.GetAttr().GetTimeSamples() == [1.0, 2.0, 3.0, 4.0]
    assert feathers.GetNormalsAttr().GetTimeSamples() == [1.0, 2.0, 3.0, 4.0]
    assert UsdGeom.PrimvarsAPI(feathers).GetPrimvar("uv").GetAttr().GetTimeSamples() == [1.0, 2.0, 3.0, 4.0]
    # the tail changes topology at frame 3 (fewer feathers) and is missing at frame 4
    tail = UsdGeom.Mesh(stage.GetPrimAtPath("/Shot/Coats/tail"))
    counts = {f: len(tail.GetFaceVertexCountsAttr().Get(f)) for f in (1, 2, 3)}
    tpl_faces = len(frames[1].grown[1].spec.template.faces)
    assert counts == {1: 25 * tpl_faces, 2: 25 * tpl_faces, 3: 12 * tpl_faces}
    vis = tail.GetVisibilityAttr()
    assert [vis.Get(f) for f in (1, 2, 3, 4)] == ["inherited"] * 3 + ["invisible"]
    assert feathers.GetVisibilityAttr().GetTimeSamples() == []  # present at every frame
    guides = UsdGeom.BasisCurves(stage.GetPrimAtPath("/Shot/Guides/body_feathers"))
    assert guides.GetCurveVertexCountsAttr().GetTimeSamples() == [1.0, 2.0, 3.0, 4.0]
    assert guides.GetWidthsInterpolation() == UsdGeom.Tokens.vertex
    assert validation_errors(stage) == [] and hand_checks(stage) == []
    check_models(stage, ["body_feathers", "tail"])  # the merge keeps the kinds and purposes


def test_assemble_uses_the_manifests_records_and_a_frame_subset(run, tmp_path):
    root, _ = run
    rundir = RunDir(root)
    manifest = {
        "job": "shot",
        "frames": {
            str(f): {"status": "done", "outputs": {"usd": rundir.relative(usd.frame_usd_path(rundir, "shot", f))}}
            for f in (2, 3)
        },
    }
    (root / rundir.manifest_path.name).write_text(json.dumps(manifest))
    try:
        assert list(usd.frame_files(root)) == [2, 3]
        stage = open_stage(usd.assemble(root, root / "part.usda"))
        assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (2.0, 3.0)
        stage = open_stage(usd.assemble(root, "one.usd", frames=[3]))
        assert UsdGeom.Mesh(stage.GetPrimAtPath("/Shot/Body")).GetPointsAttr().GetTimeSamples() == [3.0]
        with pytest.raises(FarmcoatError, match="no USD file for frame 1"):
            usd.assemble(root, "x.usd", frames=[1, 3])
    finally:
        rundir.manifest_path.unlink()


def test_assemble_refuses_bad_input(run, tmp_path):
    root, _ = run
    empty = tmp_path / "empty"
    empty.mkdir()
    cases = [
        ((empty, "shot.usd"), "no USD frames"),
        ((tmp_path / "missing", "shot.usd"), "not a directory"),
        ((root, "../shot.usd"), "outside the output directory"),
        ((root, tmp_path / "shot.usd"), "outside the output directory"),
        ((root, "shot.abc"), r"\.usd, \.usdc or \.usda"),
    ]
    for args, message in cases:
        with pytest.raises(FarmcoatError, match=message) as e:
            usd.assemble(*args)
        assert "\n" not in str(e.value)
    assert not (tmp_path / "shot.usd").exists()


def test_assemble_needs_a_name_when_jobs_share_the_folder(run, tmp_path, body):
    root, frames = run
    other = usd.frame_usd_path(RunDir(root), "other", 1)
    usd.write_frame_usd(other, frames[1], fps=25.0)
    try:
        with pytest.raises(FarmcoatError, match="several jobs"):
            usd.assemble(root, "x.usd")
        assert list(usd.frame_files(root, "other")) == [1]
        assert list(usd.frame_files(root, "shot")) == [1, 2, 3, 4]
    finally:
        other.unlink()


def test_assemble_refuses_a_broken_frame_file(tmp_path):
    out = tmp_path / "broken"
    path = usd.frame_usd_path(RunDir(out), "b", 1)
    path.parent.mkdir(parents=True)
    path.write_bytes(b"PXR-USDC" + b"\0" * 40)
    with pytest.raises(FarmcoatError, match="not a readable USD file") as e:
        usd.assemble(out, "b.usd")
    assert "\n" not in str(e.value)


def test_assemble_reads_a_rewritten_frame_afresh(run, tmp_path, body):
    root, frames = run
    out = tmp_path / "again"
    path = usd.frame_usd_path(RunDir(out), "a", 1)
    usd.write_frame_usd(path, frames[1], fps=25.0)
    usd.assemble(out, "a.usd")
    usd.write_frame_usd(path, frames[2], frame=1, fps=25.0)  # frame 1 rendered again, moved
    stage = open_stage(usd.assemble(out, "b.usd"))
    np.testing.assert_allclose(
        UsdGeom.Mesh(stage.GetPrimAtPath("/Shot/Body")).GetPointsAttr().Get(1), frames[2].vertices, atol=1e-6
    )


def test_assemble_refuses_frames_that_disagree(run, tmp_path):
    root, frames = run
    out = tmp_path / "mixed"
    rundir = RunDir(out)
    usd.write_frame_usd(usd.frame_usd_path(rundir, "m", 1), frames[1], fps=24.0)
    usd.write_frame_usd(usd.frame_usd_path(rundir, "m", 2), frames[2], fps=25.0)
    with pytest.raises(FarmcoatError, match="differ from the first frame"):
        usd.assemble(out, "m.usd")
    assert not (out / "m.usd").exists()


def test_a_frame_of_a_real_job(tmp_path):
    """frame_coat of a job file, as the runner computes it, written and read back."""
    from farmcoat.job import load_job
    from farmcoat.pipeline import Shot, frame_coat

    from .farm.helpers import make_job

    job = load_job(make_job(tmp_path, frames="1-2"))
    shot = Shot(job, frames=[2])
    coats = frame_coat(shot, 2)
    rundir = RunDir(job.output)
    path = usd.write_frame_usd(usd.frame_usd_path(rundir, job.name, 2), coats, fps=job.fps, root=rundir.root)
    stage = open_stage(path)
    assert stage.GetTimeCodesPerSecond() == job.fps
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/Shot/Coats/contour"))
    assert len(mesh.GetFaceVertexCountsAttr().Get(2)) == len(coats.coat().faces)
    assert validation_errors(stage) == []
    check_models(stage, ["contour"])
    assert os.path.commonpath([path, job.output]) == str(job.output)


# -- through a run ------------------------------------------------------------------------------------------
def test_run_with_usd_writes_a_stage_per_frame_and_assemble_merges_them(tmp_path):
    from click.testing import CliRunner

    from farmcoat.cli import main
    from farmcoat.job import job_hash, load_job

    from .test_cli import GOOD_JOB

    job = tmp_path / "job.yaml"
    job.write_text(GOOD_JOB)
    result = CliRunner().invoke(main, ["run", str(job), "--frames", "1-2", "--usd", "coats,body"])
    assert result.exit_code == 0, result.output
    manifest = RunDir(tmp_path / "out").read_manifest(required=True)
    assert [manifest["frames"][f]["outputs"]["usd"] for f in ("1", "2")] == ["usd/shot.0001.usd", "usd/shot.0002.usd"]
    stage = Usd.Stage.Open(str(tmp_path / "out" / "usd" / "shot.0001.usd"))
    assert stage.GetPrimAtPath("/Shot/Coats/contour") and stage.GetPrimAtPath("/Shot/Body")
    assert not stage.GetPrimAtPath("/Shot/Guides")  # curves were not asked for
    merged = CliRunner().invoke(main, ["assemble", str(tmp_path / "out"), "--usd", "shot.usd"])
    assert merged.exit_code == 0, merged.output
    shot = Usd.Stage.Open(str(tmp_path / "out" / "shot.usd"))
    points = UsdGeom.Mesh(shot.GetPrimAtPath("/Shot/Coats/contour")).GetPointsAttr()
    assert points.GetTimeSamples() == [1.0, 2.0]
    check_models(shot, ["contour"], guides=False)
    assert validation_errors(shot) == []
    # The job file's own sections: a job without export: keeps its hash; --usd is part of it.
    assert job_hash(load_job(job)) == job_hash(load_job(job, {"export": None}))
    assert job_hash(load_job(job)) != job_hash(load_job(job, {"export.usd": ["coats"]}))
    bad = CliRunner().invoke(main, ["run", str(job), "--usd", "coats,fur"])
    assert bad.exit_code == 2 and "--usd: unknown export 'fur'" in bad.output
