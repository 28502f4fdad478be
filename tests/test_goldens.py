"""The project's own golden images (issue 5, section 4).

The example jobs in jobs/ are rendered small (160 x 120, 8 spp, 1 or 2 frames) and checked against
tests/goldens/NAME/. The tests below also show that the check fails on real changes to the demo (n1
off by 5%, 1% of the feathers dropped, the camera moved by one pixel) while the unchanged render
passes, and that ``visible_only`` renders a close-up as the full coat does.

tests/goldens/README.md explains how the goldens are regenerated (tests/goldens/regenerate.py, which
takes its settings from here) and how the tolerances were chosen from measured noise.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from farmcoat.camera import camera_basis, project
from farmcoat.check import GOLDEN_META, Thresholds, check_dirs
from farmcoat.job import load_job
from farmcoat.local import run_job
from farmcoat.pipeline import Shot, frame_coat
from farmcoat.render.frame import render_frame_coats
from farmcoat.render.scene import Camera
from farmcoat.rundir import RunDir
from farmcoat.testing import assert_frames_match, assert_job_matches

ROOT = Path(__file__).resolve().parents[1]
JOBS = ROOT / "jobs"
GOLDENS = Path(__file__).resolve().parent / "goldens"

#: Set on top of every example job for its goldens (``farmcoat run JOB --set KEY=VALUE``).
#: ``max_depth`` 3 keeps one indirect bounce: deeper paths among quills amplify float rounding
#: (AVX2 codegen on an AVX-512 machine moved 1.05% of their pixels by more than 0.02 at the jobs' 6,
#: 0.057% at 3).
#: The variant is pinned because CUDA or scalar give other pixels.
RENDER = {
    "render.width": 160,
    "render.height": 120,
    "render.spp": 8,
    "render.max_depth": 3,
    "render.variant": "llvm_ad_rgb",
    "render.png": False,
}

# Tolerances, from tests/goldens/README.md (160 x 120 = 19200 pixels per frame). Measured noise:
# exactly 0 between runs on one machine (same process, spawned processes, 1 or 2 threads, numba
# compiled for another CPU), and under knobs for another CPU's BLAS, numpy, libm and numba
# (tests/test_cross_cpu.py: the plans and coats are the same bit for bit, or within 1.2e-15 under
# libm without FMA, and so are the pixels). Dr.Jit's LLVM kernels, generated for the CPU it runs on,
# change a few isolated pixels. Measured 2026-12-22 on an AMD EPYC (llvmlite's host CPU znver1, AVX2,
# 8 lanes) against the goldens made there: Dr.Jit at 16 lanes (an AVX-512 machine's width) moved
# more than 0.04 0 pixels in every frame but the quills' (4); FLIP mean <= 2.0e-5 (broad feathers,
# scales), 1.2e-4 (fur, the bird), 6.4e-4 (quills); max difference 0.087. These frames against the
# goldens they replaced, made on an AVX-512 machine (the jobs whose coats did not change): 0 pixels
# but the quills' 6, FLIP <= 6.7e-4, max 0.103. Before, Dr.Jit's AVX2 codegen on that machine gave 4
# pixels (quills) and FLIP <= 7.8e-4. The smallest real change, 1% of the feathers dropped, moves at
# least 10 pixels by more than 0.04 (wingfold frame 48 on the earlier goldens; the demo 45 and 49 on
# these; fur 75, quills 98; with the other feathers' ids and so colours kept); n1 +5% at least 129
# pixels and FLIP 5.3e-3 (the demo's scale +5%: 2381 pixels); the camera moved by 1 pixel at least
# 1568 pixels.
#: Broad feathers and scales (demo, wingfold, scales, povray, bird): fail with 4 or more pixels over
#: 0.04 (0.02% of 19200 is 3.84; noise 0, 1% dropped >= 10) or a FLIP mean over 0.003 (noise <=
#: 2.3e-4, the visible_only close-ups 1.4e-3, n1 +5% >= 5.3e-3).
BROAD = Thresholds(fail=0.04, failpercent=0.02, hardfail=0.5, warn=0.02, warnpercent=0.02, flip=0.003)
#: Fur and quills (elephant, quills): light among many thin strands is noisier: fail with 20 or more
#: pixels over 0.04 (noise <= 6, 1% dropped >= 75) or FLIP over 0.003 (noise <= 7.8e-4, 1% dropped
#: >= 5.4e-3).
STRANDS = Thresholds(fail=0.04, failpercent=0.1, hardfail=0.5, warn=0.02, warnpercent=0.1, flip=0.003)

#: The jobs with goldens: frames and tolerance. Together they cover both renderers, every built-in
#: template (contour, flight, clump, scale, quill; the bird: the vaned family), skinned animation,
#: several coats, root regions and masks, and the vane shading (tips, bars, outline, barbs).
GOLDEN = {
    "demo": ("1,4", BROAD),
    "wingfold": ("1,48", BROAD),
    "elephant": ("60", STRANDS),
    "scales": ("1", BROAD),
    "quills": ("1", STRANDS),
    "povray": ("1", BROAD),
    "bird": ("1", BROAD),
}


def overrides(name: str, **more) -> dict:
    """The ``--set`` overrides of job ``name``'s goldens (and ``more`` on top)."""
    return {**RENDER, "frames": GOLDEN[name][0], **more}


