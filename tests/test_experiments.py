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
    assert lc.main([*args, "--reuse", "--seed", "5", "--wind", "8", "--gusts", "1"]) == 0
    assert len(flown) == 4  # the same flocks in wind: flown again
    with open(out / "curves.csv", newline="") as fh:
        assert {(r["wind"], r["gusts"]) for r in csv.DictReader(fh)} == {("8.0", "1.0")}


def test_pair_bounds_order_the_joint_optimum_above_both_guarantees(capsys):
    import torch

    from fwflock.config import SimConfig

    pb = _script("pair_bounds")
    sim = SimConfig()
    gen = torch.Generator().manual_seed(0)
    for _ in range(3):
        s_i, s_j = torch.zeros(6), torch.zeros(6)
        s_j[:2] = torch.rand(2, generator=gen) * 60 - 30
        s_i[2], s_j[2] = (torch.rand(2, generator=gen) * 6.28).unbind()
        s_i[4], s_j[4] = 12 + 6 * torch.rand(2, generator=gen)
        r = pb.bounds(sim, s_i, s_j, plan=2, steps=4)
        for k in (1, 2):  # a max-min plan keeps its guarantee against any reply, the other's max-min included
            both = r[f"both_maxmin_{k}"]
            assert r[f"joint_{k}"] + 1e-9 >= both >= max(r[f"guarantee_i_{k}"], r[f"guarantee_j_{k}"]) - 1e-9
        assert r["joint_2"] >= r["joint_1"] - 1e-9  # two-action plans include the one-action ones
    # Head-on, 200 m apart at 15 m/s each: holding, they are 200 - 30 t apart, 80 m after 4 steps; slowing
    # down together (a joint plan) keeps them further apart.
    s_i, s_j = torch.tensor([0.0, 0, 0, 0, 15, 0]), torch.tensor([200.0, 0, 3.141592653589793, 0, 15, 0])
    r = pb.bounds(sim, s_i, s_j, plan=1, steps=4)
    assert r["distance"] == 200.0 and abs(r["closing_speed"] - 30.0) < 1e-4 and r["joint_1"] > 80.0
    assert pb.main(["--followers", "3", "--episodes", "2", "--flock", "2", "--pair", "0", "1"]) == 2
    assert "--flock" in capsys.readouterr().err


def test_wind_transfer_tables_every_cell_of_every_controller():
    wt = _script("wind_transfer")

    def flight(tb, w, close, gap, rho, reward):
        return {"highfi": {"turbulence": tb, "wind_speed": w}, "collisions": close, "min_distance": gap,
                "mean_rho": rho, "reward": reward}  # fmt: skip

    a = {"flights": [flight("light", 8.0, 0, 3.0, 70.0, -20.0), flight("light", 8.0, 2, 1.5, 80.0, -30.0)]}
    b = {"flights": [flight("light", 8.0, 0, 4.0, 60.0, -10.0), flight("light", 8.0, 0, 5.0, 62.0, -12.0)]}
    cells = wt.cell_rows(a)[("light", 8.0)]
    assert cells == {"flights": 2, "close": 1, "closest": 1.5, "mean_rho": 75.0, "reward": -25.0}
    text = wt.table({"semp": wt.cell_rows(a), "rule": wt.cell_rows(b)}, "# head")
    assert "| light | 8 | 1/2 < 2 m, closest 1.50 m, rho 75.0 m, reward -25.0 | 0/2 < 2 m" in text
    assert "| semp | 1 of 2 | 1.50 | 75.0 | -25.0 |" in text and "| rule | 0 of 2 | 4.00 | 61.0 | -11.0 |" in text
    names = [(n, folder) for n, folder, _, _ in wt.controllers("runs/x/actor.safetensors", ("shield", "rule"))]
    assert names == [("runs/x/actor.safetensors + shield", "actor.safetensors_shield"), ("rule", "rule")]


def test_turbulence_stats_measures_what_the_x8s_drift_does(capsys):
    import pytest

    pytest.importorskip("jsbsim")
    ts = _script("turbulence_stats")
    assert ts.main(["--uavs", "2", "--duration", "12", "--levels", "light", "moderate"]) == 0
    rows = [r for r in capsys.readouterr().out.splitlines() if r.startswith(("| light", "| moderate"))]
    sd = [float(r.split("|")[2]) for r in rows]
    assert len(rows) == 2 and 0 < sd[0] < sd[1]  # moderate turbulence moves the X8s more than light
    assert ts.main(["--uavs", "1"]) == 2


def test_close_passes_reports_the_closest_pair_of_each_close_flight(tmp_path, capsys):
    flight = tmp_path / "batch" / "f1"
    flight.mkdir(parents=True)
    rows = ["step,uav,role,active,x,y,psi,phi,v"]
    for t in range(5):  # two followers closing head-on at 30 m/s: 100, 70, 40, 10, 20 m apart
        gap = abs(100 - 30 * t)
        rows += [f"{t},0,leader,1,0,0,0,0,15", f"{t},1,follower,1,{-gap / 2},50,0,0,15"]
        rows.append(f"{t},2,follower,1,{gap / 2},50,3.14159,0,15")
    (flight / "trajectory.csv").write_text("\n".join(rows) + "\n")
    cp = _script("close_passes")
    assert cp.main([str(tmp_path / "batch"), "--under", "15"]) == 0
    out = capsys.readouterr().out
    assert "## f1: UAVs 1 and 2, 10.00 m at step 3" in out and "| 3 | 10.00 | 30.0 |" in out
    assert cp.main([str(tmp_path / "batch"), "--under", "5"]) == 0 and "## f1" not in capsys.readouterr().out
    assert cp.main([str(tmp_path / "nothing")]) == 2
