"""The separation shield and the radio-link model (fwflock.safety)."""

import json
import math

import pytest
import torch

from fwflock.cli import main
from fwflock.config import REACTS, ConfigError, LinkConfig, ScenarioConfig, ShieldConfig, SimConfig
from fwflock.eval.evaluate import evaluate_policy
from fwflock.mdp.env import FlockEnv
from fwflock.mdp.observation import Observation, observe_received, others_index
from fwflock.safety.links import Links
from fwflock.safety.shield import Shield, relative_drift

SIM = SimConfig()


def _pair(other, phi=0.0, v=15.0):
    """One ego (in its own frame) and one other follower ``other = (x, y, dpsi, phi_j, v_j)``."""
    s_e = torch.zeros(1, 1, 9)
    s_e[..., 3], s_e[..., 6] = phi, v
    s_o = torch.tensor(other, dtype=torch.float32).view(1, 1, 1, 5)
    return Observation(s_e, s_o, torch.ones(1, 1, 1, dtype=torch.bool), torch.ones(1, 1, dtype=torch.bool))


def _approach(obs, action=(0.0, 0.0)):
    return float(Shield(SIM).closest_approach(obs, torch.tensor(action).view(1, 1, 1, 2))[0, 0, 0])


def test_closest_approach_head_on_crossing_and_parallel():
    # Samples every 0.25 s over 4 s; straight flight is integrated exactly.
    # Head-on from 100 m at 15 + 15 m/s: |100 - 30 t| is smallest at t = 3.25 s: 2.5 m.
    assert _approach(_pair((100.0, 0.0, math.pi, 0.0, 15.0))) == pytest.approx(2.5, abs=1e-3)
    # Crossing at right angles, both reaching (50, 0) at t = 3.33 s: sqrt(2) |50 - 15 t| at t = 3.25 s.
    assert _approach(_pair((50.0, -50.0, math.pi / 2, 0.0, 15.0))) == pytest.approx(math.sqrt(2) * 1.25, abs=1e-3)
    # Side by side, same heading and speed: 30 m all along.
    assert _approach(_pair((0.0, 30.0, 0.0, 0.0, 15.0))) == pytest.approx(30.0, abs=1e-4)
    # 20 m ahead and 1 m/s slower: the gap shrinks from 20 to 20 - 4 = 16 m over the horizon (each
    # holds its airspeed, so eq. (1)'s airspeed lag is not involved).
    assert _approach(_pair((20.0, 0.0, 0.0, 0.0, 14.0))) == pytest.approx(16.0, abs=1e-3)


def test_closest_approach_turning_on_one_circle_under_eq1():
    # Both at 20 deg of bank (held), 15 m/s: they fly one circle of radius v^2 / (g tan phi),
    # clockwise (eq. 1: dpsi/dt = -(g / v) tan phi); the one ahead by theta stays 2 R sin(theta / 2) away.
    phi, v, theta = math.radians(20), 15.0, 0.6
    r = v * v / (SIM.g * math.tan(phi))
    other = (r * math.sin(theta), -r + r * math.cos(theta), -theta, phi, v)
    assert _approach(_pair(other, phi=phi, v=v)) == pytest.approx(2 * r * math.sin(theta / 2), rel=1e-4)


def test_the_shield_turns_away_head_on_and_stays_silent_far_apart():
    sh = Shield(SIM)
    head_on = _pair((60.0, 0.0, math.pi, 0.0, 15.0))
    a = torch.zeros(1, 1, 2)
    out, over = sh(head_on, a)
    assert bool(over[0, 0]) and not torch.equal(out, a)
    bound = torch.tensor([SIM.max_roll_action, SIM.max_speed_action])
    assert (out.abs() <= bound + 1e-7).all()  # within the action box
    assert _approach(head_on, tuple(out[0, 0].tolist())) > _approach(head_on)  # and it opens the gap
    far = _pair((1000.0, 0.0, math.pi, 0.0, 15.0))
    out, over = sh(far, a)
    assert not bool(over[0, 0]) and torch.equal(out, a) and sh.interventions == 1 and sh.decisions == 2


