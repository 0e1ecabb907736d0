import copy
import dataclasses
import math

import pytest
import torch

from fwflock.config import ConfigError, NetConfig, RewardConfig, ScenarioConfig, SimConfig, TrainConfig
from fwflock.nets import Actor, Critic
from fwflock.train import PRESETS, Learner, ReplayBuffer, Settings, Trainer, TrainingError, losses, sigma_at, td_errors
from fwflock.train.optim import StackedAdam
from fwflock.train.replay import Batch


def _batch(p=1, b=16, j=4, seed=0):
    g = torch.Generator().manual_seed(seed)
    return Batch(
        s_e=torch.randn(p, b, 9, generator=g) * 40,
        s_o=torch.randn(p, b, j, 5, generator=g) * 40,
        mask=torch.rand(p, b, j, generator=g) < 0.7,
        action=(torch.rand(p, b, 2, generator=g) * 2 - 1) * torch.tensor([math.pi / 18, 1.0]),
        reward=torch.randn(p, b, generator=g) * 2,
        s2_e=torch.randn(p, b, 9, generator=g) * 40,
        s2_o=torch.randn(p, b, j, 5, generator=g) * 40,
        mask2=torch.rand(p, b, j, generator=g) < 0.7,
    )


def _nets(seed=0, emb="semp"):
    torch.manual_seed(seed)
    return Actor(NetConfig(embedding=emb)), Critic(NetConfig(embedding=emb))


def test_positive_td_filter_selects_exactly_positive_samples():
    actor, critic = _nets()
    lr = Learner([actor], [critic], 1e-3, 1e-4, 0.95)
    batch = _batch(b=64)
    delta = td_errors(lr.critic, batch, 0.95)[0].detach()
    assert 0 < int((delta > 0).sum()) < 64  # both signs present, so the filter matters
    closs, aloss, positive = losses(lr.actor, lr.critic, batch, 0.95)
    assert torch.equal(positive[0] > 0, delta > 0)
    keep = delta > 0
    a_pred = actor(batch.s_e[0], batch.s_o[0], batch.mask[0])
    expect = (batch.action[0][keep] - a_pred[keep]).pow(2).sum(-1).mean()
    torch.testing.assert_close(aloss[0], expect)
    torch.testing.assert_close(closs[0], delta.pow(2).mean())


def test_critic_target_has_no_gradient():
    actor, critic = _nets()
    batch = _batch(b=32)
    lr = Learner([actor], [critic], 1e-3, 1e-4, 0.95)
    closs, _, _ = losses(lr.actor, lr.critic, batch, 0.95)
    closs.sum().backward()
    got = [p.grad.clone() for p in critic.parameters()]
    # Reference: separate passes, target explicitly detached.
    critic.zero_grad()
    v_s = critic(batch.s_e[0], batch.s_o[0], batch.mask[0])
    with torch.no_grad():
        v_s2 = critic(batch.s2_e[0], batch.s2_o[0], batch.mask2[0])
    ((batch.reward[0] + 0.95 * v_s2 - v_s) ** 2).mean().backward()
    for g, p in zip(got, critic.parameters()):
        torch.testing.assert_close(g, p.grad, rtol=1e-4, atol=1e-5)
    # And it does differ from letting gradients flow through V(s').
    critic.zero_grad()
    v_s2 = critic(batch.s2_e[0], batch.s2_o[0], batch.mask2[0])
    (
        (batch.reward[0] + 0.95 * v_s2 - v_s.detach() * 0 - critic(batch.s_e[0], batch.s_o[0], batch.mask[0])) ** 2
    ).mean().backward()
    assert any(not torch.allclose(g, p.grad) for g, p in zip(got, critic.parameters()))


def test_no_positive_td_skips_the_actor_step():
    actor, critic = _nets()
    lr = Learner([actor], [critic], 1e-2, 1e-4, 0.95)
    batch = _batch(b=16)._replace(reward=torch.full((1, 16), -1e6))  # every delta < 0
    before = [p.detach().clone() for p in actor.parameters()]
    stats = lr.update(batch)
    assert float(stats.positive_fraction[0]) == 0.0
    assert all(torch.equal(a, b) for a, b in zip(before, actor.parameters()))


