"""MkDocs hook: the ``--set`` settings reference is generated from ``fwflock.config.describe_fields()``."""

from __future__ import annotations

PLACEHOLDER = "<!-- settings-reference -->"


def _cell(text: str, code: bool = False) -> str:
    if code:  # a pipe inside a code span does not split the cell; elsewhere it must be escaped
        return f"`{text}`" if text else ""
    return text.replace("|", "\\|")


def render() -> str:
    from fwflock.cli.common import RETIRED_SETTINGS  # kept so that old runs load; --set refuses them
    from fwflock.config import SET_CONFIGS, describe_fields

    parts = []
    for cls in SET_CONFIGS:
        summary = (cls.__doc__ or "").strip().split("\n\n")[0].replace("\n", " ")
        lines = [
            f"## {cls.__name__}",
            "",
            summary,
            "",
            "| Key | Type | Unit | Accepted | Default | Meaning |",
            "| --- | --- | --- | --- | --- | --- |",
        ]
        for r in describe_fields((cls,)):
            cells = [
                _cell(r["key"], code=True),
                _cell(r["type"], code=True),
                _cell(r["unit"]),
                _cell(r["accepted"] if r["key"] not in RETIRED_SETTINGS else f"retired: {RETIRED_SETTINGS[r['key']]}"),
                _cell(r["default"], code=True),
                _cell(r["doc"]),
            ]
            lines.append("| " + " | ".join(cells) + " |")
        parts.append("\n".join(lines) + "\n")
    return "\n".join(parts)


def on_page_markdown(markdown: str, page, config, files) -> str:
    if PLACEHOLDER in markdown:
        return markdown.replace(PLACEHOLDER, render())
    return markdown