def test_stale_states_widen_the_prediction_and_nearest_turns_the_least():
    head_on = _pair((60.0, 8.0, math.pi, 0.0, 15.0))
    a = torch.zeros(1, 1, 1, 2)
    fresh, old = torch.zeros(1, 1, 1), torch.ones(1, 1, 1)
    hold, wide = Shield(SIM), Shield(SIM, ShieldConfig(stale_levels=3))
    # With fresh states the hypotheses are all "it holds": the same prediction.
    same = float(hold.closest_approach(head_on, a, fresh))
    assert float(wide.closest_approach(head_on, a, fresh)) == pytest.approx(same)
    # A step-old state: the other may have turned either way since, so the closest hypothesis is nearer;
    # every step of age also takes stale_margin off.
    base = float(hold.closest_approach(head_on, a, fresh))
    assert float(hold.closest_approach(head_on, a, old)) == pytest.approx(base - 2.0, abs=1e-4)
    assert float(wide.closest_approach(head_on, a, old)) < base - 2.0 - 1.0
    # Head-on from 120 m, the policy drifting left, the other holding (react off): the shield turns
    # left, the least change from the policy's action.
    ahead, drift = _pair((120.0, 0.0, math.pi, 0.0, 15.0)), torch.tensor([[[-0.05, 0.0]]])
    assert float(Shield(SIM, ShieldConfig(react="off"))(ahead, drift)[0][0, 0, 0]) == pytest.approx(
        -SIM.max_roll_action
    )
    with pytest.raises(ConfigError, match=r"ShieldConfig\.stale_levels"):
        ShieldConfig(stale_levels=0)


def test_react_doubts_the_others_coming_action_and_its_manoeuvre_is_the_best_worst_case():
    a = torch.zeros(1, 1, 1, 2)
    fresh, old = torch.zeros(1, 1, 1), torch.ones(1, 1, 1)
    react = Shield(SIM, ShieldConfig(react="fallback"))
    step_old = Shield(SIM, ShieldConfig(stale_levels=3, stale_margin=0.0))
    for other in [(60.0, 8.0, math.pi, 0.0, 15.0), (40.0, -40.0, math.pi / 2, 0.1, 13.0), (0.0, 25.0, 0.3, 0.0, 16.0)]:
        obs = _pair(other)
        # The coming action is one step of doubt: the same hypotheses as a step-old state (no margin).
        got = float(react.closest_approach(obs, a, fresh, react=True))
        assert got == pytest.approx(float(step_old.closest_approach(obs, a, old)), abs=1e-5)
        # Holding is one of the hypotheses, so doubting never predicts more room.
        assert got <= float(react.closest_approach(obs, a, fresh)) + 1e-6
    # Crossing from 30 m: no candidate keeps 8 m whatever the other does. The manoeuvre flown has the
    # widest separation against the other's worst reply (7.8 m); without react the one chosen against
    # the other holding, which its worst reply brings to 7.2 m.
    close, zero = _pair((30.0, -10.0, 2.0, 0.0, 15.0)), torch.zeros(1, 1, 2)
    out, over = react(close, zero)
    cands = torch.cat((torch.zeros(1, 2), react.grid))
    worst = react.closest_approach(close, cands.view(1, 1, -1, 2), react=True)[0, 0]
    assert bool(over[0, 0]) and float(worst.max()) < 8.0
    flown = react.closest_approach(close, out.view(1, 1, 1, 2), react=True)[0, 0, 0]
    assert float(flown) == pytest.approx(float(worst.max()))
    held = Shield(SIM, ShieldConfig(react="off"))(close, zero)[0]
    assert float(react.closest_approach(close, held.view(1, 1, 1, 2), react=True)) < float(flown) - 0.3
    # Side by side 15 m apart: holding, they stay 15 m apart; the other may turn in (4.5 m), which
    # only `always` acts on before it happens.
    beside = _pair((0.0, 15.0, 0.0, 0.0, 15.0))
    takes_over = [bool(Shield(SIM, ShieldConfig(react=r))(beside, zero)[1][0, 0]) for r in REACTS]
    assert takes_over == [r == "always" for r in REACTS]
    with pytest.raises(ConfigError, match=r"ShieldConfig\.react"):
        ShieldConfig(react="sometimes")