def test_population_skip_restores_only_that_run():
    a0, c0 = _nets(0)
    a1, c1 = _nets(1)
    lr = Learner([a0, a1], [c0, c1], 1e-2, 1e-4, 0.95)
    batch = _batch(p=2, b=16)
    rew = batch.reward.clone()
    rew[1] = -1e6  # run 1 has no positive TD error
    rew[0] = 1e6  # run 0 only positive ones
    params = list(lr.actor.parameters())
    before = [p.detach().clone() for p in params]
    lr.update(batch._replace(reward=rew))
    for p, b in zip(params, before):
        assert torch.equal(p[1], b[1])
    assert any(not torch.equal(p[0], b[0]) for p, b in zip(params, before))


def test_exploration_schedule():
    cfg = TrainConfig()
    assert sigma_at(cfg, 0) == pytest.approx(0.5)
    assert sigma_at(cfg, 1000) == pytest.approx(0.5 * 0.1**0.5)
    assert sigma_at(cfg, 2000) == pytest.approx(0.05)
    assert sigma_at(cfg, 5000) == pytest.approx(0.05)
    assert sigma_at(cfg, 1999) > 0.05


def test_replay_ring_per_run():
    rb = ReplayBuffer(runs=2, capacity=5, others=2)
    k = 4
    valid = torch.tensor([[True, True, False, False], [True, True, True, True]])

    def fields(val):
        return (
            torch.full((2, k, 9), val),
            torch.full((2, k, 2, 5), val),
            torch.ones(2, k, 2, dtype=torch.bool),
            torch.full((2, k, 2), val),
            torch.arange(2 * k, dtype=torch.float32).reshape(2, k) + val,
            torch.full((2, k, 9), val),
            torch.full((2, k, 2, 5), val),
            torch.zeros(2, k, 2, dtype=torch.bool),
        )

    rb.add(valid, *fields(0.0))
    assert rb.size.tolist() == [2, 4] and rb.pos.tolist() == [2, 4]
    rb.add(valid, *fields(100.0))
    assert rb.size.tolist() == [4, 5] and rb.pos.tolist() == [4, 3]  # run 1 wrapped around
    # Run 1 keeps the newest 5: 104 goes to slot 4, then 105..107 wrap around to slots 0-2.
    assert rb.storage[1, :, rb._sizes[0] + rb._sizes[1] + rb._sizes[2] + 2].tolist() == [105, 106, 107, 7, 104]
    gens = [torch.Generator().manual_seed(0), torch.Generator().manual_seed(1)]
    b = rb.sample(50, gens)
    assert b.s_o.shape == (2, 50, 2, 5) and b.mask.dtype == torch.bool
    assert set(b.reward[0].tolist()) <= {0.0, 1.0, 100.0, 101.0}
    assert bool(b.mask.all()) and not bool(b.mask2.any())


def test_bad_train_configs_rejected():
    for kw, field in [
        ({"gamma": 1.0}, "gamma"),
        ({"batch_size": 0}, "batch_size"),
        ({"buffer_size": 10, "batch_size": 64}, "buffer_size"),
        ({"lr_actor": -1.0}, "lr_actor"),
        ({"episodes": 0}, "episodes"),
        ({"learning_starts": 10}, "learning_starts"),
        ({"reward_scale": 0.0}, "reward_scale"),
    ]:
        with pytest.raises(ConfigError, match=field):
            TrainConfig(**kw)


def _settings(**train_kw):
    cfg = dataclasses.replace(PRESETS["smoke"].train, **train_kw)
    return Settings(["semp"], [0], "smoke", cfg, SimConfig(), ScenarioConfig(), RewardConfig(), NetConfig())


def test_nan_stops_the_run_naming_the_step_and_keeps_the_checkpoint(tmp_path):
    tr = Trainer.create(_settings(episodes=4, checkpoint_every=1), tmp_path / "run", progress=False)
    lr = tr.groups[0].learner
    calls = [0]
    real = lr._losses

    def poisoned(*a):
        calls[0] += 1
        c, act, pos = real(*a)
        return (c * math.nan if calls[0] > 25 else c), act, pos

    lr._losses = poisoned
    with pytest.raises(TrainingError, match=r"non-finite loss in run semp__seed0 at episode \d+, step \d+"):
        tr.train()
    good = Trainer.resume(tmp_path / "run", progress=False)
    assert good.episode >= 1
    assert all(bool(torch.isfinite(p).all()) for p in good.groups[0].learner.actor.parameters())


