"""Regenerate the generated parts of the docs (``python tools/update_docs.py``): the CLI
reference in docs/cli.md, from the parser, and the tables of README.md and
docs/results.md, from the results files the benchmarks write
(:mod:`oracle_radar.bench.pages`).

tests/test_docs.py fails when a page and its source disagree.
"""

from __future__ import annotations

import re
from pathlib import Path

from oracle_radar.bench import pages
from oracle_radar.cli import reference_markdown

ROOT = Path(__file__).resolve().parents[1]
START, END = "<!-- cli-reference:start -->", "<!-- cli-reference:end -->"

#: The pages with generated parts.
PAGES = ("README.md", "docs/cli.md", "docs/results.md")


def updated(text: str) -> str:
    block = f"{START}\n{reference_markdown()}\n{END}"
    text = re.sub(re.escape(START) + r".*?" + re.escape(END), lambda _: block, text, flags=re.S)
    return pages.updated(text, ROOT)


if __name__ == "__main__":
    for rel in PAGES:
        page = ROOT / rel
        page.write_text(updated(page.read_text(encoding="utf-8")), encoding="utf-8")