def test_ground_tracks_see_a_gust_that_air_tracks_miss_and_a_common_wind_changes_nothing():
    """Two followers 30 m apart on parallel air tracks: the other drifts towards the ego at 7 m/s (a
    gust only it flies in), so their ground tracks close to 2 m at the 4 s horizon. Eq. (1) alone (no drift, zero
    drift, or a wind common to both) predicts 30 m."""
    beside = _pair((0.0, 30.0, 0.0, 0.0, 15.0))
    a = torch.zeros(1, 1, 1, 2)
    exact = Shield(SIM, ShieldConfig(drift_error=0.0))
    air = float(exact.closest_approach(beside, a))
    assert air == pytest.approx(30.0, abs=1e-4)
    # One flock of two followers, heading 0.3 rad in the world; row 0 of ego 0 is slot 1.
    psi = torch.tensor([[0.3, 0.3]])
    common = relative_drift(torch.tensor([[[6.0, -8.0], [6.0, -8.0]]]), psi)
    assert torch.equal(common, torch.zeros(1, 2, 1, 2))
    assert float(exact.closest_approach(beside, a, drift=common[:, :1])) == air
    gust = torch.tensor([[[[0.0, -7.0]]]])  # in the ego's frame: from its left (+y) towards it
    assert float(exact.closest_approach(beside, a, drift=gust)) == pytest.approx(2.0, abs=1e-3)  # 30 - 7 * 4
    assert float(Shield(SIM, ShieldConfig(ground=False)).closest_approach(beside, a, drift=gust)) == air
    out, over = Shield(SIM)(beside, a[:, :, 0], drift=gust)
    assert bool(over[0, 0]) and out[0, 0, 0] > 0  # it turns right, away (eq. 1: a positive roll turns clockwise)
    # The drift's error grows the margin: 30 m held, less 1 m/s over the 4 s horizon.
    assert float(Shield(SIM).closest_approach(beside, a, drift=common[:, :1])) == pytest.approx(26.0, abs=1e-4)
    # relative_drift rotates the world difference into each ego's frame as eq. (3) rotates positions.
    turned = relative_drift(torch.tensor([[[0.0, 0.0], [1.0, 0.0]]]), torch.tensor([[math.pi / 2, 0.0]]))
    assert torch.allclose(turned[0, 0, 0], torch.tensor([0.0, -1.0]), atol=1e-6)
    assert torch.allclose(turned[0, 1, 0], torch.tensor([-1.0, 0.0]), atol=1e-6)


def test_shielded_actions_stay_in_the_box_for_random_squads():
    env = FlockEnv(16, SIM, ScenarioConfig(min_followers=8, max_followers=8, init_radius_min=5, init_radius_max=40),
                   seed=3)  # fmt: skip
    obs = env.reset()
    a = (torch.rand(16, 8, 2) * 2 - 1) * torch.tensor([SIM.max_roll_action, SIM.max_speed_action]) * 1.0
    out, over = Shield(SIM)(obs, a)
    assert over.any()
    assert (out[..., 0].abs() <= SIM.max_roll_action + 1e-7).all() and (out[..., 1].abs() <= 1.0 + 1e-7).all()
    assert torch.equal(out[~over], a[~over])


def test_perfect_links_give_the_papers_observation_exactly():
    env = FlockEnv(4, SIM, ScenarioConfig(min_followers=5, max_followers=5), seed=1)
    env.reset()
    f = env.flock
    n = f.active.shape[1]
    ref = env.observe()
    got = observe_received(
        f.follower_state, f.leader_state[:, None].expand(-1, n, -1), f.leader_command[:, None].expand(-1, n, -1),
        f.follower_state[:, None].expand(-1, n, -1, -1), f.active,
    )  # fmt: skip
    for a, b in zip(ref, got):
        assert torch.equal(a, b)
    links = Links(LinkConfig(), seed=0)
    links.reset(f)
    for a, b in zip(ref, links.observe(f)):
        assert torch.equal(a, b)


def _fly(cfg, steps=8, seed=0):
    env = FlockEnv(2, SIM, ScenarioConfig(min_followers=4, max_followers=4), seed=5)
    env.reset()
    links = Links(cfg, seed=seed)
    links.reset(env.flock)
    links.observe(env.flock)  # the first decision, at the reset, as every caller does
    truth, got, ages = [env.flock.state.clone()], [], []
    for _ in range(steps):
        env.step(torch.zeros(2, 4, 2))
        truth.append(env.flock.state.clone())
        links.observe(env.flock)
        got.append(links.recv[..., :6].clone())
        ages.append(links.age.clone())
    return truth, got, ages