@pytest.mark.skipif(
    not torch.cuda.is_available(), reason="needs a CUDA device; none here (torch.cuda.is_available() is False)"
)
def test_smoke_run_on_cuda_resumes(tmp_path):
    st = _settings(episodes=4)
    st.device = "cuda"
    tr = Trainer.create(st, tmp_path / "run", progress=False)
    assert tr.train() == "done"
    again = Trainer.resume(tmp_path / "run", progress=False, episodes=6)
    assert again.train() == "done" and again.episode == 6


def test_stacked_adam_matches_separate_torch_adams_and_skips_exactly():
    torch.manual_seed(0)
    w = [torch.randn(3, 4), torch.randn(3, 4)]  # two runs' weights
    ref = [torch.nn.Parameter(x.clone()) for x in w]
    ref_opt = [torch.optim.Adam([p], lr=1e-2, foreach=False) for p in ref]
    stacked = torch.nn.Parameter(torch.stack(w))
    opt = StackedAdam([stacked], runs=2, lr=1e-2)
    grads = [torch.randn(2, 3, 4) for _ in range(6)]
    actives = [[True, True], [True, False], [False, False], [True, True], [False, True], [True, True]]
    for g, act in zip(grads, actives):
        stacked.grad = g.clone()
        before = stacked.detach().clone()
        opt.step(active=torch.tensor(act))
        for k in range(2):
            if act[k]:  # run k's own Adam sees only the steps it took
                ref[k].grad = g[k].clone()
                ref_opt[k].step()
            else:
                assert torch.equal(stacked[k], before[k])
            torch.testing.assert_close(stacked[k], ref[k], rtol=1e-6, atol=1e-7)
    assert opt.state[stacked]["step"].tolist() == [4.0, 4.0]


def test_stacked_adam_one_run_matches_torch_adam():
    actor, _ = _nets()
    twin = copy.deepcopy(actor)
    opt = StackedAdam(actor.parameters(), runs=1, lr=1e-3)
    ref = torch.optim.Adam(twin.parameters(), lr=1e-3, foreach=False)
    s_e, s_o, mask = torch.randn(8, 9), torch.randn(8, 4, 5), torch.ones(8, 4, dtype=torch.bool)
    for _ in range(3):
        for net, o in ((actor, opt), (twin, ref)):
            o.zero_grad()
            net(s_e, s_o, mask).pow(2).sum().backward()
            o.step()
    for a, b in zip(actor.parameters(), twin.parameters()):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)


def test_step_together_equals_separate_steps():
    from fwflock.train.optim import step_together

    torch.manual_seed(0)
    a, b = torch.nn.Parameter(torch.randn(2, 3)), torch.nn.Parameter(torch.randn(2, 5))
    a2, b2 = torch.nn.Parameter(a.detach().clone()), torch.nn.Parameter(b.detach().clone())
    opt_a, opt_b = StackedAdam([a], 2, lr=1e-2), StackedAdam([b], 2, lr=1e-3)
    ref_a, ref_b = StackedAdam([a2], 2, lr=1e-2), StackedAdam([b2], 2, lr=1e-3)
    mask = torch.tensor([True, False])
    for _ in range(3):
        ga, gb = torch.randn(2, 3), torch.randn(2, 5)
        a.grad, b.grad, a2.grad, b2.grad = ga, gb, ga.clone(), gb.clone()
        step_together([(opt_a, mask), (opt_b, None)])
        ref_a.step(active=mask)
        ref_b.step()
    assert torch.equal(a, a2) and torch.equal(b, b2)


