"""The test protocol (Sec. IV-B), policy files, the rule controller and the dynamic-squad test."""

import csv
import json
import subprocess
import sys

import numpy as np
import pytest
import torch

from fwflock.cli import main
from fwflock.config import NetConfig, RewardConfig, ScenarioConfig, SimConfig
from fwflock.eval.evaluate import EvalResult, close_pairs, evaluate_policy, summarize
from fwflock.eval.policy import load_policy, save_policy
from fwflock.eval.rule import rule_controller
from fwflock.mdp.env import FlockEnv
from fwflock.nets import Actor
from fwflock.train.checkpoint import CheckpointError


def test_evaluation_is_reproducible_for_a_seed():
    torch.manual_seed(0)
    actor = Actor(NetConfig())
    a = evaluate_policy(actor, 4, episodes=6, steps=15, seed=3)
    b = evaluate_policy(actor, 4, episodes=6, steps=15, seed=3)
    c = evaluate_policy(actor, 4, episodes=6, steps=15, seed=4)
    for x, y in zip(a, b):
        assert torch.equal(x, y)
    assert not torch.equal(a.reward, c.reward)


def test_close_pairs_hand_computed():
    # Flock 0: followers at (0,0), (1,0), (10,0), (10,1.5) -> pairs closer than 2 m: (0,1) and (2,3) of 6.
    # Flock 1: the same, with follower 1 inactive -> only (2,3) of 3 active pairs.
    pos = torch.tensor([[[0.0, 0], [1, 0], [10, 0], [10, 1.5]]] * 2)
    active = torch.tensor([[True, True, True, True], [True, False, True, True]])
    close, pairs = close_pairs(pos, active, 2.0)
    assert close.tolist() == [2, 1] and pairs.tolist() == [6, 3]


def test_summarize_mean_and_variance_over_episodes():
    t = torch.tensor
    res = EvalResult(t([-1.0, -3.0]), t([0.0, 2.0]), t([0.0, 1.0]), t([50.0, 70.0]), t([1.0, 0.5]), t([0.0, 0.1]))
    s = summarize(res)
    assert s["mean_rho_mean"] == 60.0 and s["mean_rho_var"] == 200.0 and s["annulus_fraction_mean"] == 0.75
    assert s["reward_mean"] == -2.0 and s["reward_var"] == 2.0  # unbiased variance of (-1, -3)
    assert s["collision_rate_mean"] == 1.0 and s["collision_rate_var"] == 2.0
    assert s["pair_collision_rate_mean"] == 0.5


def test_collision_rates_match_a_recomputation_from_the_flight():
    # A 60 m "collision" distance makes close pairs common; both rates are recomputed from positions.
    from fwflock.config import ScenarioConfig
    from fwflock.eval.rollout import fly, zero_controller
    from fwflock.mdp.env import FlockEnv

    reward = RewardConfig(collision_distance=60.0)
    sc = ScenarioConfig(min_followers=4, max_followers=4, max_steps=8)
    flight = fly(FlockEnv(1, None, sc, reward, seed=5), zero_controller, 8)
    res = evaluate_policy(None, 4, episodes=1, steps=8, seed=5, reward=reward)
    pos = flight.states[1:, 1:, :2]  # after each step, [T, 4, 2]
    d = np.linalg.norm(pos[:, :, None] - pos[:, None, :], axis=-1) + np.eye(4) * 1e9
    nearest = d.min(-1)  # [T, 4]
    iu = np.triu_indices(4, 1)
    pair_d = d[:, iu[0], iu[1]]  # [T, 6]
    assert 0 < (nearest < 60).mean() < 1  # the case is not trivial
    assert float(res.collision_rate[0]) == pytest.approx(100 * (nearest < 60).mean())
    assert float(res.pair_collision_rate[0]) == pytest.approx(100 * (pair_d < 60).mean())
    assert float(res.reward[0]) == pytest.approx(float(flight.reward.mean()), rel=1e-5)


def test_rule_controller_beats_doing_nothing():
    rule = summarize(evaluate_policy(rule_controller(), 6, episodes=20, steps=120, seed=1))
    zero = summarize(evaluate_policy(None, 6, episodes=20, steps=120, seed=1))
    # a = 0 flies straight on while the leader wanders off (mean rho ~850 m, reward ~ -800 here); the
    # rule controller holds the squad near the annulus (rho ~64 m, reward ~ -38, no collisions).
    assert rule["reward_mean"] > zero["reward_mean"] + 500 and rule["reward_mean"] > -50
    assert 40 <= rule["mean_rho_mean"] <= 80 and zero["mean_rho_mean"] > 300
    assert rule["collision_rate_mean"] <= zero["collision_rate_mean"] + 0.05


