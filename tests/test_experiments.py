"""The scripts under experiments/ that the docs' tables come from."""

import csv
import importlib.util
from pathlib import Path

from fwflock.cli import main

ROOT = Path(__file__).resolve().parents[1]


def _script(name: str):
    spec = importlib.util.spec_from_file_location(name, ROOT / "experiments" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_learning_curves_reuses_rows_flown_on_the_same_flocks_only(tmp_path, monkeypatch):
    run = tmp_path / "run"
    assert main(["train", "--preset", "smoke", "--set", "snapshot_every=3", "--out", str(run), "--no-progress"]) == 0
    lc = _script("learning_curves")
    out = tmp_path / "curves"
    args = ["--run", f"x={run / 'semp__seed0'}", "--leader", "random", "--followers", "3", "--episodes", "2"]
    args += ["--steps", "5", "--out", str(out)]
    assert lc.main(args) == 0
    with open(out / "curves.csv", newline="") as fh:
        first = list(csv.DictReader(fh))
    assert {r["episode"] for r in first} == {"0", "3", "6"} and {r["seed"] for r in first} == {"20000"}

    flown = []
    real = lc.load_policy
    monkeypatch.setattr(lc, "load_policy", lambda p: (flown.append(p), real(p))[1])
    assert lc.main([*args, "--reuse"]) == 0
    with open(out / "curves.csv", newline="") as fh:
        assert list(csv.DictReader(fh)) == first and not flown  # every snapshot reused, rows unchanged
    assert lc.main([*args, "--reuse", "--seed", "5"]) == 0
    assert len(flown) == 2  # other flocks: flown again