def test_nan_stops_a_compiled_run_naming_the_step(tmp_path):
    """The fused graph's finiteness flag: a NaN reward in the replay stops the run."""
    tr = Trainer.create(_settings(episodes=3, checkpoint_every=1, compile=True), tmp_path / "run", progress=False)
    replay, learner = tr.groups[0].replay, tr.groups[0].learner
    real, calls = learner.update_from, [0]

    def poisoned(rp, idx):
        calls[0] += 1
        if calls[0] == 15:  # in the second episode, after the first checkpoint
            replay._store[..., sum(replay._sizes[:4])] = math.nan  # the reward column of every row
        return real(rp, idx)

    learner.update_from = poisoned
    with pytest.raises(TrainingError, match=r"non-finite loss in run semp__seed0 at episode 1, step \d+"):
        tr.train()
    good = Trainer.resume(tmp_path / "run", progress=False)
    assert good.episode == 1
    assert all(bool(torch.isfinite(p).all()) for p in good.groups[0].learner.critic.parameters())


def test_sigma_units_absolute_scales_the_noise_per_action():
    """sigma in rad and m/s, not in half-ranges: the roll noise is 1 / (pi/18) times larger."""
    from fwflock.train.group import Group

    dev = {}
    for units in ("half_range", "absolute"):
        g = Group("semp", [0], _settings(sigma_units=units))
        g.begin_episode()
        obs = g.obs
        g.step(0.01, False, 32)  # small sigma: no clipping
        k = int(g.replay.size[0])  # the followers present, slots 0..k-1, stored in slot order
        assert k >= 3
        a = g.replay.storage[0, :k, sum(g.replay._sizes[:3]) : sum(g.replay._sizes[:4])]  # executed actions
        mean = g.learner.act(obs.s_e, obs.s_o, obs.s_o_mask)[0, :k]
        dev[units] = a - mean
    ratio = dev["absolute"] / dev["half_range"]
    torch.testing.assert_close(ratio[:, 0], torch.full_like(ratio[:, 0], 18 / math.pi))
    torch.testing.assert_close(ratio[:, 1], torch.ones_like(ratio[:, 1]))


def test_compiled_step_stops_on_a_non_finite_action():
    """The fused acting-and-environment graph checks the actions it flies, as check_actions does."""
    from fwflock.train.group import Group

    g = Group("semp", [0], _settings(compile=True))
    g.begin_episode()
    g.step(0.1, False, 32)
    g.learner.flat_a.flat.fill_(math.nan)
    with pytest.raises(TrainingError, match=r"non-finite action in run semp__seed0 at here"):
        g.step(0.1, False, 32, lambda: "here")


def test_one_registry_of_presets_and_retired_ones_only_for_old_runs():
    """`train` and `reproduce` read one registry; retired presets still describe runs saved with them."""
    from fwflock.train.settings import RETIRED_PRESETS, preset, preset_train

    assert set(PRESETS) == {"paper", "scaled", "robust", "robust_wind", "quick", "smoke"}
    for name, old in RETIRED_PRESETS.items():  # fewer, larger updates: the same samples per step
        base = PRESETS["scaled" if old.reward_scale != 1.0 else "paper"].train
        changed = {k.name for k in dataclasses.fields(old) if getattr(old, k.name) != getattr(base, k.name)}
        assert changed == {"batch_size", "update_every", "learning_starts"}
        assert old.batch_size / old.update_every == base.batch_size / base.update_every
        assert preset_train(name) == old
        with pytest.raises(ConfigError, match=r"--preset must be one of paper, scaled, robust"):
            preset(name)
    assert preset_train("robust") == PRESETS["robust"].train and preset_train("nonsense") is None


def test_near_penalty_is_added_inside_the_learner_only():
    from fwflock.mdp.reward import Reward
    from fwflock.train.group import learner_reward

    total = torch.tensor([[-10.0, -20.0, 0.0]])
    gap = torch.tensor([[1.0, 10.0, math.inf]])  # inf: no other follower
    r = Reward(total, total, torch.zeros_like(total), torch.zeros_like(total), gap, gap < 2)
    torch.testing.assert_close(learner_reward(r, 100.0, 5.0), torch.tensor([[-10.0 - 80.0, -20.0, 0.0]]))
    assert learner_reward(r, 0.0, 5.0) is total  # off: eq. (8) unchanged
    assert PRESETS["paper"].train.near_penalty == 0.0 and PRESETS["robust"].train.near_penalty == 0.0
    with pytest.raises(ConfigError, match="near_penalty"):
        TrainConfig(near_penalty=-1.0)


