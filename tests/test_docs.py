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


# --- the API reference -----------------------------------------------------------------

API = DOCS / "api"
#: A directive of mkdocstrings: ``::: twip.module`` and its indented options block.
DIRECTIVE = re.compile(r"^::: *(?P<path>[\w.]+)[ \t]*\n(?P<options>(?:[ \t]+.*\n?)*)", re.M)


def public_modules() -> list[str]:
    """Every public module of the package (no part of its name starts with ``_``)."""
    src = ROOT / "src"
    names = []
    for path in sorted((src / "twip").rglob("*.py")):
        parts = list(path.relative_to(src).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        if not any(part.startswith("_") for part in parts):
            names.append(".".join(parts))
    return names


def api_directives() -> dict[str, str]:
    """The objects the API pages render, each with its options block."""
    found: dict[str, str] = {}
    for page in sorted(API.glob("*.md")):
        for match in DIRECTIVE.finditer(page.read_text()):
            found[match["path"]] = match["options"]
    return found


def test_public_modules_are_walked():
    modules = public_modules()
    assert {"twip", "twip.model", "twip.mpc.controller"} <= set(modules)
    assert not [name for name in modules if "._" in name]


def test_every_public_module_has_an_api_page():
    """A new public module without a ``::: twip.x`` on a page under docs/api/ fails here.

    A package rendered with ``show_submodules: true`` covers its submodules (the command
    line package, whatever modules it is split into).
    """
    directives = api_directives()
    with_submodules = [path for path, options in directives.items()
                       if re.search(r"show_submodules:\s*true", options)]
    missing = [
        name for name in public_modules()
        if name not in directives
        and not any(name.startswith(package + ".") for package in with_submodules)
    ]
    assert not missing, f"public modules without an API page: {missing}"


def test_api_pages_are_in_the_navigation():
    nav = (ROOT / "mkdocs.yml").read_text()
    for page in API.glob("*.md"):
        assert f"api/{page.name}" in nav, f"{page.name} is not in mkdocs.yml's nav"


# --- docstrings render as Markdown -----------------------------------------------------

#: reST markup that mkdocstrings prints literally: Sphinx roles, ``.. math::`` and
#: ``.. code-block::`` directives, an ``Example:`` admonition of ``>>>`` lines.
REST = re.compile(
    r":(?:py:)?(?:class|func|meth|attr|mod|data|obj|exc|const|math|ref):`"
    r"|^[ \t]*\.\. (?:math|code-block|code|sourcecode)::"
    r"|^[ \t]*Example:[ \t]*\n(?:[ \t]*\n)*[ \t]*>>>",
    re.M,
)


SOURCES = sorted((ROOT / "src" / "twip").rglob("*.py"))


@pytest.mark.parametrize("path", SOURCES, ids=[str(p.relative_to(ROOT)) for p in SOURCES])
def test_docstrings_have_no_rest_markup(path):
    """Cross-references are ``[`X`][twip.module.X]``, math ``$x$``, examples ``Examples:``."""
    text = path.read_text()
    found = [f"line {text.count(chr(10), 0, match.start()) + 1}: {match.group(0)!r}"
             for match in REST.finditer(text)]
    assert not found, f"{path.relative_to(ROOT)}: {found}"


def test_raw_study_data_is_kept_out_of_the_site():
    """Every data file under docs/ (JSON lines, CSV) matches mkdocs.yml's ``exclude_docs``."""
    pathspec = pytest.importorskip("pathspec")
    yaml = pytest.importorskip("yaml")

    class Loader(yaml.SafeLoader):
        pass

    Loader.add_multi_constructor("tag:yaml.org,2002:python/", lambda *args: None)
    config = yaml.load((ROOT / "mkdocs.yml").read_text(), Loader=Loader)
    spec = pathspec.GitIgnoreSpec.from_lines(config["exclude_docs"].splitlines())  # as mkdocs
    data = [path.relative_to(DOCS).as_posix() for path in DOCS.rglob("*")
            if path.suffix in (".jsonl", ".csv", ".npz", ".json")]
    if not data:
        pytest.skip("no data files under docs/")
    kept = [name for name in data if not spec.match_file(name)]
    assert not kept, f"data files that would be copied into the site: {kept}"


# --- generated pages -------------------------------------------------------------------

def test_cli_page_is_generated_from_the_parser():
    """docs/cli.md lists every command and option: run ``python docs/gen_cli.py`` if not."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("gen_cli", DOCS / "gen_cli.py")
    assert spec is not None and spec.loader is not None
    gen_cli = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(gen_cli)
    page = (DOCS / "cli.md").read_text()
    assert gen_cli.updated(page) == page, "docs/cli.md is stale: run python docs/gen_cli.py"
    from twip.cli import build_parser

    for action in build_parser()._actions:  # the check itself sees every command
        for name in getattr(action, "choices", None) or ():
            if isinstance(action.choices, dict):
                assert f"### twip {name}\n" in page


def test_getting_started_lists_every_extra():
    """Each optional-dependency group of pyproject.toml has a row in the extras table."""
    import tomllib

    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"][
        "optional-dependencies"]
    page = (DOCS / "getting-started.md").read_text()
    rows = set(re.findall(r"^\| `([\w-]+)` \|", page, re.M))
    assert extras and not set(extras) - rows, f"extras missing: {sorted(set(extras) - rows)}"
