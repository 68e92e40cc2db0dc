"""The documentation: its Python examples run, its links resolve, the README's Quick start."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
#: Pages whose ```python blocks are complete programs (run here, in page order).
RUNNABLE = ("getting-started.md", "tutorials/your-robot.md", "tutorials/your-plant.md",
            "tutorials/your-solver.md")


def python_blocks(page: Path) -> str:
    return "\n".join(re.findall(r"```python\n(.*?)```", page.read_text(), re.S))


@pytest.fixture
def registries():
    """The examples register a plant and a solver: undo it after each test."""
    from twip import plants, solvers

    saved = (dict(plants.PLANTS), dict(solvers.SOLVERS))
    yield
    for registry, before in zip((plants.PLANTS, solvers.SOLVERS), saved, strict=True):
        registry.clear()
        registry.update(before)


@pytest.mark.parametrize("page", RUNNABLE)
def test_examples_run(page, capsys, registries):
    """Each page's Python examples run as written, and no example robot falls."""
    code = python_blocks(DOCS / page)
    assert code
    exec(compile(code, page, "exec"), {"__name__": "__docs__"})
    out = capsys.readouterr().out
    assert out and "fell: True" not in out


def _links(page: Path) -> list[str]:
    return [link for link in re.findall(r"\]\(([^)#\s]+)", page.read_text())
            if "://" not in link]


def test_readme_and_pages_link_to_existing_files():
    pages = [ROOT / "README.md", *DOCS.rglob("*.md")]
    for page in pages:
        for link in _links(page):
            assert (page.parent / link).exists(), f"{page.relative_to(ROOT)} links to {link}"


def test_readme_links_the_site_pages():
    linked = {(ROOT / link).resolve() for link in _links(ROOT / "README.md")}
    for page in ("getting-started.md", "conventions.md", "cli.md", "outputs.md",
                 "tutorials/station-keeping.md", "tutorials/velocity-tracking.md",
                 "tutorials/path-following.md", "tutorials/your-robot.md",
                 "tutorials/your-plant.md", "tutorials/your-solver.md"):
        assert (DOCS / page).resolve() in linked, page


def test_quick_start_is_two_commands_in_one_block():
    readme = (ROOT / "README.md").read_text()
    section = readme.split("## Quick start", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"```bash\n(.*?)```", section, re.S)
    assert len(blocks) == 1
    lines = blocks[0].strip().splitlines()
    assert lines == ['pip install -e ".[test]" && twip run station-keeping', "pytest -q"]


def test_every_nav_page_exists():
    nav = re.findall(r":\s*([\w/.-]+\.md)\s*$", (ROOT / "mkdocs.yml").read_text(), re.M)
    assert len(nav) >= 10
    for page in nav:
        assert (DOCS / page).is_file(), page