def test_older_run_configs_load_with_the_settings_they_were_trained_with():
    st = Settings(
        ["semp"], [0], "smoke", PRESETS["smoke"].train, SimConfig(), ScenarioConfig(), RewardConfig(), NetConfig()
    )
    d = st.to_json()
    del d["train"]["sigma_units"], d["sim"]["leader_setpoint_obs"]  # as written before those fields existed
    for k in ("leader_mixture", "path_min_bank", "path_max_bank", "snapshot_every"):
        d["scenario"].pop(k, None)
        d["train"].pop(k, None)
    old = Settings.from_json(d)
    assert old.train.sigma_units == "half_range" and old.sim.leader_setpoint_obs == "flown"
    assert old.scenario.leader == "random" and old.train.snapshot_every == 0
    new = Settings.from_json(st.to_json())
    assert new.train.sigma_units == "absolute" and new.sim.leader_setpoint_obs == "coming"


def test_cli_trains_several_embeddings_in_one_process_and_extends_a_run(tmp_path):
    import csv as _csv

    from fwflock.cli import main

    out = tmp_path / "run"
    args = ["train", "--preset", "smoke", "--embedding", "semp", "cnnmp", "--seeds", "0", "1", "--no-progress"]
    assert main([*args, "--out", str(out)]) == 0
    for run in ("semp__seed0", "semp__seed1", "cnnmp__seed0", "cnnmp__seed1"):
        with open(out / run / "metrics.csv", newline="") as fh:
            assert [int(r["episode"]) for r in _csv.DictReader(fh)][-1] == 6
    assert main(["train", "--resume", str(out), "--episodes", "8", "--no-progress"]) == 0  # extend on CPU
    with open(out / "semp__seed1" / "metrics.csv", newline="") as fh:
        assert [int(r["episode"]) for r in _csv.DictReader(fh)][-2:] == [7, 8]
    assert Trainer.resume(out, progress=False).episode == 8


@pytest.mark.slow
def test_compiled_run_follows_the_eager_run_of_the_same_seed(tmp_path):
    """`--compile` trains what the eager engine trains: 20 episodes (~300 updates) of two stacked runs,
    the robust preset's leaders and squads, reward_scale 0.01. Catches any change that makes the fused
    step act, fly, store or learn differently (a wrong stored reward, a dropped reward scale, a missed
    actor skip): the weights would part by far more than float rounding, which stays below 1e-4 here."""

    scenario = dataclasses.replace(ScenarioConfig(), **PRESETS["robust"].env_overrides())
    cfg = dataclasses.replace(PRESETS["smoke"].train, episodes=20, reward_scale=0.01, checkpoint_every=100)
    trained = {}
    for compile in (False, True):
        st = Settings(
            ["semp"],
            [0, 1],
            "smoke",
            dataclasses.replace(cfg, compile=compile),
            SimConfig(),
            scenario,
            RewardConfig(),
            NetConfig(),
        )
        tr = Trainer.create(st, tmp_path / str(compile), progress=False)
        tr.train()
        learner = tr.groups[0].learner
        assert tr.groups[0].learner.__class__.__name__ == ("FusedLearner" if compile else "Learner")
        trained[compile] = [p.detach().clone() for p in (*learner.actor.parameters(), *learner.critic.parameters())]
    start = [
        p.detach().clone()
        for p in Trainer.create(
            Settings(["semp"], [0, 1], "smoke", cfg, SimConfig(), scenario, RewardConfig(), NetConfig()),
            tmp_path / "start",
            progress=False,
        )
        .groups[0]
        .learner.actor.parameters()
    ]
    moved = max(float((a - s).abs().max()) for a, s in zip(trained[False], start))
    assert moved > 1e-2  # the runs did learn, so agreement is not two untouched initialisations
    for a, b in zip(trained[False], trained[True]):
        assert torch.allclose(a, b, rtol=1e-4, atol=1e-4), float((a - b).abs().max())


