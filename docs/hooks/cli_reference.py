"""MkDocs hook: the CLI reference page is generated from ``fwflock.cli.build_parser()`` at build time."""

from __future__ import annotations

import argparse

PLACEHOLDER = "<!-- cli-reference -->"


def _section(name: str, parser: argparse.ArgumentParser) -> str:
    help_text = parser.format_help().replace(parser.prog, f"fwflock {name}", 1)
    return f"## `fwflock {name}`\n\n```text\n{help_text.rstrip()}\n```\n"


def render() -> str:
    from fwflock.cli import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    parts = [f"```text\n{parser.format_help().rstrip()}\n```\n"]
    parts += [_section(name, p) for name, p in sub.choices.items()]
    return "\n".join(parts)


def on_page_markdown(markdown: str, page, config, files) -> str:
    if PLACEHOLDER in markdown:
        return markdown.replace(PLACEHOLDER, render())
    return markdown
