"""`fwflock reproduce` on the smoke preset: every report file, from a process pool and from Ray."""

import csv
import json
import signal
import subprocess
import sys
import time

import pytest

from fwflock.cli import main
from fwflock.reproduce import PAPER_TABLE2, reproduce
from fwflock.train.checkpoint import load_checkpoint

REPORT = ("table2.md", "table2.csv", "fig4_learning_curves.png", "fig6_boxplots.png", "fig5_squad.png")


def _check_report(out, methods, seeds, episodes=2):
    report = out / "report"
    for name in REPORT:
        assert (report / name).stat().st_size > 200, name
    with open(report / "table2.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert {r["method"] for r in rows} == {*methods, "rule"}
    assert {int(r["followers"]) for r in rows} == {4, 6, 8, 10}
    semp4 = next(r for r in rows if r["method"] == "semp" and r["followers"] == "4")
    assert float(semp4["paper_reward_mean"]) == PAPER_TABLE2["semp"][4][0]
    assert int(semp4["seeds"]) == len(seeds)
    runs = json.loads((report / "results.json").read_text())["runs"]
    assert sorted((r["embedding"], r["seed"]) for r in runs if r["run"]) == sorted(
        (m, s) for m in methods for s in seeds
    )
    assert "semp (paper)" in (report / "table2.md").read_text()
    # Every cell of table2.csv, recomputed here from the per-episode results.
    import numpy as np

    for row in rows:
        mine = [r for r in runs if r["embedding"] == row["method"]]
        for k in ("reward", "collision_rate"):
            pooled = np.array([x for r in mine for x in r["eval"][row["followers"]][k]])
            per_seed = np.array([np.mean(r["eval"][row["followers"]][k]) for r in mine])
            assert float(row[f"{k}_mean"]) == pytest.approx(pooled.mean(), rel=1e-9, abs=1e-12)
            var = pooled.var(ddof=1) if pooled.size > 1 else 0.0
            assert float(row[f"{k}_var"]) == pytest.approx(var, rel=1e-9, abs=1e-12)
            sd = per_seed.std(ddof=1) if per_seed.size > 1 else 0.0
            assert float(row[f"{k}_seed_sd"]) == pytest.approx(sd, rel=1e-9, abs=1e-12)
    # Each run's curve and policy come back with its result (a Ray worker's disk is not the driver's).
    from fwflock.eval.policy import load_policy

    for m in methods:
        pol = load_policy(report / "policies" / f"{m}-seed{seeds[0]}.safetensors")
        assert pol.net.embedding == m and pol.info["episodes"] == episodes
    assert all(r["curve"] for r in runs if r["run"])


def test_reproduce_smoke_on_a_process_pool(tmp_path, capsys):
    out = tmp_path / "rep"
    args = ["reproduce", "--preset", "smoke", "--out", str(out), "--embedding", "semp", "sa", "--seeds", "0", "1"]
    assert main([*args, "--episodes", "2"]) == 0
    _check_report(out, ["semp", "sa"], [0, 1])
    assert "table2_md:" in capsys.readouterr().out
    # Running it again resumes: the finished runs are not trained again.
    stamp = (out / "train" / "semp-seed0" / "checkpoint.safetensors").stat().st_mtime_ns
    reproduce(out, "smoke", ("semp", "sa"), (0, 1), workers=1, log=lambda *_: None, episodes=2)
    assert (out / "train" / "semp-seed0" / "checkpoint.safetensors").stat().st_mtime_ns == stamp


def test_reproduce_smoke_on_a_local_ray_instance(tmp_path):
    ray = pytest.importorskip("ray")
    out = tmp_path / "rep"
    try:
        reproduce(out, "smoke", ("semp",), (0,), ray_address="local", log=lambda *_: None, episodes=3)
    finally:
        ray.shutdown()
    _check_report(out, ["semp"], [0], episodes=3)  # the episodes override reaches the remote job


def test_reproduce_rejects_unknown_preset_and_embedding(tmp_path):
    assert main(["reproduce", "--preset", "huge", "--out", str(tmp_path)]) == 2
    assert main(["reproduce", "--preset", "smoke", "--embedding", "gru", "--out", str(tmp_path)]) == 2
    assert main(["reproduce", "--preset", "smoke", "--episodes", "0", "--out", str(tmp_path)]) == 2


def test_sigterm_stops_the_whole_reproduction(tmp_path):
    """SIGTERM to `fwflock reproduce`: running runs checkpoint, queued runs never start; one line, exit 130."""
    out = tmp_path / "rep"
    seeds = ["0", "1", "2", "3"]
    cmd = [sys.executable, "-m", "fwflock.cli", "reproduce", "--preset", "smoke", "--episodes", "1000000"]
    cmd += ["--embedding", "semp", "--seeds", *seeds, "--workers", "2", "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    running = [out / "train" / f"semp-seed{s}" for s in seeds[:2]]
    deadline = time.monotonic() + 120
    while not all((d / f"semp__seed{s}" / "metrics.csv").exists() for d, s in zip(running, seeds)):
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.2)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    assert err.strip().splitlines()[-1].startswith("fwflock: reproduce stopped (")
    for d in running:
        assert 0 < load_checkpoint(d / "checkpoint.safetensors")["meta"]["episode"] < 1_000_000
    assert not (out / "train" / "semp-seed2").exists() and not (out / "train" / "semp-seed3").exists()
    assert not (out / "train" / ".stop").exists()


def test_reproduce_resumes_half_finished_runs_and_restarts_runs_killed_before_a_checkpoint(tmp_path):
    out = tmp_path / "rep"
    quiet = {"log": lambda *_: None, "workers": 1}
    reproduce(out, "smoke", ("semp",), (0,), episodes=2, **quiet)  # a run stopped half-way, as far as 4 goes
    killed = out / "train" / "cnnmp-seed0"
    killed.mkdir(parents=True)
    (killed / "config.json").write_text("{}")  # created, then killed before its first checkpoint
    reproduce(out, "smoke", ("semp", "cnnmp"), (0,), episodes=4, **quiet)
    for run in ("semp-seed0/semp__seed0", "cnnmp-seed0/cnnmp__seed0"):
        with open(out / "train" / run / "metrics.csv", newline="") as fh:
            assert [int(r["episode"]) for r in csv.DictReader(fh)] == [1, 2, 3, 4]  # one run, no restart
    ck = load_checkpoint(out / "train" / "semp-seed0" / "checkpoint.safetensors")
    assert int(ck["meta"]["episode"]) == 4 and int(ck["meta"]["global_step"]) == 4 * 10  # smoke: 10 steps