def test_policy_file_round_trip_and_errors(tmp_path):
    torch.manual_seed(1)
    actor = Actor(NetConfig(embedding="cnnmp"))
    path = save_policy(tmp_path / "p.safetensors", actor.state_dict(), actor.cfg, SimConfig(), RewardConfig(), {"x": 1})
    pol = load_policy(path)
    assert pol.net.embedding == "cnnmp" and pol.info == {"x": 1}
    s_e, s_o, mask = torch.randn(3, 9), torch.randn(3, 4, 5), torch.ones(3, 4, dtype=torch.bool)
    torch.testing.assert_close(pol.actor(s_e, s_o, mask), actor(s_e, s_o, mask))
    (tmp_path / "bad.safetensors").write_bytes(b"not a file")
    with pytest.raises(CheckpointError, match="safetensors"):
        load_policy(tmp_path / "bad.safetensors")
    with pytest.raises(CheckpointError, match="no policy"):
        load_policy(tmp_path / "missing.safetensors")


def test_squad_has_4_then_8_followers_and_summary_matches_the_csv(tmp_path, capsys):
    out = tmp_path / "sq"
    args = ["squad", "--controller", "rule", "--out", str(out), "--steps", "40", "--join-at", "20", "--no-gif"]
    assert main(args) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["followers_at_start"] == 4 and summary["followers_at_end"] == 8
    with open(out / "trajectory.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    active = {}
    for r in rows:
        active.setdefault(int(r["step"]), []).append(r)
    assert sum(r["active"] == "1" and r["role"] == "follower" for r in active[19]) == 4
    assert sum(r["active"] == "1" and r["role"] == "follower" for r in active[20]) == 8
    # Recompute the summary from the CSV alone.
    rhos, gaps = [], []
    for rs in active.values():
        lead = next(r for r in rs if r["role"] == "leader")
        fol = [(float(r["x"]), float(r["y"])) for r in rs if r["role"] == "follower" and r["active"] == "1"]
        lx, ly = float(lead["x"]), float(lead["y"])
        rhos += [np.hypot(x - lx, y - ly) for x, y in fol]
        gaps += [np.hypot(a[0] - b[0], a[1] - b[1]) for i, a in enumerate(fol) for b in fol[i + 1 :]]
    assert summary["mean_rho"] == pytest.approx(float(np.mean(rhos)), rel=1e-4)
    assert summary["min_distance"] == pytest.approx(min(gaps), rel=1e-4)
    assert summary["collisions"] == sum(g < 2.0 for g in gaps)
    rho = np.array(rhos)
    assert summary["fraction_in_annulus"] == pytest.approx(float(((rho >= 40) & (rho <= 65)).mean()))
    assert (out / "squad.png").stat().st_size > 10_000


def test_squad_writes_a_gif_for_a_policy_file(tmp_path):
    torch.manual_seed(0)
    actor = Actor(NetConfig())
    pol = save_policy(tmp_path / "semp.safetensors", actor.state_dict(), actor.cfg, SimConfig(), RewardConfig(), {})
    out = tmp_path / "sq"
    assert main(["squad", "--checkpoint", str(pol), "--out", str(out), "--steps", "12", "--join-at", "6"]) == 0
    assert (out / "squad.gif").read_bytes()[:6] in (b"GIF89a", b"GIF87a")


def test_evaluate_cli_json_schema(tmp_path, capsys):
    path = tmp_path / "ev.json"
    args = ["evaluate", "--controller", "rule", "--followers", "3", "5", "--episodes", "4", "--steps", "10"]
    assert main([*args, "--seed", "2", "--json", str(path)]) == 0
    doc = json.loads(path.read_text())
    assert doc["seed"] == 2 and doc["controller"] == "rule" and doc["checkpoint"] is None
    assert [r["followers"] for r in doc["results"]] == [3, 5]
    keys = {"followers", "episodes", "steps", "reward_mean", "reward_var", "collision_rate_mean", "collision_rate_var"}
    assert keys <= set(doc["results"][0])
    for row in doc["results"]:  # recomputed here from the environment's own rewards
        n = row["followers"]
        sc = ScenarioConfig(min_followers=n, max_followers=n, max_steps=10)
        env, act = FlockEnv(4, SimConfig(), sc, RewardConfig(), seed=2), rule_controller()
        obs, total = env.reset(), torch.zeros(4, dtype=torch.float64)
        for _ in range(10):
            res = env.step(act(obs))
            total += res.reward.total.double().sum(1)
            obs = res.obs
        per_flock = total / (n * 10)  # eq. (9): every follower flies all 10 steps
        assert row["reward_mean"] == pytest.approx(float(per_flock.mean()), rel=1e-6)
        assert row["reward_var"] == pytest.approx(float(per_flock.var()), rel=1e-5)
    assert "| 3 | 4 | 10 |" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["evaluate"], "exactly one of --checkpoint"),
        (["evaluate", "--controller", "rule", "--checkpoint", "x"], "exactly one of --checkpoint"),
        (["evaluate", "--checkpoint", "/nonexistent/run"], "no policy or run"),
        (["evaluate", "--controller", "rule", "--episodes", "0"], "--episodes"),
        (["squad", "--controller", "rule", "--join-at", "500"], "--join-at"),
    ],
)
def test_evaluate_and_squad_bad_input_exit_2(args, needle):
    proc = subprocess.run([sys.executable, "-m", "fwflock.cli", *args], capture_output=True, text=True)
    err = proc.stderr.strip()
    assert proc.returncode == 2 and needle in err and "Traceback" not in err and len(err.splitlines()) == 1


