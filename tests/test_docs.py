"""The manual builds strictly (no broken link, missing page or unresolved reference), its CLI
reference is generated from the parser, and the site ships no file that no page links."""

import os
import posixpath
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_docs_build_strictly_with_a_generated_cli_reference(tmp_path):
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}
    cmd = [sys.executable, "-m", "mkdocs", "build", "--strict", "-f", str(ROOT / "mkdocs.yml"), "-d", str(tmp_path)]
    res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, env=env, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    cli = (tmp_path / "cli" / "index.html").read_text()
    for command in ("fwflock train", "fwflock evaluate", "fwflock compare", "fwflock highfi-fit", "--leader"):
        assert command in cli, command
    assert "FlockEnv" in (tmp_path / "api" / "index.html").read_text()


def test_readme_is_a_short_front_door_without_machine_paths():
    readme = (ROOT / "README.md").read_text()
    assert len(readme.splitlines()) <= 250
    pages = [*(ROOT / "docs").rglob("*.md"), ROOT / "CHANGELOG.md", ROOT / "CONTRIBUTING.md"]
    for text in [readme, *(p.read_text() for p in pages)]:
        assert "/tmp" not in text and "this session" not in text.lower()


LINK = re.compile(r"\]\(<?([^)\s>#]+)")
"""The target of a Markdown link or image, ``[text](target)`` or ``![alt](target)``, less its anchor."""


def _nav_pages(items) -> set[str]:
    pages = set()
    for item in items:
        for value in item.values() if isinstance(item, dict) else [item]:
            pages |= _nav_pages(value) if isinstance(value, list) else {value}
    return pages


def test_the_site_ships_no_committed_file_that_no_page_links():
    """Result files (docs/results/) and pictures are in the site only while a page links or shows
    them: the rest of what a command writes lives under experiments/results/."""
    from mkdocs.config import load_config
    from mkdocs.structure.files import get_files

    config = load_config(str(ROOT / "mkdocs.yml"))
    shipped = [f for f in get_files(config) if f.inclusion.is_included()]
    nav = _nav_pages(config["nav"])
    linked = set()
    for f in shipped:
        if f.src_uri.endswith(".md") and f.src_uri in nav:
            for target in LINK.findall(Path(f.abs_src_path).read_text()):
                if "://" not in target:
                    linked.add(posixpath.normpath(posixpath.join(posixpath.dirname(f.src_uri), target)))
    unlinked = sorted(f.src_uri for f in shipped if f.src_uri not in nav and f.src_uri not in linked)
    assert not unlinked, f"docs/ files that no page links (move them to experiments/results/): {unlinked}"
    assert any(u.startswith("results/") for u in linked)  # the check sees the result files pages link
