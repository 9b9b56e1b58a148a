"""Regenerate docs/cli.md, the CLI reference, from the parser (``python tools/update_docs.py``).

tests/test_docs.py fails when the page and ``oracle --help`` disagree.
"""

from __future__ import annotations

import re
from pathlib import Path

from oracle_radar.cli import reference_markdown

START, END = "<!-- cli-reference:start -->", "<!-- cli-reference:end -->"


def updated(text: str) -> str:
    block = f"{START}\n{reference_markdown()}\n{END}"
    return re.sub(re.escape(START) + r".*?" + re.escape(END), lambda _: block, text, flags=re.S)


if __name__ == "__main__":
    page = Path(__file__).resolve().parents[1] / "docs" / "cli.md"
    page.write_text(updated(page.read_text(encoding="utf-8")), encoding="utf-8")
