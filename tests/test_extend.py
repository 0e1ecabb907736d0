"""docs/extend.md runs: its python blocks, in order, as one script in an empty folder."""

import re
from pathlib import Path

import pytest

from fwflock.nets import EMBEDDINGS
from fwflock.sim.leaders import LEADERS

ROOT = Path(__file__).resolve().parent.parent
PAGE = ROOT / "docs" / "extend.md"


def _blocks(text: str) -> list[str]:
    return re.findall(r"^```python\n(.*?)^```$", text, flags=re.MULTILINE | re.DOTALL)


@pytest.fixture
def registries():
    """Unregister whatever the page registers, so that it can run again and other tests see the
    package's own names only."""
    before = {id(r): set(r) for r in (LEADERS, EMBEDDINGS)}
    yield
    for r in (LEADERS, EMBEDDINGS):
        for name in set(r) - before[id(r)]:
            del r[name]


def test_the_extend_page_runs_end_to_end(tmp_path, monkeypatch, capsys, registries):
    text = PAGE.read_text()
    blocks = _blocks(text)
    assert len(blocks) >= 6
    monkeypatch.chdir(tmp_path)
    ns: dict = {"__name__": "extend_page"}
    for k, code in enumerate(blocks):
        exec(compile(code, f"{PAGE.name} block {k + 1}", "exec"), ns)
    out = capsys.readouterr().out
    assert "figure8" in LEADERS and "meanpool" in EMBEDDINGS
    assert "training: done" in out and "meanpool behind figure8" in out
    assert (tmp_path / "meanpool.safetensors").is_file()
    assert ns["mine"].net.embedding == "meanpool"


def test_the_extend_page_is_short_and_points_onward():
    text = PAGE.read_text()
    assert len(text.splitlines()) < 250
    for page in ("training.md", "evaluation.md", "networks.md", "model.md"):
        assert f"]({page})" in text and (ROOT / "docs" / page).is_file()
