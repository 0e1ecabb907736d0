import math

import pytest
import torch

from fwflock.config import ScenarioConfig, SimConfig
from fwflock.mdp.env import FlockEnv
from fwflock.sim.flock import NEVER, Flock
from fwflock.sim.kinematics import PHI, PSI, V
from fwflock.sim.leaders import LEADERS, Leader, ScheduleLeader, register_leader
from fwflock.sim.scenarios import join_schedule


def _rollout(seed, steps=15, b=8):
    env = FlockEnv(b, seed=seed)
    env.reset()
    g = torch.Generator().manual_seed(123)
    out = []
    for _ in range(steps):
        a = (torch.rand(b, env.n_slots, 2, generator=g) * 2 - 1) * env.flock.action_high
        r = env.step(a)
        out.append((env.flock.state.clone(), r.reward.total.clone(), r.obs.s_o.clone()))
    return out


def test_same_seed_identical_rollout():
    a, b = _rollout(3), _rollout(3)
    for (sa, ra, oa), (sb, rb, ob) in zip(a, b):
        assert torch.equal(sa, sb) and torch.equal(ra, rb) and torch.equal(oa, ob)
    c = _rollout(4)
    assert not torch.equal(a[-1][0], c[-1][0])


def test_n_followers_drawn_from_three_to_ten():
    f = Flock(4096, seed=0)
    f.reset()
    n = f.n_active
    assert int(n.min()) == 3 and int(n.max()) == 10
    counts = torch.bincount(n, minlength=11)[3:]
    assert bool((counts > 4096 / 8 * 0.8).all())  # roughly uniform
    # The active slots are the first n.
    assert torch.equal(f.active, torch.arange(10)[None] < n[:, None])


def test_initial_distribution():
    sc = ScenarioConfig()
    f = Flock(512, scenario=sc, seed=1)
    f.reset(n_followers=10)
    lead, fol = f.leader_state, f.follower_state
    rho = torch.linalg.vector_norm(fol[..., :2] - lead[:, None, :2], dim=-1)
    assert float(rho.min()) >= sc.init_radius_min - 1e-3 and float(rho.max()) <= sc.init_radius_max + 1e-3
    dpsi = torch.remainder(fol[..., PSI] - lead[:, None, PSI] + math.pi, 2 * math.pi) - math.pi
    assert float(dpsi.abs().max()) <= sc.init_heading_spread + 1e-5
    gap = torch.linalg.vector_norm(fol[:, :, None, :2] - fol[:, None, :, :2], dim=-1) + torch.eye(10) * 1e9
    assert float(gap.min()) >= sc.init_min_separation - 1e-3
    assert bool((fol[..., PHI] == 0).all())
    v = fol[..., V]
    assert float(v.min()) >= sc.init_speed_min and float(v.max()) <= sc.init_speed_max


def test_join_and_leave_masks():
    sc = ScenarioConfig(min_followers=1, max_followers=5)
    env = FlockEnv(2, scenario=sc, seed=0)
    join = torch.tensor([[0, 0, 3, 3, NEVER], [0, 5, 0, NEVER, NEVER]])
    leave = torch.tensor([[NEVER, 4, NEVER, 6, NEVER], [NEVER] * 5])
    env.reset(join_step=join, leave_step=leave)
    t = 0
    a = torch.zeros(2, 5, 2)
    expect_prev = env.active.clone()
    for t in range(1, 9):
        r = env.step(a)
        expect = (t >= join) & (t < leave)
        assert torch.equal(env.active, expect), t
        assert torch.equal(r.acted, expect_prev)
        assert torch.equal(r.joined, expect & ~expect_prev)
        assert torch.equal(r.left, expect_prev & ~expect)
        # Rewards only for the followers that acted; observation masks follow the squad.
        assert bool((r.reward.total[~r.acted] == 0).all())
        assert torch.equal(r.obs.ego_mask, expect)
        others = r.obs.s_o_mask
        assert int(others.sum()) == int((expect.sum(-1) * (expect.sum(-1) - 1)).sum())
        if r.joined.any():
            lead = env.flock.leader_state
            rho = torch.linalg.vector_norm(env.flock.follower_state[..., :2] - lead[:, None, :2], dim=-1)
            assert bool(((rho[r.joined] >= 99.9) & (rho[r.joined] <= 150.1)).all())
        expect_prev = expect


def test_fig5_squad_four_then_eight():
    sc = ScenarioConfig(min_followers=1, max_followers=8, max_steps=200)
    env = FlockEnv(1, scenario=sc, seed=0)
    env.reset(join_step=torch.tensor(join_schedule(4, 4, 100)))
    a = torch.zeros(1, 8, 2)
    counts = []
    for _ in range(200):
        counts.append(int(env.step(a).obs.ego_mask.sum()))
    assert counts[98] == 4 and counts[99] == 8 and counts[-1] == 8