def test_package_a_training_run_into_a_policy_file(tmp_path, capsys):
    assert main(["train", "--preset", "smoke", "--out", str(tmp_path / "run"), "--no-progress"]) == 0
    out = tmp_path / "semp.safetensors"
    assert main(["package-policy", str(tmp_path / "run"), "--out", str(out)]) == 0
    pol = load_policy(out)
    assert pol.info["episodes"] == 6 and pol.info["preset"] == "smoke" and pol.info["episodes_planned"] == 6
    run = load_policy(tmp_path / "run" / "semp__seed0")
    for a, b in zip(pol.actor.state_dict().values(), run.actor.state_dict().values()):
        assert torch.equal(a, b)


@pytest.mark.parametrize("name", ["semp", "cnnmp", "lstm", "sa"])
def test_shipped_policy_loads_by_name_and_flies(name):
    from fwflock.eval.policy import SHIPPED

    pol = load_policy(name)
    assert pol.source == SHIPPED / f"{name}.safetensors" and pol.net.embedding == name
    from fwflock.train.settings import PRESETS

    assert pol.info["preset"] in PRESETS and pol.info["episodes"] >= 1000  # quality: tests/test_policies.py
    res = evaluate_policy(pol.actor, 4, episodes=2, steps=5, seed=0, sim=pol.sim, reward=pol.reward)
    assert torch.isfinite(res.reward).all()


def test_load_policy_refuses_a_wrong_architecture_and_bad_metadata(tmp_path):
    from safetensors.torch import save_file

    torch.manual_seed(1)
    actor = Actor(NetConfig(embedding="cnnmp"))
    wrong = save_policy(tmp_path / "w.safetensors", actor.state_dict(), NetConfig(), SimConfig(), RewardConfig(), {})
    with pytest.raises(CheckpointError, match="does not fit a semp actor"):
        load_policy(wrong)  # cnnmp weights under a semp header
    meta = {"format": "fwflock-policy-1", "net": "{not json", "sim": "{}", "reward": "{}"}
    save_file({k: v.contiguous() for k, v in actor.state_dict().items()}, str(tmp_path / "m.safetensors"), meta)
    with pytest.raises(CheckpointError, match="unreadable policy metadata"):
        load_policy(tmp_path / "m.safetensors")


