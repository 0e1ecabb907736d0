"""The manual builds strictly (no broken link, missing page or unresolved reference), and its CLI
reference is generated from the parser."""

import os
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
    for text in [readme, *(p.read_text() for p in (ROOT / "docs").glob("*.md"))]:
        assert "/tmp" not in text and "this session" not in text.lower()