def test_inactive_slots_may_hold_nan_actions():
    env = FlockEnv(2, scenario=ScenarioConfig(min_followers=2, max_followers=4), seed=0)
    env.reset(n_followers=torch.tensor([2, 4]))
    a = torch.zeros(2, 4, 2)
    a[0, 2:] = math.nan
    r = env.step(a)
    assert bool(torch.isfinite(r.reward.total).all())


def test_actions_clipped_into_box():
    env = FlockEnv(1, scenario=ScenarioConfig(min_followers=1, max_followers=1), seed=0)
    env.reset()
    phi0, v0 = float(env.flock.follower_state[0, 0, PHI]), float(env.flock.follower_state[0, 0, V])
    env.step(torch.tensor([[[1.0, 5.0]]]))
    sp = env.flock.setpoint[0, 1]
    assert float(sp[0]) == pytest.approx(phi0 + math.pi / 18)
    assert float(sp[1]) == pytest.approx(min(v0 + 1.0, 18.0))
    strict = FlockEnv(1, sim=SimConfig(clip_actions=False), scenario=ScenarioConfig(min_followers=1, max_followers=1))
    strict.reset()
    with pytest.raises(ValueError, match="clip_actions=False"):
        strict.step(torch.tensor([[[1.0, 0.0]]]))


def test_random_leader_setpoints_within_bounds():
    cfg = SimConfig()
    f = Flock(256, seed=0)
    f.reset()
    moved = []
    for _ in range(30):
        phi, v = f.leader_state[:, PHI].clone(), f.leader_state[:, V].clone()
        f.step(torch.zeros(256, 10, 2))
        sp = f.leader_setpoint  # flown during this step, chosen from the state before it
        assert float(sp[:, 0].abs().max()) <= cfg.roll_bound + 1e-6
        assert float(sp[:, 1].min()) >= cfg.v_min and float(sp[:, 1].max()) <= cfg.v_max
        # eqs. (4)-(5) at every step: the setpoints move at most pi/18 rad and 1 m/s from the state
        assert float((sp[:, 0] - phi).abs().max()) <= math.pi / 18 + 1e-6
        assert float((sp[:, 1] - v).abs().max()) <= 1.0 + 1e-5
        moved.append(float((sp[:, 0] - phi).abs().max()))
    assert min(moved) > 0.9 * math.pi / 18  # the bound is reached: uniform actions over the whole box


def test_schedule_leader_and_registry():
    leader = ScheduleLeader(roll=[(0, 0.0), (5, 0.3), (10, -0.2)], speed=14.0)
    sc = ScenarioConfig(min_followers=1, max_followers=1)
    f = Flock(1, scenario=sc, leader=leader, seed=0)
    f.reset()
    seen = []
    for _ in range(12):
        f.step(torch.zeros(1, 1, 2))
        seen.append(tuple(round(float(x), 4) for x in f.leader_setpoint[0]))
    assert seen[0] == (0.0, 14.0) and seen[5] == (0.3, 14.0) and seen[11] == (-0.2, 14.0)

    @register_leader("test_circle")
    class Circle(Leader):
        def setpoints(self, flock):
            return torch.tensor([[0.2, 15.0]]).expand(flock.batch_size, 2)

    try:
        f = Flock(2, scenario=ScenarioConfig(leader="test_circle"), seed=0)
        f.reset()
        f.step(torch.zeros(2, 10, 2))
        assert torch.allclose(f.leader_setpoint, torch.tensor([[0.2, 15.0]] * 2))
    finally:
        LEADERS.pop("test_circle")


def test_partial_reset_leaves_other_flocks_alone():
    env = FlockEnv(3, seed=0)
    env.reset()
    for _ in range(4):
        env.step(torch.zeros(3, 10, 2))
    before = env.flock.state.clone()
    env.reset(mask=torch.tensor([False, True, False]))
    assert torch.equal(env.flock.state[0], before[0]) and torch.equal(env.flock.state[2], before[2])
    assert not torch.equal(env.flock.state[1], before[1])
    assert env.flock.t.tolist() == [4, 0, 4]