@pytest.mark.parametrize("leader", ["random", "path", "mixture", "s_turns"])
def test_every_method_gets_the_same_flocks_and_leader_paths_for_a_seed(leader):
    """The pairing behind every side-by-side table: what the followers do never changes the leader's
    path, the disturbances or who joins, so two controllers fly the same test flocks."""
    sc = ScenarioConfig(min_followers=5, max_followers=5, max_steps=50, leader=leader)
    tracks = []
    for ctrl in (rule_controller(), lambda obs: torch.full((*obs.s_e.shape[:2], 2), 0.1)):
        env = FlockEnv(8, SimConfig(), sc, RewardConfig(), seed=123)
        obs, lead = env.reset(), []
        first = env.flock.follower_state.clone()
        for _ in range(50):
            obs = env.step(ctrl(obs)).obs
            lead.append(env.flock.leader_state.clone())
        tracks.append((first, torch.stack(lead)))
    torch.testing.assert_close(tracks[0][0], tracks[1][0], rtol=0, atol=0)  # the same initial flocks
    torch.testing.assert_close(tracks[0][1], tracks[1][1], rtol=0, atol=0)  # the same leader paths


def test_squad_with_the_straight_leader_flies_wings_level(tmp_path):
    out = tmp_path / "sq"
    args = ["squad", "--controller", "rule", "--leader", "straight", "--out", str(out), "--steps", "20"]
    assert main([*args, "--join-at", "10", "--no-gif"]) == 0
    with open(out / "trajectory.csv", newline="") as fh:
        rows = [r for r in csv.DictReader(fh) if r["role"] == "leader"]
    assert len(rows) == 21
    assert max(abs(float(r["phi"])) for r in rows) < 1e-6  # wings level from start to end
    assert (
        len({r["v"] for r in rows[5:]}) == 1
        or max(float(r["v"]) for r in rows) - min(float(r["v"]) for r in rows) < 1e-3
    )


def test_bootstrap_interval_and_iqm_on_tables_with_known_answers():
    import numpy as np

    from fwflock.eval.stats import bootstrap_interval, iqm, summarize_seeds

    assert bootstrap_interval(np.full((3, 50), 2.5)) == (2.5, 2.5)  # no spread: the point
    assert iqm(np.arange(8)) == 3.5  # the middle four of 0..7
    assert iqm(np.array([0, 1, 2, 3, 100])) == 2.0  # an outlier does not move it
    rng = np.random.default_rng(0)
    # iid N(mu, 1) over 3 seeds x 200 flocks: the interval's half-width is about 1.96 / sqrt(600)
    lo, hi = bootstrap_interval(rng.normal(1.0, 1.0, size=(3, 200)))
    assert lo < 1.0 < hi and abs((hi - lo) / 2 - 1.96 / np.sqrt(600)) < 0.03
    # a seed effect widens it: seeds at -1, 0, +1 around the same flocks
    seeded = rng.normal(0.0, 0.1, size=(3, 200)) + np.array([[-1.0], [0.0], [1.0]])
    slo, shi = bootstrap_interval(seeded)
    assert shi - slo > 1.0  # the spread between seeds, not the 0.02 of the flocks alone
    # coverage: about 95 % of the intervals hold the true mean
    hits = sum(lo <= 0.0 <= hi for lo, hi in (bootstrap_interval(rng.normal(size=(3, 40)), reps=400, seed=k)
                                              for k in range(200)))  # fmt: skip
    assert 0.88 <= hits / 200 <= 0.99
    s = summarize_seeds(np.array([[1.0, 2.0], [3.0, 4.0]]))
    assert s["mean"] == 2.5 and s["seed_means"] == [1.5, 3.5] and s["seeds"] == 2 and s["flocks"] == 2


def test_compare_takes_several_files_per_method_and_reports_intervals(tmp_path, capsys):
    out = tmp_path / "c.json"
    argv = ["compare", "--checkpoint", "rule", "two=semp,cnnmp", "--leader", "random", "--followers", "3",
            "--episodes", "4", "--steps", "6", "--no-progress", "--json", str(out)]  # fmt: skip
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "| leader | n | rule | two |" in text and "over training seeds" in text and "two (2 seeds)" in text
    doc = json.loads(out.read_text())
    row = doc["results"]["two"][0]
    seeds = doc["per_seed"]["two"]
    assert list(seeds) == ["semp", "cnnmp"]
    means = [seeds[f][0]["reward_mean"] for f in seeds]
    assert row["reward_mean"] == pytest.approx(sum(means) / 2)  # equal flocks per seed: the pooled mean
    o = row["over_seeds"]["reward"]
    assert o["ci_low"] <= o["mean"] <= o["ci_high"] and o["seed_means"] == pytest.approx(means)
    assert main([*argv[:3], "=semp", *argv[4:-2]]) == 2  # a method needs a name