def test_training_through_imperfect_links_learns_from_what_was_received_and_resumes(tmp_path):
    """With --delay/--loss, s and s' in the replay are the followers' received views, not the truth;
    the links' generator is in the checkpoint, so a stopped run resumes to the same weights."""
    from safetensors.torch import load_file

    from fwflock.config import LinkConfig
    from fwflock.train.group import Group

    links = LinkConfig(delay=1, loss=0.2, dead_reckoning=False)
    st = Settings(
        ["semp"], [0], "smoke", PRESETS["smoke"].train, SimConfig(), ScenarioConfig(), RewardConfig(), NetConfig()
    )
    st = dataclasses.replace(st, links=links)
    g = Group("semp", [0], st)
    stored = []
    add = g.replay.add
    g.replay.add = lambda valid, *fields: (stored.append((valid, fields)), add(valid, *fields))[1]
    g.begin_episode()
    for _ in range(3):
        g.step(0.3, update=False, batch_size=8)
    truth = g.env.observe()
    assert torch.equal(g.obs.s_e[..., [3, 6]], truth.s_e[..., [3, 6]])  # its own roll and airspeed, exactly
    assert not torch.allclose(g.obs.s_o, truth.s_o)  # the others a step late
    acted, (*_, s2_o, _) = stored[-1]
    assert not torch.allclose(s2_o, g.env.observe(acted).s_o)  # s' as received too
    assert Settings.from_json(st.to_json()).links == links
    saved = st.to_json()
    saved["links"] = {k: v for k, v in saved["links"].items() if k != "intent"}  # a run from before intents
    assert Settings.from_json(saved).links == dataclasses.replace(links, intent=False)
    saved["links"].pop("commands")  # and from before the station's commands: the leader's relay
    assert links.commands  # on by default
    assert Settings.from_json(saved).links == dataclasses.replace(links, intent=False, commands=False)

    full, part = tmp_path / "full", tmp_path / "part"
    Trainer.create(st, full, progress=False).train()
    short = dataclasses.replace(st, train=dataclasses.replace(st.train, episodes=4))
    Trainer.create(short, part, progress=False).train()
    Trainer.resume(part, progress=False, episodes=6).train()
    a, b = (load_file(str(run / "semp__seed0" / "actor.safetensors")) for run in (full, part))
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def test_init_starts_a_run_from_another_runs_weights(tmp_path, capsys):
    from safetensors.torch import load_file

    from fwflock.cli import main
    from fwflock.train.group import Group

    src = tmp_path / "src"
    assert main(["train", "--preset", "smoke", "--out", str(src), "--no-progress"]) == 0
    st = Settings(
        ["semp"], [0], "smoke", PRESETS["smoke"].train, SimConfig(), ScenarioConfig(), RewardConfig(), NetConfig()
    )
    g = Group("semp", [0], dataclasses.replace(st, init=str(src)))
    fresh = Group("semp", [0], st).member_weights(0)
    for i, name in enumerate(("actor", "critic")):
        want = load_file(str(src / "semp__seed0" / f"{name}.safetensors"))
        assert all(torch.equal(g.member_weights(0)[i][k], want[k]) for k in want)
    assert not all(torch.equal(v, fresh[1][k]) for k, v in want.items())  # the critic trained: it is not the seed's
    args = ["train", "--preset", "smoke", "--embedding", "sa", "--init", str(src), "--out", str(tmp_path / "x")]
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert "--init" in err and "sa__seed0" in err and len(err.splitlines()) == 1


def test_retired_settings_are_refused_by_set_and_run_only_through_the_legacy_script(tmp_path, capsys):
    import importlib.util
    import json
    from pathlib import Path

    from fwflock.cli import main

    args = ["train", "--preset", "smoke", "--episodes", "1", "--no-progress", "--set", "sigma_units=half_range"]
    assert main([*args, "--out", str(tmp_path / "refused")]) == 2
    assert "--set sigma_units: retired" in capsys.readouterr().err
    assert main(["fly", "--steps", "2", "--set", "leader_setpoint_obs=flown", "--out", str(tmp_path / "f")]) == 2
    path = Path(__file__).resolve().parents[1] / "experiments" / "legacy.py"
    spec = importlib.util.spec_from_file_location("legacy", path)
    legacy = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(legacy)
    assert legacy.main(["--", *args, "--out", str(tmp_path / "old")]) == 0
    saved = json.loads((tmp_path / "old" / "config.json").read_text())
    assert saved["train"]["sigma_units"] == "half_range"
    assert main([*args, "--out", str(tmp_path / "refused")]) == 2  # the script's permission ends with it