def _run(name: str, out: Path, **more) -> Path:
    summary = run_job(JOBS / f"{name}.yaml", out_dir=out, overrides=overrides(name, **more), force=True, workers=2)
    assert not summary.failed, summary.describe()
    return out


def _frames(name: str) -> list[int]:
    return [int(f) for f in GOLDEN[name][0].split(",")]


@pytest.mark.parametrize("name", GOLDEN)
def test_golden_frames_match(name, tmp_path):
    golden = GOLDENS / name
    meta = json.loads((golden / GOLDEN_META).read_text())
    assert meta.get("overrides") == overrides(name), (
        f"{golden} was blessed with other settings: run tests/goldens/regenerate.py {name}"
    )
    out = _run(name, tmp_path / "out")
    report = assert_frames_match(out, golden, thresholds=GOLDEN[name][1])
    assert sorted(f.name for f in report.frames) == [f"{name}.{f:04d}.exr" for f in _frames(name)]


def test_assert_job_matches_renders_a_job_file_and_checks_it(tmp_path):
    # The same job as its golden's, written out as a job file with the overrides applied.
    job = load_job(JOBS / "scales.yaml", overrides("scales"))
    path = tmp_path / "scales.yaml"
    path.write_text(yaml.safe_dump(job.model_dump(mode="json")))
    report = assert_job_matches(path, GOLDENS / "scales", out_dir=tmp_path / "out", thresholds=BROAD)
    assert [f.verdict for f in report.frames] == ["pass"]
    assert (tmp_path / "out" / "check" / "report.html").is_file()


def _all_fail(report) -> str:
    """Assert every frame failed on its pixels (not on a missing file or a size); return the lines."""
    text = "\n".join(report.lines())
    assert len(report.frames) == len(_frames("demo")), text
    assert all(f.verdict == "fail" and f.measured for f in report.frames), text
    return text


def test_feathers_five_percent_larger_fail(tmp_path):
    # (The demo's coat is on deform: levels, where the field's n1 does not enter; its size does.)
    out = _run("demo", tmp_path / "out", **{"coats.0.scale": 1.05})
    report = check_dirs(out, GOLDENS / "demo", thresholds=BROAD)
    print(_all_fail(report))
    assert all(f.percent_fail > 10 * BROAD.failpercent for f in report.frames)


@pytest.fixture(scope="module")
def demo_coats():
    """The demo's golden job and its frames' coats, computed once for the in-process tests."""
    job = load_job(JOBS / "demo.yaml", overrides("demo"))
    shot = Shot(job)
    return job, [frame_coat(shot, f) for f in shot.frames]


def _render(job, coats_list, out: Path) -> Path:
    shot = Shot(job)
    for coats in coats_list:
        render_frame_coats(job, coats, shot.camera(coats.frame), RunDir(out).frame_paths(job.name, coats.frame))
    return out


def test_unchanged_render_in_process_passes(demo_coats, tmp_path):
    # The control for the two tests below, which render the same way.
    job, coats = demo_coats
    report = check_dirs(_render(job, coats, tmp_path / "same"), GOLDENS / "demo", thresholds=BROAD)
    assert report.passed and len(report.frames) == len(coats), report.lines()


def _drop_every_100th(grown):
    keep = np.arange(len(grown.roots)) % 100 != 99
    return dataclasses.replace(grown, roots=grown.roots[keep], feathers=grown.feathers[keep], ids=grown.ids[keep])


def test_one_percent_of_the_feathers_dropped_fails(demo_coats, tmp_path):
    job, coats = demo_coats
    dropped = [dataclasses.replace(c, grown=[_drop_every_100th(g) for g in c.grown]) for c in coats]
    for before, after in zip(coats, dropped):
        share = 1 - len(after.grown[0].roots) / len(before.grown[0].roots)
        assert 0.009 < share <= 0.01
    report = check_dirs(_render(job, dropped, tmp_path / "dropped"), GOLDENS / "demo", thresholds=BROAD)
    print(_all_fail(report))


def _one_pixel_right(job, frames) -> dict:
    """Overrides moving the camera's origin and target one pixel's width (at the target's
    distance) along the image's right axis, at each of ``frames``."""
    keys = {"origin": [], "target": []}
    for frame in frames:
        camera = Camera(**job.render.camera.at(frame))
        right = camera_basis(camera)[0]
        distance = np.linalg.norm(np.asarray(camera.target) - camera.origin)
        step = 2 * distance * math.tan(math.radians(camera.fov) / 2) / job.render.width
        for what, values in keys.items():
            values.append({"frame": frame, "value": (getattr(camera, what) + step * right).tolist()})
    return {f"render.camera.{what}": values for what, values in keys.items()}