def test_sent_intent_makes_dead_reckoning_exact_without_disturbances():
    """A follower's packet carries the setpoints it chose when it left; flying them across a 1-step
    delay recovers the present exactly when eq. (1) has no disturbance. Holding roll does not."""
    sim = SimConfig(noise_xy=0.0, noise_psi=0.0, leader_noise=False)
    gen = torch.Generator().manual_seed(3)
    errs = {}
    for intent in (False, True):
        env = FlockEnv(2, sim, ScenarioConfig(min_followers=4, max_followers=4), seed=5)
        env.reset()
        links = Links(LinkConfig(delay=1, intent=intent), seed=0)
        links.reset(env.flock)
        links.deliver(env.flock)  # the first decision, at the reset
        worst = 0.0
        for _ in range(6):
            a = (torch.rand(2, 4, 2, generator=gen) * 2 - 1) * torch.tensor([sim.max_roll_action, sim.max_speed_action])
            env.step(a)
            links.deliver(env.flock)
            seen = links._view[:, :, 1:, :2]  # [B, receivers, senders, xy]
            true = env.flock.state[:, 1:, :2][:, None]
            off = ~torch.eye(4, dtype=torch.bool)[None, :, :, None].expand_as(seen)
            worst = max(worst, float((seen - true).abs()[off].max()))
        errs[intent] = worst
        assert (links.others_age() == (0 if intent else 1)).all()  # steps the shield has to guess
    assert errs[True] < 1e-3 < 0.1 < errs[False]


def test_the_first_view_is_the_pre_flight_exchange_and_a_lost_first_packet_has_no_intent():
    """At the reset every follower sees the squad as it is (not a delay's flight ahead of it). If the
    first packet sent in flight is lost, the held exchange carries no intent: the shield has to
    guess that step, and dead reckoning flies the held roll and airspeed."""
    env = FlockEnv(3, SIM, ScenarioConfig(min_followers=5, max_followers=5), seed=2)
    env.reset()
    links = Links(LinkConfig(delay=1, loss=0.5), seed=4)
    links.reset(env.flock)
    first = links.observe(env.flock)
    ref = env.observe()
    torch.testing.assert_close(first.s_o, ref.s_o)
    torch.testing.assert_close(first.s_e, ref.s_e)
    assert (links.others_age() == 0).all()
    env.step(torch.zeros(3, 5, 2))
    links.observe(env.flock)
    age = links.age[:, :, 1:]
    assert set(age.unique().tolist()) == {1}  # sent at the reset or at step 0: one step old either way
    n = 5
    held = ~links.intent_known[:, :, 1:]  # lost: the pre-flight exchange is still what it holds
    assert held.any() and (~held).any()
    rows = torch.arange(n)[:, None].expand(n, n - 1)
    held_o = held[:, rows, others_index(n)]
    assert (links.others_age()[held_o] == 1).all() and (links.others_age()[~held_o] == 0).all()


def test_a_delayed_link_delivers_the_state_sent_delay_steps_before():
    truth, got, ages = _fly(LinkConfig(delay=2, dead_reckoning=False))
    assert all(torch.equal(got[0][:, i], truth[0]) for i in range(4))  # the pre-flight exchange ...
    assert (ages[0] == 1).all()  # ... one step old at step 1, not the link's 2
    for t in range(2, 8):  # got[t - 1] is what arrived at step t
        for i in range(4):
            assert torch.equal(got[t - 1][:, i], truth[t - 2])  # every sender, to every receiver
        assert (ages[t - 1] == 2).all()


def test_a_lost_packet_holds_the_last_value_and_the_losses_follow_the_seed():
    cfg = LinkConfig(loss=0.4, dead_reckoning=False)
    truth, got, ages = _fly(cfg, steps=12)
    again = _fly(cfg, steps=12)[1]
    assert all(torch.equal(a, b) for a, b in zip(got, again))  # same seed, same packets
    other = _fly(cfg, steps=12, seed=1)[1]
    assert not all(torch.equal(a, b) for a, b in zip(got, other))
    held = fresh = 0
    for t in range(1, 12):
        now, before = got[t], got[t - 1]
        arrived = (now == truth[t + 1][:, None]).all(-1)  # [B, N, 1+N]
        kept = (now == before).all(-1)
        assert (arrived | kept).all()  # each link has either the new packet or the last value
        held += int((kept & ~arrived & (ages[t] > 0)).sum())
        fresh += int(arrived.sum())
        assert torch.equal(ages[t] == 0, arrived & ~(kept & (ages[t] > 0)))
    assert held > 0 and fresh > 0
    rate = held / (held + fresh)
    assert 0.25 < rate < 0.55  # about the 40 % asked for


