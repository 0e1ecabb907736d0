"""The fused engine (FusedLearner) computes the reference Learner's update, checkpoint for checkpoint."""

import copy

import pytest
import torch

from fwflock.train import Learner
from fwflock.train.fused import FlatParams, FusedLearner
from fwflock.train.replay import ReplayBuffer
from test_train import _batch, _nets

LR_A, LR_C, GAMMA = 1e-3, 1e-3, 0.95


def _pair(embs_seeds, compile=False, reward_scale=1.0):
    nets = [_nets(s, e) for e, s in embs_seeds]
    actors, critics = [a for a, _ in nets], [c for _, c in nets]
    ref = Learner(copy.deepcopy(actors), copy.deepcopy(critics), LR_A, LR_C, GAMMA, reward_scale)
    fus = FusedLearner(copy.deepcopy(actors), copy.deepcopy(critics), LR_A, LR_C, GAMMA, reward_scale, compile=compile)
    return ref, fus


def _close(ref, fus, atol=1e-4):
    """Parameters equal up to rounding, as Adam amplifies it.

    Adam divides each gradient by its own running magnitude, so an element whose gradient is small
    next to the rounding differences between the two engines' (mathematically equal) passes can
    move by a fraction of a step, lr = 1e-3, differently. Hence a per-element tolerance of 0.1 lr,
    and a mean over all elements that must be far below it (a wrong mask, learning rate or target
    would move almost every element by about lr).
    """
    for net in ("actor", "critic"):
        diffs = []
        for (k, a), b in zip(getattr(ref, net).named_parameters(), getattr(fus, net).parameters()):
            if a.grad is not None and float(a.grad.abs().max()) < 1e-6:
                # A parameter whose gradient is zero up to rounding (SA's last attention bias: a softmax
                # does not change when every score shifts by the same amount). Adam takes full steps of
                # either sign on that noise, so there is nothing to compare.
                continue
            torch.testing.assert_close(a, b, rtol=1e-4, atol=atol, msg=f"{net} {k}")
            diffs.append((a - b).detach().abs().flatten())
        assert float(torch.cat(diffs).mean()) < 1e-6, net


def _moved(before, module):
    return max(float((a - b.detach()).abs().mean()) for a, b in zip(before, module.parameters()))


@pytest.mark.parametrize("emb", ["semp", "cnnmp", "lstm", "sa"])
@pytest.mark.parametrize("runs", [1, 2])
@pytest.mark.parametrize("reward_scale", [1.0, 0.01])
def test_fused_update_matches_reference(emb, runs, reward_scale):
    """Catches: a wrong positive-TD mask, learning rate, target or Adam step, and (at 0.01, the
    ``scaled`` presets') the reward scale dropped from either engine."""
    ref, fus = _pair([(emb, s) for s in range(runs)], reward_scale=reward_scale)
    before_a = [p.detach().clone() for p in fus.actor.parameters()]
    before_c = [p.detach().clone() for p in fus.critic.parameters()]
    fractions = []
    for k in range(3):
        batch = _batch(p=runs, b=32, seed=k)
        r, f = ref.update(batch), fus.update(batch)
        torch.testing.assert_close(f.critic_loss, r.critic_loss, rtol=1e-5, atol=1e-6)
        torch.testing.assert_close(f.actor_loss, r.actor_loss, rtol=1e-5, atol=1e-6)
        assert torch.equal(f.positive_fraction, r.positive_fraction)  # the same D' exactly
        assert bool(f.finite) and bool(r.finite)
        fractions += f.positive_fraction.tolist()
        _close(ref, fus)
    assert any(0 < x < 1 for x in fractions)  # mixed signs: the filter mattered
    assert _moved(before_a, fus.actor) > 1e-4 and _moved(before_c, fus.critic) > 1e-4  # both networks stepped


def test_fused_skips_the_actor_step_per_run_exactly():
    _, fus = _pair([("semp", 0), ("semp", 1)])
    batch = _batch(p=2, b=16)
    rew = batch.reward.clone()
    rew[0], rew[1] = 1e6, -1e6  # run 0: every delta > 0; run 1: none
    before = [p.detach().clone() for p in fus.actor.parameters()]
    stats = fus.update(batch._replace(reward=rew))
    assert stats.positive_fraction.tolist() == [1.0, 0.0]
    for p, b in zip(fus.actor.parameters(), before):
        assert torch.equal(p[1], b[1])
    assert any(not torch.equal(p[0], b[0]) for p, b in zip(fus.actor.parameters(), before))
    assert fus.t_a.tolist() == [1.0, 0.0] and fus.t_c.tolist() == [1.0, 1.0]
    sd = fus.state_dict()["actor_opt"]["state"][0]
    assert float(sd["exp_avg"][1].abs().max()) == 0.0  # run 1's moments untouched too


def test_flat_params_alias_the_module():
    actor, _ = _nets(0)
    flat = FlatParams(actor, 1)
    assert flat.flat.shape == (1, sum(p.numel() for p in actor.parameters()))
    flat.flat.add_(1.0)
    first = next(actor.parameters())
    assert first.data_ptr() == flat.flat.data_ptr()
    sd = {k: torch.zeros_like(v) for k, v in actor.state_dict().items() if k in dict(actor.named_parameters())}
    actor.load_state_dict(sd, strict=False)
    assert float(flat.flat.abs().max()) == 0.0  # load_state_dict writes through the views


