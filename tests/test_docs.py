"""The docs are checked: the README's commands are what CI runs, the CLI reference is the
parser's, and the results page carries a command for its numbers."""

from __future__ import annotations

import re
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")


def _code_blocks(text: str) -> list[str]:
    return [b.strip() for b in re.findall(r"```\n(.*?)```", text, flags=re.S)]


def test_ci_runs_the_readme_test_command() -> None:
    test_cmd = next(b for b in _code_blocks(README) if "pytest" in b and "\n" not in b)
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    assert test_cmd in ci.splitlines()


def test_readme_demo_command_runs_the_demo() -> None:
    assert any(b.endswith("oracle demo") and "\n" not in b for b in _code_blocks(README))


def test_generated_pages_are_current() -> None:
    """The CLI reference is the parser's; README's and results.md's generated tables are
    those of the results files they cite."""
    sys.path.insert(0, str(ROOT / "tools"))
    from update_docs import PAGES, updated

    for rel in PAGES:
        page = (ROOT / rel).read_text(encoding="utf-8")
        assert updated(page) == page, f"{rel}: run python tools/update_docs.py"


def test_a_generated_block_is_rendered_from_its_results_file(tmp_path) -> None:
    import json

    from oracle_radar.bench import pages

    (tmp_path / "docs" / "heldout").mkdir(parents=True)
    (tmp_path / "docs" / "heldout" / "results.json").write_text(
        json.dumps({"targets": ["MOTA 1.0 %: NOT met", "MOTP 0.2 m: met"]})
    )
    start, end = "<!-- generated:heldout-targets -->", "<!-- /generated:heldout-targets -->"
    stale = f"a\n{start}\n- MOTA 99 %\n{end}\nb"
    fresh = f"a\n{start}\n- MOTA 1.0 %: NOT met\n- MOTP 0.2 m: met\n{end}\nb"
    assert pages.updated(stale, tmp_path) == fresh
    with pytest.raises(KeyError, match="no-such-table"):
        unknown = "<!-- generated:no-such-table -->\n<!-- /generated:no-such-table -->"
        pages.updated(unknown, tmp_path)


def test_results_page_has_commands_for_its_tables() -> None:
    results = (ROOT / "docs" / "results.md").read_text(encoding="utf-8")
    for section in re.split(r"\n## ", results)[1:]:
        if "|" in section:  # a table of numbers needs the command that made it
            assert "oracle " in section, section.splitlines()[0]


def test_patent_notice_is_in_the_readme() -> None:
    assert "WO2023175487A1" in README


def _slug(heading: str) -> str:
    """GitHub's anchor of a Markdown heading."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower())
    return text.replace(" ", "-")


def test_links_between_the_docs_reach_their_files_and_headings() -> None:
    pages = [ROOT / "README.md", ROOT / "CHANGELOG.md", *sorted((ROOT / "docs").rglob("*.md"))]
    missing = []
    for page in pages:
        for target, anchor in re.findall(r"\]\(([^)#\s]*\.md)(?:#([^)\s]+))?\)", page.read_text()):
            path = (page.parent / target).resolve()
            if not path.exists():
                missing.append(f"{page.relative_to(ROOT)}: {target}")
                continue
            if anchor:
                heads = re.findall(r"^#+ (.*)$", path.read_text(encoding="utf-8"), flags=re.M)
                if anchor not in {_slug(h) for h in heads}:
                    missing.append(f"{page.relative_to(ROOT)}: {target}#{anchor}")
        for anchor in re.findall(r"\]\(#([^)\s]+)\)", page.read_text()):
            heads = re.findall(r"^#+ (.*)$", page.read_text(encoding="utf-8"), flags=re.M)
            if anchor not in {_slug(h) for h in heads}:
                missing.append(f"{page.relative_to(ROOT)}: #{anchor}")
    assert not missing, missing
