"""The docs are checked: the README's commands are what CI runs, the CLI reference is the
parser's, and the results page carries a command for its numbers."""

from __future__ import annotations

import re
import sys
from pathlib import Path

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


def test_cli_reference_is_current() -> None:
    sys.path.insert(0, str(ROOT / "tools"))
    from update_docs import updated

    page = (ROOT / "docs" / "cli.md").read_text(encoding="utf-8")
    assert updated(page) == page, "run: python tools/update_docs.py"


def test_results_page_has_commands_for_its_tables() -> None:
    results = (ROOT / "docs" / "results.md").read_text(encoding="utf-8")
    for section in re.split(r"\n## ", results)[1:]:
        if "|" in section:  # a table of numbers needs the command that made it
            assert "oracle " in section, section.splitlines()[0]


def test_patent_notice_is_in_the_readme() -> None:
    assert "WO2023175487A1" in README
