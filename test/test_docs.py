"""The documentation keeps up with the code: docs/settings.md holds the table the settings
table makes, every relative link of the README and of docs/ leads to a file (and heading) that
is there, and the bundled params file of the reference robot writes out exactly the declared
defaults."""

import re
import subprocess
from pathlib import Path

import pytest

from cable_calibration.io.params_files import read_params_file
from cable_calibration.io.settings_table import DEFAULTS, SCHEMA, markdown_table

ROOT = Path(__file__).resolve().parents[1]
SETTINGS_PAGE = (ROOT / "docs" / "settings.md").read_text()
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")  # [text](target); a target has no spaces


def test_settings_page_table_is_the_generated_one():
    stale = "docs/settings.md's table is stale: paste python -m cable_calibration.io.settings_table --markdown"
    assert markdown_table() in SETTINGS_PAGE, stale


def test_settings_page_documents_every_setting():
    missing = [s.name for s in SCHEMA if f"| `{s.name}` |" not in SETTINGS_PAGE]
    assert not missing, f"settings missing from docs/settings.md's table: {missing}"


def _without_code_blocks(text: str) -> str:
    """Markdown without its fenced code blocks (a '# comment' there is no heading)."""
    return re.sub(r"^```.*?^```", "", text, flags=re.S | re.M)


def _links(page: Path) -> list[str]:
    """The page's relative link targets; brackets in code spans and blocks are not links."""
    prose = re.sub(r"`[^`]*`", "", _without_code_blocks(page.read_text()))  # a span may wrap lines
    return [t for t in LINK.findall(prose) if not re.match(r"[a-z][a-z0-9+.-]*:", t)]


def _anchors(page: Path) -> set[str]:
    """The anchors GitHub gives the page's headings: lower case, punctuation dropped, spaces
    to hyphens, a repeated heading numbered from -1."""
    anchors: set[str] = set()
    for heading in re.findall(r"^#+\s+(.+?)\s*$", _without_code_blocks(page.read_text()), flags=re.M):
        slug = re.sub(r"[^\w\- ]", "", heading.lower()).replace(" ", "-")
        anchor, n = slug, 0
        while anchor in anchors:
            n += 1
            anchor = f"{slug}-{n}"
        anchors.add(anchor)
    return anchors


def test_the_pages_are_found():
    names = {p.name for p in PAGES}
    assert {"README.md", "node.md", "model.md", "estimator.md", "settings.md", "benchmarks.md", "layout.md"} <= names


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_resolve(page):
    broken = []
    for target in _links(page):
        path, _, anchor = target.partition("#")
        dest = (page.parent / path).resolve() if path else page
        if not dest.exists():
            broken.append(f"{target}: no such file")
        elif anchor and dest.suffix == ".md" and anchor not in _anchors(dest):
            broken.append(f"{target}: no heading #{anchor} in {dest.relative_to(ROOT)}")
    assert not broken, f"broken links in {page.relative_to(ROOT)}: {broken}"


def test_every_docs_page_starts_with_its_purpose_and_links_back():
    for page in PAGES[1:]:
        lines = page.read_text().splitlines()
        assert lines[0].startswith("# ") and lines[1] == "", f"{page.name}: a title, then a blank line"
        assert "](../README.md)" in lines[2], f"{page.name}: its third line (the purpose) links back to the README"


@pytest.mark.parametrize("name", sorted(DEFAULTS))
def test_bundled_params_file_holds_the_defaults(name):
    flat = read_params_file(ROOT / "config" / "paper_robot.yaml")
    assert name in flat, f"config/paper_robot.yaml does not set {name}"
    value, default = flat[name], DEFAULTS[name]
    if isinstance(default, float):
        assert isinstance(value, float) and value == pytest.approx(default, rel=1e-9, abs=1e-12)
    elif isinstance(default, list) and default and isinstance(default[0], float):
        assert value == pytest.approx(default, rel=1e-9, abs=1e-12)
    else:
        assert value == default


def test_bundled_params_file_sets_nothing_unknown():
    flat = read_params_file(ROOT / "config" / "paper_robot.yaml")
    assert sorted(set(flat) - set(DEFAULTS)) == []


def test_no_merge_conflict_left_in_the_tree():
    # A merge resolved in a hurry can leave its markers in a page or a Makefile that no other test reads.
    if not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    tracked = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout.split()
    markers = re.compile(r"^(<{7}|>{7})( |$)|^={7}$", re.MULTILINE)
    left = []
    for name in tracked:
        path = ROOT / name
        if path.suffix in {".mcap", ".png", ".db3"} or not path.is_file():
            continue
        try:
            text = path.read_text()
        except UnicodeDecodeError:
            continue
        left += [f"{name}: {m.group(0)}" for m in markers.finditer(text)]
    assert not left, f"merge conflict markers left: {left}"