def test_dynamics_randomization_draws_one_model_per_flock_per_episode():
    from fwflock.config import X8_DYNAMICS

    sc = ScenarioConfig(dynamics_randomization="x8")
    f = Flock(64, SimConfig(), sc, seed=4)
    assert Flock(2, SimConfig(), ScenarioConfig(), seed=4).dyn is None  # the default: SimConfig's model
    f.reset()
    first = f.dyn.clone()
    assert first.shape == (64, 1, 4)
    for j, (_, lo, hi) in enumerate(X8_DYNAMICS):
        assert bool(((first[..., j] >= lo) & (first[..., j] <= hi)).all()) and float(first[..., j].std()) > 0
    mask = torch.zeros(64, dtype=torch.bool)
    mask[:5] = True
    f.reset(mask)
    assert not torch.equal(f.dyn[:5], first[:5]) and torch.equal(f.dyn[5:], first[5:])  # redrawn at a reset only
    g = Flock(64, SimConfig(), sc, seed=4)
    g.reset()
    assert torch.equal(g.dyn, first)  # seeded


def test_a_known_wind_drifts_every_ground_track_by_wind_times_time():
    """Eq. (1) with wind: ground velocity = air velocity + wind. Straight legs and turning circles
    alike end exactly wind x t from where the same flight in calm air ends; headings, rolls and
    airspeeds are the same. Each flock of the batch has its own wind."""
    sim = SimConfig(noise_xy=0.0, noise_psi=0.0)
    sc = ScenarioConfig(leader="straight")
    calm, windy = Flock(3, sim, sc, seed=7), Flock(3, sim, sc, seed=7)
    calm.reset(n_followers=4)
    windy.reset(n_followers=4)
    wind = torch.tensor([[0.0, 8.0], [-10.0, 0.0], [3.0, -4.0]])  # a crosswind north, a headwind west, ...
    windy.set_wind(wind)
    turn = torch.zeros(3, calm.n_slots, 2)
    turn[:, 1, 0] = 0.3  # follower 1 rolls into a turn; the others fly straight
    steps = 20
    for k in range(steps):
        act = turn if k < 5 else torch.zeros_like(turn)
        calm.step(act)
        windy.step(act)
    drift = windy.state[..., :2] - calm.state[..., :2]  # [B, 1+N, 2]
    want = (wind * steps * sim.dt)[:, None, :].expand_as(drift)
    live = torch.cat((torch.ones(3, 1, dtype=torch.bool), calm.active), dim=1)
    assert torch.allclose(drift[live], want[live], atol=1e-3)
    assert torch.allclose(windy.state[..., 2:], calm.state[..., 2:], atol=1e-6)


def test_wind_per_episode_and_gusts_are_drawn_as_configured():
    sc = ScenarioConfig(wind_max=10.0, gust_sigma=1.5, gust_tau=5.0)
    f = Flock(4096, SimConfig(), sc, seed=3)
    f.reset()
    speed = f.wind.norm(dim=-1)
    assert float(speed.min()) >= 0 and float(speed.max()) <= 10.0 and abs(float(speed.mean()) - 5.0) < 0.3
    heading = torch.atan2(f.wind[:, 1], f.wind[:, 0])
    assert abs(float(torch.cos(heading).mean())) < 0.05  # every direction
    g0 = f.gust.clone()
    f._wind_step()
    g1 = f.gust
    assert abs(float(g0.std()) - 1.5) < 0.05 and abs(float(g1.std()) - 1.5) < 0.05  # stationary
    corr = float((g0 * g1).mean() / (g0.std() * g1.std()))
    assert abs(corr - math.exp(-1.0 / 5.0)) < 0.02  # the OU correlation over one 1 s step
    assert Flock(2, SimConfig(), ScenarioConfig(), seed=3).windy is False  # the default: the paper's calm


def test_a_steady_wind_common_to_the_flock_changes_no_observation_or_reward():
    """Every follower's observation (eqs. 2-3) and reward (eqs. 6-8) is relative to the leader and the
    others, and a wind common to the flock moves them all alike: behind the paper's random leader,
    only gusts (different for each UAV) change what the followers see."""
    calm, windy = FlockEnv(4, seed=5), FlockEnv(4, seed=5)
    calm.reset()
    windy.reset()
    windy.flock.set_wind(torch.tensor([6.0, -8.0]))
    g = torch.Generator().manual_seed(1)
    for _ in range(30):
        a = (torch.rand(4, calm.n_slots, 2, generator=g) * 2 - 1) * calm.flock.action_high
        rc, rw = calm.step(a), windy.step(a)
        assert torch.allclose(rc.obs.s_e, rw.obs.s_e, atol=1e-3) and torch.allclose(rc.obs.s_o, rw.obs.s_o, atol=1e-3)
        assert torch.allclose(rc.reward.total, rw.reward.total, atol=1e-3)
    assert not torch.allclose(calm.flock.state[..., :2], windy.flock.state[..., :2], atol=100.0)  # 240 m apart