def test_camera_moved_by_one_pixel_fails(demo_coats, tmp_path):
    job, coats = demo_coats
    moved = load_job(JOBS / "demo.yaml", overrides("demo", **_one_pixel_right(job, _frames("demo"))))
    for frame in _frames("demo"):
        # What the old camera saw at its centre, the moved one sees one pixel to the left.
        target = job.render.camera.at(frame)["target"]
        xy, _ = project(Camera(**moved.render.camera.at(frame)), job.render.width, job.render.height, [target])
        np.testing.assert_allclose(xy[0], [job.render.width / 2 - 1, job.render.height / 2], atol=1e-6)
    report = check_dirs(_render(moved, coats, tmp_path / "moved"), GOLDENS / "demo", thresholds=BROAD)
    print(_all_fail(report))


#: Close-up cameras for the visible_only check (issue 4, section 3): the demo's head, the wing's
#: trailing edge with its flight feathers.
CLOSE_UPS = {
    "demo": {
        "render.camera.origin": [1.2, 0.7, -1.6],
        "render.camera.target": [0.0, 0.4, -0.55],
        "render.camera.fov": 30,
    },
    "wingfold": {
        "render.camera.origin": [2.6, 1.5, -1.8],
        "render.camera.target": [2.5, 0.0, -0.4],
        "render.camera.fov": 35,
    },
}


@pytest.fixture(scope="module", params=CLOSE_UPS)
def close_up(request, tmp_path_factory):
    """A close-up of a golden job's first frame rendered with the full coat and with visible_only:
    ``(name, {visible: (output folder, the frame's manifest "feathers" record)})``."""
    name = request.param
    frame = _frames(name)[0]
    runs = {}
    for visible in (False, True):
        out = _run(
            name,
            tmp_path_factory.mktemp(f"{name}-visible-{visible}"),
            frames=str(frame),
            **CLOSE_UPS[name],
            **{"render.visible_only": visible},
        )
        runs[visible] = out, json.loads((out / "manifest.json").read_text())["frames"][str(frame)]["feathers"]
    return name, runs


def test_visible_only_close_up_generates_fewer_feathers(close_up):
    _, runs = close_up
    full, seen = runs[False][1], runs[True][1]
    assert seen.keys() == full.keys()
    for coat, counts in seen.items():
        assert full[coat]["generated"] == full[coat]["placed"] == counts["placed"]
        assert 0 < counts["generated"] < counts["placed"]
    generated, placed = (sum(c[k] for c in seen.values()) for k in ("generated", "placed"))
    # (deform: levels bounds a feather by its patch and its highest point, looser than the field's
    # s * h: the demo's close-up keeps 79 % of its feathers)
    assert generated < 0.8 * placed, seen


# Culling renumbers the feathers (GrownCoat.coat() gives the kept ones ids 0..M'-1), so each feather's
# seeded colour variation changes: 20% and 22% of these close-ups' pixels move by more than 0.04.
# With ids kept from the full placement they match (1 and 0 pixels, FLIP 1.4e-3 and 2.6e-4).
def test_visible_only_close_up_matches_the_full_coat(close_up):
    name, runs = close_up
    report = check_dirs(runs[True][0], runs[False][0] / "frames", thresholds=GOLDEN[name][1])
    assert report.passed, "\n".join(report.lines())


#: A close-up of Spot's flank, lit by the demo's sun from above and behind: feathers outside the view
#: on her back and shoulder shadow it. The frustum with ``visible_margin`` alone (the cull before issue
#: 12) generated 1534 of 2930 feathers and failed here (2.61% of the pixels over 0.04, FLIP 0.0206);
#: keeping the feathers that can shadow the view (farmcoat.camera.spheres_casting_into_frustum)
#: generates 1876 and passes (0 pixels over 0.04, FLIP 7e-4). With the demo on deform: levels
#: (2446 feathers, bounded more loosely) it generates 1829.
FLANK = {
    "render.camera.origin": [1.5, 0.0, 0.6],
    "render.camera.target": [0.36, -0.1, 0.45],
    "render.camera.fov": 30,
}


def test_visible_only_keeps_the_shadows_cast_into_a_close_up(tmp_path):
    runs = {}
    for visible in (False, True):
        job = load_job(JOBS / "demo.yaml", overrides("demo", frames="1", **FLANK, **{"render.visible_only": visible}))
        coats = frame_coat(Shot(job), 1)
        runs[visible] = _render(job, [coats], tmp_path / str(visible)), sum(len(g.roots) for g in coats.grown)
    assert runs[True][1] < 0.8 * runs[False][1], runs
    report = check_dirs(runs[True][0], runs[False][0] / "frames", thresholds=GOLDEN["demo"][1])
    assert report.passed, "\n".join(report.lines())
