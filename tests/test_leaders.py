"""Leaders: random paths, the per-episode mixture, the leader suite, and the leader-setpoint convention."""

import dataclasses
import math

import numpy as np
import pytest
import torch

from fwflock.cli import main
from fwflock.config import ConfigError, HighFiConfig, ScenarioConfig, SimConfig, scenario_config_from_json
from fwflock.eval.evaluate import evaluate_policy
from fwflock.eval.policy import load_policy
from fwflock.eval.rollout import fly, zero_controller
from fwflock.eval.rule import rule_controller
from fwflock.highfi.flight import leader_setpoints
from fwflock.mdp.env import FlockEnv
from fwflock.sim.flock import Flock
from fwflock.sim.leaders import LEADER_SUITE, LEADERS, PathLeader, make_leader
from fwflock.sim.scenarios import join_schedule


def _commands(name: str, b: int = 64, steps: int = 180, seed: int = 0, **scenario) -> torch.Tensor:
    """``[steps, B, 2]`` the leader's commands, flying with a = 0."""
    sc = ScenarioConfig(leader=name, max_steps=steps, **scenario)
    f = Flock(b, scenario=sc, seed=seed)
    f.reset()
    out = []
    for _ in range(steps):
        out.append(f.leader_command.clone())
        f.step(torch.zeros(b, f.n_slots, 2))
    return torch.stack(out)


def test_path_leader_draws_paths_within_its_bounds():
    kw = {"path_segment_min": 8, "path_segment_max": 20, "path_min_bank": 0.1, "path_max_bank": 0.4}
    cmd = _commands("path", **kw)
    roll, speed = cmd[..., 0], cmd[..., 1]
    turning = roll != 0
    assert bool(((roll.abs() >= 0.1 - 1e-6) | ~turning).all()) and float(roll.abs().max()) <= 0.4 + 1e-6
    assert bool((roll > 0).any()) and bool((roll < 0).any()) and bool((~turning).any())  # both turns and legs
    assert float(speed.min()) >= 12.0 - 1e-6 and float(speed.max()) <= 18.0 + 1e-6
    # Segments: a new roll or speed setpoint never comes sooner than segment_min steps after the last.
    changed = (cmd[1:] != cmd[:-1]).any(-1)  # [T-1, B]
    for b in range(cmd.shape[1]):
        steps = changed[:, b].nonzero().flatten()
        if steps.numel() > 1:
            assert int(steps.diff().min()) >= 8
    # Different flocks fly different paths; the same seed flies the same ones.
    assert not torch.equal(cmd[:, 0], cmd[:, 1])
    assert torch.equal(cmd, _commands("path", **kw))


def test_path_leader_keeps_its_path_however_often_it_is_asked():
    f = Flock(4, scenario=ScenarioConfig(leader="path", max_steps=60), seed=3)
    f.reset()
    for _ in range(7):
        f.step(torch.zeros(4, f.n_slots, 2))
    a, b = f.leader.setpoints(f), f.leader.setpoints(f)
    assert torch.equal(a, b)


def test_mixture_picks_each_leader_by_weight_per_episode():
    only = _commands("mixture", leader_mixture={"straight_speed": 1.0, "random": 0.0}, b=8)
    assert torch.equal(only, _commands("straight_speed", b=8))
    sc = ScenarioConfig(leader="mixture", leader_mixture=(("orbit", 1.0), ("straight_speed", 3.0)), max_steps=10)
    f = Flock(4000, scenario=sc, seed=0)
    f.reset()
    orbit = (f.leader_command[:, 0] > 0.3).double().mean()
    assert abs(float(orbit) - 0.25) < 0.03
    picks = f.leader._pick.clone()
    f.reset()
    assert not torch.equal(picks, f.leader._pick)  # drawn again at each reset


def test_suite_leaders_are_registered_and_fly_within_the_bounds():
    sim = SimConfig()
    assert LEADER_SUITE[0] == "random" and len(LEADER_SUITE) >= 6
    for name in LEADER_SUITE:
        assert name in LEADERS
        cmd = _commands(name, b=4)
        assert float(cmd[..., 0].abs().max()) <= sim.roll_bound + 1e-6
        assert float(cmd[..., 1].min()) >= sim.v_min - 1e-6 and float(cmd[..., 1].max()) <= sim.v_max + 1e-6


def test_jsbsim_suite_leader_flies_the_highfi_roll_program():
    steps = 210
    cmd = _commands("jsbsim", b=3, steps=steps)
    ref = leader_setpoints(HighFiConfig(), SimConfig(), steps, seed=0)
    np.testing.assert_allclose(cmd[:, 0, 0].numpy(), ref[:, 0], atol=1e-6)
    # Speeds: one random setpoint per 25 s segment, like the JSBSim flight's leader.
    speed = cmd[:, 0, 1].numpy()
    assert len(np.unique(speed[:25])) == 1 and len(np.unique(speed)) == math.ceil(steps / 25)


