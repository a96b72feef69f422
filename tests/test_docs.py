"""The README and docs/: every embedded table is the committed one, every relative link
and image resolves, and the front page stays a front page (tests/docs_check.py)."""

import pytest

import docs_check

PAGES = docs_check.pages()
TABLES = sorted(p.stem for p in (docs_check.REPO / "results" / "tables").glob("*.md"))


@pytest.mark.parametrize("page", PAGES, ids=[p.name for p in PAGES])
def test_every_embedded_copy_is_the_committed_file(page):
    stale = [path for path, current in docs_check.embeds(page) if not current]
    assert not stale, (f"{page.name} shows stale copies of {stale}: "
                       "python tests/docs_check.py --refresh")


@pytest.mark.parametrize("page", PAGES, ids=[p.name for p in PAGES])
def test_every_relative_link_and_image_resolves(page):
    assert docs_check.broken_links(page) == []


@pytest.mark.parametrize("table", TABLES)
def test_every_results_table_is_shown_on_a_page(table):
    shown = {path for page in PAGES for path, _ in docs_check.embeds(page)}
    assert f"results/tables/{table}.md" in shown


def test_the_readme_is_a_front_page():
    # issue 31: a newcomer reads it in five minutes; the rest is in docs/
    lines = (docs_check.REPO / "README.md").read_text().splitlines()
    assert len(lines) <= 220
    assert {"docs/" + p.name for p in PAGES if p.parent.name == "docs"} <= {
        target for line in lines for target in docs_check.LINK.findall(line)}


def test_the_check_catches_a_stale_copy_and_a_broken_link(tmp_path):
    (tmp_path / "docs").mkdir()
    (tmp_path / "table.md").write_text("| a |\n|---|\n| 2 |\n")
    (tmp_path / "docs" / "page.md").write_text(
        "# Page\n\n## The table\n\n<!-- begin table.md -->\n| a |\n|---|\n| 1 |\n"
        "<!-- end table.md -->\n\n[ok](../table.md) [ok](#the-table) [ok](page.md#page)\n"
        "[gone](../figures/gone.png) [no heading](#a-table) `[code](nowhere.md)`\n")
    page = tmp_path / "docs" / "page.md"
    assert docs_check.embeds(page, tmp_path) == [("table.md", False)]
    assert docs_check.broken_links(page) == ["../figures/gone.png (no such file)",
                                             "#a-table (no such heading)"]
    docs_check.refresh(page, tmp_path)
    assert docs_check.embeds(page, tmp_path) == [("table.md", True)]
