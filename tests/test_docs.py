"""The documentation: the job schema describes every field, the commands the README and docs/ name
exist, the README's links resolve, and the job reference of the site lists every field.

The site itself is built by ``mkdocs build --strict`` in scripts/test.sh (a broken link or a page
missing from it fails there).
"""

from __future__ import annotations

import importlib.util
import re
import typing
from pathlib import Path

import pytest
from click.testing import CliRunner
from pydantic import BaseModel

from farmcoat.cli import main
from farmcoat.job.schema import Job

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
PAGES = sorted((ROOT / "docs").rglob("*.md"))


def reachable_models(model: type[BaseModel]) -> list[type[BaseModel]]:
    """``model`` and every pydantic model its fields' annotations name, however deep."""
    found: list[type[BaseModel]] = []

    def visit(annotation) -> None:
        if isinstance(annotation, type) and issubclass(annotation, BaseModel):
            if annotation not in found:
                found.append(annotation)
                for info in annotation.model_fields.values():
                    visit(info.annotation)
                    for item in info.metadata:  # Annotated[...] metadata pydantic set aside
                        visit(item)
        for arg in typing.get_args(annotation):
            visit(arg)

    visit(model)
    return found


def test_every_job_model_is_reached():
    """The walk below reaches the models behind unions, tracks, lists and mappings."""
    names = {m.__name__ for m in reachable_models(Job)}
    expected = {"BodySpec", "RootsSpec", "RegionSpec", "FieldSpec", "KeySpec", "KeyFrameSpec", "Track"}
    expected |= {"VectorTrack", "ScalarKey", "VectorKey", "AreaLightSpec", "LodSpec", "ColourRegionSpec"}
    assert expected <= names


@pytest.mark.parametrize("model", reachable_models(Job), ids=lambda m: m.__name__)
def test_every_job_field_has_a_description(model):
    """Editors show a field's description as it is typed, and the site's job reference is made of them."""
    missing = [name for name, info in model.model_fields.items() if not (info.description or "").strip()]
    assert not missing, f"{model.__name__}: fields without a description: {', '.join(missing)}"


def _hooks():
    spec = importlib.util.spec_from_file_location("docs_hooks", ROOT / "docs" / "hooks.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_job_reference_lists_every_model_and_field(caplog):
    """The reference the site's hook writes has a section per model and a row per field, and
    names every type (an unnamed one is a warning, which fails the strict build)."""
    text = _hooks().job_reference()
    for model in reachable_models(Job):
        section = text.split(f"## {model.__name__} {{#{model.__name__.lower()}}}", 1)
        assert len(section) == 2, f"no section for {model.__name__}"
        rows = section[1].split("\n## ", 1)[0]
        for name in model.model_fields:
            assert f"| `{name}` |" in rows, f"{model.__name__}.{name} is not in the reference"
    assert not [r for r in caplog.records if r.levelname == "WARNING"]
    assert "| `fov` | number > 0, < 180, or a [track](#track) | `40` | degrees |" in text


def _code(markdown: str) -> list[str]:
    """The shell code of a Markdown text: its ```bash blocks (comments dropped), then its inline code spans."""
    blocks = re.findall(r"^```bash\n(.*?)^```", markdown, flags=re.MULTILINE | re.DOTALL)
    prose = re.sub(r"^```[^\n]*\n.*?^```", "", markdown, flags=re.MULTILINE | re.DOTALL)
    lines = [line.split(" #", 1)[0] for block in blocks for line in block.splitlines() if not line.startswith("#")]
    return lines + re.findall(r"`([^`\n]+)`", prose)


def named_commands() -> set[tuple[str, ...]]:
    """Every ``farmcoat COMMAND`` (and ``farmcoat GROUP COMMAND``) the README and docs/ show as code."""
    named = set()
    for path in [README, *PAGES]:
        for code in _code(path.read_text(encoding="utf-8")):
            for words in re.findall(r"(?:^|[\s/])farmcoat((?: [a-z][a-z-]*)+)", code):
                first, *rest = words.split()
                command = main.commands.get(first)
                sub = rest[0] if rest and hasattr(command, "commands") else None
                named.add((first, sub) if sub else (first,))
    return named


def test_the_docs_name_commands():
    """The scan below finds what the README's quick start shows, so the next test tests something."""
    quick_start = {("coat",), ("run",), ("submit",), ("worker",), ("bless",), ("check",)}
    assert quick_start | {("cache", "prune")} <= named_commands()


@pytest.mark.parametrize("words", sorted(named_commands()), ids=" ".join)
def test_every_command_the_docs_name_exists(words):
    """``farmcoat COMMAND --help`` exits 0 for every command the README and docs/ show."""
    result = CliRunner().invoke(main, [*words, "--help"])
    assert result.exit_code == 0, f"farmcoat {' '.join(words)}: {result.output}"


def _links(markdown: str) -> list[str]:
    prose = re.sub(r"^```[^\n]*\n.*?^```", "", markdown, flags=re.MULTILINE | re.DOTALL)
    return re.findall(r"!?\[[^\]]*\]\(([^)\s]+)\)", prose)


def _slug(heading: str) -> str:
    """A heading's anchor as GitHub and mkdocs write it."""
    text = re.sub(r"[`*]", "", heading.strip().lower())
    return re.sub(r"\s+", "-", re.sub(r"[^\w\s-]", "", text))


def test_every_relative_link_in_the_readme_resolves():
    """Files and folders exist; a ``#anchor`` is a heading of the file it points into."""
    links = [link for link in _links(README.read_text(encoding="utf-8")) if not re.match(r"[a-z]+:", link)]
    assert links, "the README links to nothing"
    for link in links:
        target, _, anchor = link.partition("#")
        path = (README.parent / target) if target else README
        assert path.exists(), f"README.md links to {link}, which does not exist"
        if anchor:
            headings = re.findall(r"^#+ (.+)$", path.read_text(encoding="utf-8"), flags=re.MULTILINE)
            assert anchor in {_slug(h) for h in headings}, f"README.md links to {link}: no such heading"


def test_the_readme_starts_with_the_two_commands():
    """CI and other tooling rely on the demo and test commands being the README's first."""
    first = _code(README.read_text(encoding="utf-8"))[:2]
    assert [line.split("#")[0].strip() for line in first] == ["bash scripts/demo.sh", "bash scripts/test.sh"]