@pytest.mark.parametrize(
    "overrides, field",
    [
        ({"leader_mixture": {"random": -1.0, "path": 1.0}}, "leader_mixture"),
        ({"leader_mixture": {"random": 0.0, "path": 0.0}}, "leader_mixture"),
        ({"leader_mixture": {"random": math.nan}}, "leader_mixture"),
        ({"leader_mixture": ()}, "leader_mixture"),
        ({"path_segment_min": 0}, "path_segment_min"),
        ({"path_segment_min": 10, "path_segment_max": 5}, "path_segment_max"),
        ({"path_straight_prob": 1.5}, "path_straight_prob"),
        ({"path_min_bank": 0.3, "path_max_bank": 0.2}, "path_min_bank"),
    ],
)
def test_bad_leader_settings_name_the_field(overrides, field):
    with pytest.raises(ConfigError, match=field):
        ScenarioConfig(**overrides)


@pytest.mark.parametrize(
    "overrides, field",
    [
        ({"leader": "path", "path_max_bank": 0.6}, "path_max_bank"),  # beyond r_bd = pi/6
        ({"leader": "path", "path_speed_min": 10.0}, "path_speed_min"),  # below v_min
        ({"leader": "path", "path_speed_max": 19.0}, "path_speed_max"),  # above v_max
        ({"leader": "nope"}, "ScenarioConfig.leader"),
        ({"leader": "mixture", "leader_mixture": {"nope": 1.0}}, "leader_mixture"),
        ({"leader": "mixture", "leader_mixture": {"mixture": 1.0}}, "leader_mixture"),
    ],
)
def test_bad_leaders_are_refused_when_the_flock_is_built(overrides, field):
    with pytest.raises(ConfigError, match=field):
        Flock(2, scenario=ScenarioConfig(**overrides))