def test_dead_reckoning_carries_a_delayed_state_to_the_present():
    env = FlockEnv(2, SIM, ScenarioConfig(min_followers=4, max_followers=4), seed=5)
    env.reset()
    raw, dr = Links(LinkConfig(delay=1, dead_reckoning=False)), Links(LinkConfig(delay=1))
    raw.reset(env.flock)
    dr.reset(env.flock)
    raw.deliver(env.flock)
    dr.deliver(env.flock)
    errs = []
    for _ in range(8):
        env.step(torch.zeros(2, 4, 2))
        ref = env.observe()
        e_raw = (raw.observe(env.flock).s_o - ref.s_o)[..., :2].norm(dim=-1).mean()
        e_dr = (dr.observe(env.flock).s_o - ref.s_o)[..., :2].norm(dim=-1).mean()
        errs.append((float(e_raw), float(e_dr)))
    assert all(d < 0.2 * r for r, d in errs[1:])  # 1 s stale: ~15 m off, carried forward: within ~1 m


def test_the_shield_brings_a_close_squad_to_no_collisions_at_small_cost():
    from fwflock.eval.policy import load_policy

    pol = load_policy("semp")
    kw = dict(episodes=40, steps=120, seed=77, sim=pol.sim, scenario=ScenarioConfig(init_radius_min=20))
    free = evaluate_policy(pol.actor, 12, **kw)
    safe = evaluate_policy(pol.actor, 12, shield=ShieldConfig(), **kw)
    assert float(free.collision_rate.mean()) > 0 and float(safe.collision_rate.mean()) == 0.0
    assert float(safe.shield_rate.mean()) > 0
    assert float(safe.reward.mean()) > float(free.reward.mean()) * 1.05  # rewards are negative: within 5 %


def test_in_gusts_ground_tracks_keep_a_close_squad_apart_where_air_tracks_do_not():
    """Differential gusts (2 m/s per UAV, on up to 10 m/s of wind) move each follower off its air
    track; the shield on ground tracks (each follower's drift over the last step) sees it coming."""
    from fwflock.eval.policy import load_policy

    pol = load_policy("semp")
    sc = ScenarioConfig(init_radius_min=20, wind_max=10.0, gust_sigma=2.0)
    kw = dict(episodes=40, steps=120, seed=77, sim=pol.sim, scenario=sc)
    free = float(evaluate_policy(pol.actor, 12, **kw).collision_rate.mean())
    air = float(evaluate_policy(pol.actor, 12, shield=ShieldConfig(ground=False), **kw).collision_rate.mean())
    ground = float(evaluate_policy(pol.actor, 12, shield=ShieldConfig(), **kw).collision_rate.mean())
    assert ground < air / 5 and air <= free and free > 0


def test_collision_events_are_the_pair_collisions_counted():
    from collections import Counter

    from fwflock.eval.policy import load_policy

    pol = load_policy("semp")
    n, steps = 12, 60
    kw = dict(episodes=20, steps=steps, seed=77, sim=pol.sim, scenario=ScenarioConfig(init_radius_min=20))
    found = []
    res = evaluate_policy(pol.actor, n, links=LinkConfig(delay=1, loss=0.1, commands=False), events=found, **kw)
    assert found, "this close squad collides without the shield"
    per_flock = Counter(e.flock for e in found)
    pairs = steps * n * (n - 1) // 2
    for b in range(20):
        assert per_flock[b] == round(float(res.pair_collision_rate[b]) * pairs / 100)
    for e in found:
        assert e.distance < 2.0 and 0 <= e.pair[0] < e.pair[1] < n and 0 <= e.step < steps
        assert e.shielded == (False, False) and e.age is not None and min(e.age) >= 1  # delay 1: never fresher
    perfect = []
    evaluate_policy(pol.actor, n, shield=ShieldConfig(), events=perfect, **kw)
    assert all(e.age is None for e in perfect)


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--delay", "-1"], "LinkConfig.delay"),
        (["--loss", "1.5"], "LinkConfig.loss"),
        (["--loss", "nan"], "LinkConfig.loss"),
        (["--position-noise", "-2"], "LinkConfig.position_noise"),
        (["--shield", "--shield-margin", "nan"], "ShieldConfig.margin"),
        (["--shield", "--shield-horizon", "0"], "ShieldConfig.horizon"),
        (["--shield", "--shield-drift-error", "-1"], "ShieldConfig.drift_error"),
    ],
)
def test_bad_link_and_shield_settings_exit_2(args, needle, capsys):
    assert main(["evaluate", "--controller", "rule", "--followers", "4", "--episodes", "2", "--steps", "3", *args]) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and len(err.splitlines()) == 1
    with pytest.raises(ConfigError):
        ShieldConfig(margin=-1.0)


