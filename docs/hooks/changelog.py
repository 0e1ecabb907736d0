"""MkDocs hook: the changelog page shows ``CHANGELOG.md`` from the repository root, inlined at build time."""

from __future__ import annotations

from pathlib import Path

PLACEHOLDER = "<!-- changelog -->"
CHANGELOG = Path(__file__).resolve().parents[2] / "CHANGELOG.md"


def on_page_markdown(markdown: str, page, config, files) -> str:
    if PLACEHOLDER not in markdown:
        return markdown
    text = CHANGELOG.read_text()
    body = text.split("\n", 1)[1] if text.startswith("# ") else text  # the page has the title
    return markdown.replace(PLACEHOLDER, body)