def test_bad_leader_input_exits_2_with_one_line(capsys, tmp_path):
    assert main(["evaluate", "--controller", "rule", "--leader", "nope", "--episodes", "1", "--steps", "2"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--leader" in err[0]
    args = ["train", "--preset", "smoke", "--out", str(tmp_path / "r"), "--no-progress"]
    assert main([*args, "--set", "leader_mixture={'random': -1}"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "leader_mixture" in err[0]
    assert main([*args, "--set", "leader=path", "--set", "path_max_bank=1.0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "path_max_bank" in err[0]


def test_mixture_survives_a_json_round_trip():
    sc = ScenarioConfig(leader="mixture", leader_mixture={"random": 0.25, "path": 0.75})
    back = scenario_config_from_json(json_round_trip(dataclasses.asdict(sc)))
    assert back == sc and back.leader_mixture == (("random", 0.25), ("path", 0.75))


def json_round_trip(d):
    import json

    return json.loads(json.dumps(d))


# --- the leader-setpoint convention (eq. 2's s_6^e and s_9^e) -------------------------------------


@pytest.mark.parametrize("compile, leader", [(False, "random"), (False, "mixture"), (True, "mixture")])
def test_followers_see_the_setpoint_the_leader_is_about_to_fly(compile, leader):
    sc = ScenarioConfig(leader=leader, max_followers=5, max_steps=40)
    env = FlockEnv(6, SimConfig(), sc, seed=1, compile=compile)
    obs = env.reset(join_step=torch.tensor(join_schedule(3, 2, 10)))
    for _ in range(30):
        shown = obs.s_e[..., [5, 8]].clone()  # [B, N, 2]
        res = env.step(zero_controller(obs))
        flown = env.flock.leader_setpoint  # [B, 2] what the leader flew during this step
        m = res.acted
        torch.testing.assert_close(shown[m], flown[:, None].expand_as(shown)[m])
        obs = res.obs


def test_flown_convention_shows_the_setpoint_just_flown_and_flies_the_same_flight():
    sc = ScenarioConfig(leader="random", max_followers=4, max_steps=30)
    envs = {c: FlockEnv(5, SimConfig(leader_setpoint_obs=c), sc, seed=2) for c in ("coming", "flown")}
    obs = {c: e.reset() for c, e in envs.items()}
    act = rule_controller()
    for _ in range(25):
        a = act(obs["coming"])  # the same actions in both (the rule controller reads phi_l, not s_6^e)
        for c, e in envs.items():
            res = e.step(a)
            obs[c] = res.obs
        flown = envs["flown"].flock.leader_setpoint
        m = obs["flown"].ego_mask
        torch.testing.assert_close(obs["flown"].s_e[..., [5, 8]][m], flown[:, None].expand(-1, 4, -1)[m])
        # The flight itself does not depend on what the followers are shown.
        torch.testing.assert_close(envs["coming"].flock.state, envs["flown"].flock.state)
        torch.testing.assert_close(obs["coming"].s_e[..., :5], obs["flown"].s_e[..., :5])


def test_shipped_policy_files_keep_the_convention_they_were_trained_with():
    pol = load_policy("semp")
    expected = "coming" if "leader_setpoint_obs" in json_meta_sim("semp") else "flown"
    assert pol.sim.leader_setpoint_obs == expected


def json_meta_sim(name):
    import json

    from safetensors import safe_open

    from fwflock.eval.policy import resolve

    with safe_open(str(resolve(name)), framework="pt") as fh:
        return json.loads(fh.metadata()["sim"])


def test_highfi_observation_follows_the_policy_convention():
    pytest.importorskip("jsbsim")
    from fwflock.highfi.flight import fly_highfi

    cfg = HighFiConfig(followers=2, duration=30.0)
    sched = leader_setpoints(cfg, SimConfig(), 30, seed=0)
    for conv, lag in (("coming", 0), ("flown", 1)):
        seen = []

        def actor(s_e, s_o, mask, seen=seen):
            seen.append(s_e[0, [5, 8]].clone())
            return torch.zeros(1, 2)

        fly_highfi(actor, cfg, SimConfig(leader_setpoint_obs=conv), seed=0)
        shown = torch.stack(seen[::2]).numpy()  # two followers per step, the same leader setpoints
        np.testing.assert_allclose(shown[lag:], sched[: 30 - lag], atol=1e-5)


# --- evaluation behind any leader ----------------------------------------------------------------


def test_evaluation_metrics_recomputed_from_a_recorded_flight():
    sc = ScenarioConfig(min_followers=5, max_followers=5, max_steps=40, leader="s_turns")
    res = evaluate_policy(rule_controller(), 5, episodes=1, steps=40, seed=7, leader="s_turns")
    flight = fly(FlockEnv(1, SimConfig(), sc, seed=7), rule_controller(), 40)
    rho = flight.rho()[1:]  # after each step, as the rewards are
    assert float(res.mean_rho[0]) == pytest.approx(float(np.nanmean(rho)), rel=1e-5)
    inside = ((rho >= 40) & (rho <= 65)).mean()
    assert float(res.annulus_fraction[0]) == pytest.approx(float(inside), abs=1e-9)
    assert float(res.reward[0]) == pytest.approx(float(flight.reward.mean()), rel=1e-5)


def test_evaluate_cli_runs_the_leader_suite(tmp_path, capsys):
    out = tmp_path / "suite.json"
    code = main(
        [
            "evaluate",
            "--controller",
            "rule",
            "--leader",
            "suite",
            "--followers",
            "3",
            "--episodes",
            "2",
            "--steps",
            "5",
            "--json",
            str(out),
        ]
    )
    assert code == 0
    import json

    rows = json.loads(out.read_text())["results"]
    assert [r["leader"] for r in rows] == list(LEADER_SUITE)
    for r in rows:
        for k in ("reward", "collision_rate", "pair_collision_rate", "mean_rho", "annulus_fraction"):
            assert math.isfinite(r[f"{k}_mean"])


def test_compare_prints_every_policy_side_by_side(tmp_path, capsys):
    code = main(
        [
            "compare",
            "--checkpoint",
            "rule",
            "semp",
            "--leader",
            "random",
            "orbit",
            "--followers",
            "3",
            "--episodes",
            "2",
            "--steps",
            "5",
            "--json",
            str(tmp_path / "c.json"),
        ]
    )
    assert code == 0
    out = capsys.readouterr()
    assert "| leader | n | rule | semp |" in out.out and "| orbit | 3 |" in out.out
    assert "4/4" in out.err  # the progress bar, over 2 policies x 2 leaders x 1 n, on stderr
    quiet = ["compare", "--checkpoint", "rule", "--leader", "orbit", "--followers", "3", "--episodes", "1"]
    assert main([*quiet, "--steps", "2", "--no-progress"]) == 0 and capsys.readouterr().err == ""


def test_output_paths_that_cannot_be_written_exit_2(capsys):
    for path in ("/proc/x.json", "/etc"):
        assert main(["evaluate", "--controller", "zero", "--episodes", "1", "--steps", "1", "--json", path]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "--json" in err[0]


def test_make_leader_builds_from_configs_or_arguments():
    assert isinstance(make_leader("path"), PathLeader)
    sched = make_leader("schedule", roll=[(0, 0.1)], speed=14.0)
    f = Flock(2, scenario=ScenarioConfig(max_steps=5), leader=sched, seed=0)
    f.reset()
    torch.testing.assert_close(f.leader_command, torch.tensor([[0.1, 14.0]] * 2))