def test_checkpoints_move_between_reference_and_fused():
    ref, fus = _pair([("semp", 0), ("semp", 1)])
    for k in range(2):
        ref.update(_batch(p=2, b=32, seed=k))
    fus.load_state_dict(ref.state_dict())  # the reference's checkpoint resumes on the fused engine
    _close(ref, fus, atol=0.0)  # loaded, not computed: exact
    assert fus.t_c.tolist() == [2.0, 2.0]
    for k in range(2, 4):
        batch = _batch(p=2, b=32, seed=k)
        ref.update(batch)
        fus.update(batch)
    _close(ref, fus)
    back = Learner(*[[copy.deepcopy(m)] * 2 for m in _nets(5)], LR_A, LR_C, GAMMA)
    back.load_state_dict(fus.state_dict())  # and back
    batch = _batch(p=2, b=32, seed=9)
    fus.update(batch)
    back.update(batch)
    _close(back, fus)


def test_update_from_replay_matches_update_on_the_gathered_batch():
    _, fus = _pair([("semp", 0), ("semp", 1)])
    twin = copy.deepcopy(fus)
    rb = ReplayBuffer(2, 50, 4)
    for k in range(5):
        b = _batch(p=2, b=3, seed=k)
        rb.add(torch.ones(2, 3, dtype=torch.bool), *b)
    gens = [torch.Generator().manual_seed(s) for s in (0, 1)]
    idx = rb.sample_indices(8, gens)
    a = fus.update_from(rb, idx)
    b = twin.update(rb.sample(8, [torch.Generator().manual_seed(s) for s in (0, 1)]))
    assert torch.equal(a.critic_loss, b.critic_loss)
    assert torch.equal(fus.flat_c.flat, twin.flat_c.flat)


def test_explore_clips_to_the_action_box():
    _, fus = _pair([("semp", 0)])
    batch = _batch(p=1, b=6)
    high = torch.tensor([0.17, 1.0])
    a = fus.explore(batch.s_e, batch.s_o, batch.mask, torch.full((1, 6, 2), 50.0), torch.tensor(0.5), high)
    assert torch.equal(a, high.expand(1, 6, 2))
    a0 = fus.explore(batch.s_e, batch.s_o, batch.mask, torch.zeros(1, 6, 2), torch.tensor(0.5), high)
    torch.testing.assert_close(a0, fus.act(batch.s_e, batch.s_o, batch.mask))


def test_compiled_fused_engine_matches_reference():
    """The compiled graph (what `fwflock train --compile` runs) against the eager reference, at the
    production reward scale (catches the scale dropped from the compiled update)."""
    ref, fus = _pair([("semp", 0), ("semp", 1)], compile=True, reward_scale=0.01)
    rb = ReplayBuffer(2, 200, 4)
    for k in range(10):
        rb.add(torch.ones(2, 3, dtype=torch.bool), *_batch(p=2, b=3, seed=k))
    for k in range(3):
        gens = [torch.Generator().manual_seed(10 * k + s) for s in (0, 1)]
        idx = rb.sample_indices(32, gens)
        r = ref.update_from(rb, idx)
        f = fus.update_from(rb, idx)
        torch.testing.assert_close(f.critic_loss, r.critic_loss, rtol=1e-5, atol=1e-6)
        assert torch.equal(f.positive_fraction, r.positive_fraction)
    _close(ref, fus)
    batch = _batch(p=2, b=5)
    torch.testing.assert_close(fus.act(batch.s_e, batch.s_o, batch.mask), ref.act(batch.s_e, batch.s_o, batch.mask))


@pytest.mark.parametrize(("near_penalty", "dynamics"), [(0.0, ()), (50.0, ()), (0.0, "x8")])
def test_compiled_act_and_store_matches_the_eager_step(near_penalty, dynamics):
    """The compiled acting/environment/replay step stores exactly what the eager Group.step stores:
    the same s, a, shaped reward and s' (with the leader's coming setpoints in s'), for a mixed
    leader, with followers joining and leaving. Catches a wrong stored reward (e.g. the pre-action
    one), observation, mask or episode sum in the compiled step."""
    import dataclasses

    from fwflock.config import NetConfig, RewardConfig, ScenarioConfig, SimConfig
    from fwflock.train.group import Group
    from fwflock.train.settings import PRESETS, Settings

    groups = []
    for compile in (False, True):
        train = dataclasses.replace(
            PRESETS["smoke"].train, compile=compile, near_penalty=near_penalty, near_distance=30.0
        )
        sc = ScenarioConfig(leader="mixture", max_followers=6, dynamics_randomization=dynamics)
        st = Settings(["semp"], [0, 1], "smoke", train, SimConfig(), sc, RewardConfig(), NetConfig())
        groups.append(Group("semp", [0, 1], st))
    from fwflock.sim.flock import NEVER

    join = torch.tensor([0, 0, 0, 0, 3, 3])
    leave = torch.tensor([NEVER, 6, NEVER, NEVER, NEVER, 7])
    for g in groups:
        g.obs = g.env.reset(join_step=join, leave_step=leave)
        g.reset_episode_stats()
    for _ in range(9):
        for g in groups:
            g.step(0.3, update=False, batch_size=32)
    eager, fused = groups
    assert int(eager.replay.size.min()) > 0
    torch.testing.assert_close(fused.replay._store, eager.replay._store, rtol=1e-5, atol=1e-4)
    torch.testing.assert_close(fused.ep_reward, eager.ep_reward, rtol=1e-5, atol=1e-3)
    torch.testing.assert_close(fused.obs.s_e, eager.obs.s_e, rtol=1e-5, atol=1e-4)
    # s' shows the leader command of the step to come.
    f = eager.env.flock
    torch.testing.assert_close(
        eager.obs.s_e[..., 5][f.active], f.leader_command[:, None, 0].expand_as(f.active)[f.active]
    )
