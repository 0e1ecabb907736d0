"""`fwflock reproduce` on the micro preset: every report file, from a process pool and from Ray."""

import csv
import json

import pytest

from fwflock.cli import main
from fwflock.reproduce import PAPER_TABLE2, reproduce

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
    # Each run's curve and policy come back with its result (a Ray worker's disk is not the driver's).
    from fwflock.eval.policy import load_policy

    for m in methods:
        pol = load_policy(report / "policies" / f"{m}-seed{seeds[0]}.safetensors")
        assert pol.net.embedding == m and pol.info["episodes"] == episodes
    assert all(r["curve"] for r in runs if r["run"])


def test_reproduce_micro_on_a_process_pool(tmp_path, capsys):
    out = tmp_path / "rep"
    args = ["reproduce", "--preset", "micro", "--out", str(out), "--embedding", "semp", "sa", "--seeds", "0", "1"]
    assert main(args) == 0
    _check_report(out, ["semp", "sa"], [0, 1])
    assert "table2_md:" in capsys.readouterr().out
    # Running it again resumes: the finished runs are not trained again.
    stamp = (out / "train" / "semp-seed0" / "checkpoint.safetensors").stat().st_mtime_ns
    reproduce(out, "micro", ("semp", "sa"), (0, 1), workers=1, log=lambda *_: None)
    assert (out / "train" / "semp-seed0" / "checkpoint.safetensors").stat().st_mtime_ns == stamp


def test_reproduce_micro_on_a_local_ray_instance(tmp_path):
    ray = pytest.importorskip("ray")
    out = tmp_path / "rep"
    try:
        reproduce(out, "micro", ("semp",), (0,), ray_address="local", log=lambda *_: None, episodes=3)
    finally:
        ray.shutdown()
    _check_report(out, ["semp"], [0], episodes=3)  # the episodes override reaches the remote job


def test_reproduce_rejects_unknown_preset_and_embedding(tmp_path):
    assert main(["reproduce", "--preset", "huge", "--out", str(tmp_path)]) == 2
    assert main(["reproduce", "--preset", "micro", "--embedding", "gru", "--out", str(tmp_path)]) == 2
    assert main(["reproduce", "--preset", "micro", "--episodes", "0", "--out", str(tmp_path)]) == 2
