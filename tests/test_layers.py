"""The house drawn from the imports: no import loop, and no arrow from a lower layer to a higher one.

Layers, lowest first: base (errors, files) <- math (normals, orientation, field, feathers, coats,
camera, quality) <- io (animation, frame ranges, the run directory) <- job (the schema) <- frame
(one frame as a pure function) <- render and check <- launchers (runner, local pool, farm) <- cli.
Every import counts, those inside functions too (a lazy import is still an arrow).
"""

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "farmcoat"

LAYERS = [
    ("base", ["errors", "_version", "_extras", "threads", "buffers", "fileio", "diskcache"]),
    (
        "math",
        [
            "geometry",
            "orient",
            "field",
            "_kernels",
            "feather",
            "templates",
            "coat",
            "guides",
            "keys",
            "camera",
            "measure",
            "_measure_kernels",
            "levels",
            "_levels_kernels",
            "barbs",
            "lod",
        ],
    ),
    ("io", ["animation", "frameranges", "rundir"]),
    ("job", ["job"]),
    ("frame", ["pipeline", "shotplan", "quality", "budget"]),
    ("render", ["render", "check", "results", "report", "usd"]),
    ("launchers", ["runner", "local", "farm", "testing"]),
    ("cli", ["cli"]),
]
RANK = {name: rank for rank, (_, names) in enumerate(LAYERS) for name in names}


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _type_checking_only(node: ast.AST, parents: dict) -> bool:
    while node in parents:
        node = parents[node]
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            return True
    return False


def _is_module(name: str) -> bool:
    path = PACKAGE.parent / name.replace(".", "/")
    return path.with_suffix(".py").is_file() or (path / "__init__.py").is_file()


def imports_of(path: Path) -> set[str]:
    """The farmcoat modules ``path`` imports (resolving relative imports; TYPE_CHECKING blocks left out)."""
    tree = ast.parse(path.read_text())
    parents = {child: node for node in ast.walk(tree) for child in ast.iter_child_nodes(node)}
    here = module_name(path).split(".")
    package = here if path.name == "__init__.py" else here[:-1]
    found = set()
    for node in ast.walk(tree):
        if _type_checking_only(node, parents):
            continue
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.startswith("farmcoat")}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if not target.startswith("farmcoat"):
                continue
            found.add(target)
            # "from . import x" / "from .render import mitsuba" name submodules
            found |= {f"{target}.{a.name}" for a in node.names if _is_module(f"{target}.{a.name}")}
    return found


def graph() -> dict[str, set[str]]:
    modules = {module_name(p): p for p in PACKAGE.rglob("*.py")}
    return {name: {m for m in imports_of(path) if m in modules and m != name} for name, path in modules.items()}


def layer(module: str) -> int | None:
    parts = module.split(".")
    return RANK.get(parts[1]) if len(parts) > 1 else None


def test_every_module_has_a_layer():
    missing = sorted(m for m in graph() if m != "farmcoat" and layer(m) is None)
    assert not missing, f"modules with no layer in tests/test_layers.py: {missing}"


def test_no_arrow_points_up():
    up = [
        f"{a} ({LAYERS[layer(a)][0]}) imports {b} ({LAYERS[layer(b)][0]})"
        for a, targets in sorted(graph().items())
        if layer(a) is not None
        for b in sorted(targets)
        if layer(b) is not None and layer(b) > layer(a)
    ]
    assert not up, "\n".join(up)


def test_no_import_loop():
    edges = graph()
    # A package imports its own modules (its __init__ re-exports them): not a loop of concepts.
    edges = {a: {b for b in bs if not b.startswith(a + ".")} for a, bs in edges.items()}
    state: dict[str, int] = {}
    loops = []

    def visit(node, path):
        state[node] = 1
        for nxt in sorted(edges.get(node, ())):
            if state.get(nxt) == 1:
                loops.append(" -> ".join(path[path.index(nxt) :] + [nxt]))
            elif nxt not in state:
                visit(nxt, path + [nxt])
        state[node] = 2

    for start in sorted(edges):
        if start not in state:
            visit(start, [start])
    assert not loops, "\n".join(loops)


def _string_constants(path: Path) -> list[str]:
    """The string constants of a module's code, leaving out docstrings."""
    tree = ast.parse(path.read_text())
    docstrings = {id(n.value) for n in ast.walk(tree) if isinstance(n, ast.Expr) and isinstance(n.value, ast.Constant)}
    return [
        n.value
        for n in ast.walk(tree)
        if isinstance(n, ast.Constant) and isinstance(n.value, str) and id(n) not in docstrings
    ]


@pytest.mark.parametrize("name", ["manifest.json", ".manifest.lock", "frames/", "logs/", "coats/"])
def test_the_run_directory_is_spelled_out_in_one_module(name):
    """Only rundir.py knows the layout (a name in a message is fine: it starts a sentence, not a path)."""
    spelled = sorted(
        str(p.relative_to(PACKAGE))
        for p in PACKAGE.rglob("*.py")
        if p.name != "rundir.py" and any(c.startswith(name) for c in _string_constants(p))
    )
    assert not spelled, f"{name!r} is spelled out outside rundir.py: {spelled}"
