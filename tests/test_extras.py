"""Install extras: the coat library works without them, and each wing names its missing extra."""

import subprocess
import sys

import pytest

BLOCK = "import sys\nfor m in {modules!r}: sys.modules[m] = None\n"


def run_without(modules, code):
    """Run ``code`` in a fresh interpreter where ``modules`` cannot be imported."""
    return subprocess.run(
        [sys.executable, "-c", BLOCK.format(modules=modules) + code], capture_output=True, text=True, timeout=120
    )


EVERY_EXTRA = [
    "click",
    "yaml",
    "pydantic",
    "pygltflib",
    "mitsuba",
    "drjit",
    "OpenEXR",
    "flip_evaluator",
    "celery",
    "kombu",
    "sqlalchemy",
    "redis",
]


def test_the_coat_library_needs_no_extra():
    code = (
        "import numpy as np, farmcoat\n"
        "from farmcoat.coat import Surface\n"
        "V = np.array([[0,0,0],[1,0,0],[0,1,0],[0,0,1.]]); F = np.array([[0,2,1],[0,1,3],[0,3,2],[1,2,3]])\n"
        "N = farmcoat.vertex_normals(V, F)\n"
        "T, s = farmcoat.orientation_field(V, F, [0], [[1, 0, 0]])\n"
        "f = farmcoat.VectorField(V, N, T, 0.5, 1.0, 8, 8, 0.01)\n"
        "P = farmcoat.deform(f, farmcoat.Template.builtin('contour'), [0, 1], s)\n"
        "print(P.shape)\n"
    )
    out = run_without(EVERY_EXTRA, code)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "(2, 49, 3)"


@pytest.mark.parametrize(
    "code, missing, extra",
    [
        ("import farmcoat.farm", "celery", "farm"),
        ("import farmcoat.farm", "redis", "farm"),
        ("import farmcoat.render.exr", "OpenEXR", "render"),
        (
            "import numpy as np; from farmcoat.check import flip_error; "
            "flip_error(np.ones((4, 4, 3)), np.ones((4, 4, 3)))",
            "flip_evaluator",
            "render",
        ),
        ("import farmcoat.job", "pydantic", "jobs"),
        ("from farmcoat.usd import frame_stage; frame_stage(None)", "pxr", "usd"),
    ],
)
def test_a_wing_without_its_extra_says_which_extra(code, missing, extra):
    out = run_without([missing], code)
    assert out.returncode != 0
    last = out.stderr.strip().splitlines()[-1]
    assert f"{missing} is not installed" in last and f"farmcoat[{extra}]" in last


def test_the_command_line_without_click_is_one_line():
    out = run_without(["click"], "import sys; sys.argv = ['farmcoat', '--help']; from farmcoat.cli import main; main()")
    assert out.returncode == 1
    assert out.stderr.strip() == (
        "farmcoat: error: click is not installed: the command line needs it; "
        "install farmcoat[jobs] (pip install 'farmcoat[jobs]')"
    )