def test_robustness_writes_its_grid(tmp_path, capsys):
    out = tmp_path / "rb"
    args = ["robustness", "--checkpoint", "rule", "--followers", "4", "--delays", "0", "1", "--losses", "0", "0.3"]
    args += ["--episodes", "3", "--steps", "20", "--workers", "1", "--no-progress", "--out", str(out), "--commands"]
    assert main(args) == 0
    doc = json.loads((out / "robustness.json").read_text())
    assert doc["commands"] and "the station's commands" in (out / "robustness.md").read_text()
    cells = {(r["delay"], r["loss"], r["shielded"]) for r in doc["rows"]}
    assert len(doc["rows"]) == 8 and len(cells) == 8
    assert (out / "collision_heatmap.png").stat().st_size > 10_000
    assert "| rule | on | random | 4 |" in (out / "robustness.md").read_text()
    assert main(["robustness", "--checkpoint", "rule", "--delays", "-1", "--out", str(tmp_path / "x")]) == 2


def test_jsbsim_flights_take_the_links_and_the_shield(tmp_path):
    pytest.importorskip("jsbsim", reason="needs JSBSim: pip install 'fwflock[highfi]'")
    from fwflock.config import HighFiConfig
    from fwflock.highfi.run import run_flight

    cfg = HighFiConfig(followers=3, duration=20.0)
    perfect = run_flight("rule", tmp_path / "a", cfg, seed=2)
    linked = run_flight("rule", tmp_path / "b", cfg, seed=2, shield=ShieldConfig(), links=LinkConfig(delay=1, loss=0.3))
    assert linked["links"]["delay"] == 1 and 0.0 <= linked["shield_rate"] <= 1.0 and perfect["shield_rate"] == 0.0
    assert linked["mean_rho"] != perfect["mean_rho"] and math.isfinite(linked["reward"])


def test_station_commands_show_the_leader_setpoints_as_flown_and_a_lost_copy_holds_the_last():
    """With ``commands`` each follower has the leader's setpoints as they are flown, not a delay late
    (across a one-step delay without disturbances it then sees the leader exactly); each copy is
    lost as the links' seed says, and a lost one holds the last command received."""
    sim = SimConfig(noise_xy=0.0, noise_psi=0.0, leader_noise=False)
    sc = ScenarioConfig(min_followers=3, max_followers=3, leader="s_turns")
    setpoints = [5, 8]  # s_6^e, s_9^e: the leader's roll and airspeed setpoints
    seen = {}
    for commands in (False, True):
        env = FlockEnv(2, sim, sc, seed=2)
        env.reset()
        links = Links(LinkConfig(delay=1, commands=commands), seed=0)
        links.reset(env.flock)
        links.observe(env.flock)
        lag = off = 0.0
        for _ in range(40):
            env.step(torch.zeros(2, 3, 2))
            got, ref = links.observe(env.flock), env.observe()
            lag = max(lag, float((got.s_e[..., setpoints] - ref.s_e[..., setpoints]).abs().max()))
            off = max(off, float((got.s_e[..., :3] - ref.s_e[..., :3]).abs().max()))
        seen[commands] = lag, off
    assert seen[True][0] == 0.0 and seen[True][1] < 1e-3
    # without: the leader's state is as exact (a step reckoned on its packet's setpoints), but its
    # setpoints arrive a step late, at each of the S-turns' reversals
    assert seen[False][0] > 0.05 and seen[False][1] < 1e-3

    env = FlockEnv(2, sim, sc, seed=2)
    env.reset()
    b, n = 2, 3
    links = Links(LinkConfig(delay=1, loss=0.5, commands=True), seed=4)
    draws = torch.Generator().manual_seed(4)  # the links' draws, in their order: packets, then the copies
    links.reset(env.flock)
    held, expect = 0, links.recv_cmd.clone()
    for _ in range(40):
        env.step(torch.zeros(b, n, 2))
        torch.rand(b, n, 1 + n, generator=draws)
        lost = torch.rand(b, n, generator=draws) < 0.5
        links.observe(env.flock)
        expect = torch.where(lost[..., None], expect, env.flock.leader_command[:, None])
        held += int((lost & (expect != env.flock.leader_command[:, None]).any(-1)).sum())
        assert torch.equal(links.recv_cmd, expect)
    assert held > 0  # some lost copies left an old command in place
