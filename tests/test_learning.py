"""A short PS-CACER run must beat the untrained policy on held-out flocks."""

import dataclasses

import torch

from fwflock.config import NetConfig, RewardConfig, ScenarioConfig, SimConfig
from fwflock.eval.evaluate import evaluate_policy
from fwflock.nets import Actor
from fwflock.train import PRESETS, Settings, Trainer

# The `quick` preset (constant exploration, reward scale 0.01), shortened to 200 episodes.
SHORT = {"episodes": 200, "log_every": 50, "checkpoint_every": 1000}


def test_short_run_beats_untrained_policy_on_held_out_seeds(tmp_path):
    cfg = dataclasses.replace(PRESETS["quick"], **SHORT)
    scenario = ScenarioConfig(min_followers=3, max_followers=4)
    st = Settings(["semp"], [0], "quick", cfg, SimConfig(), scenario, RewardConfig(), NetConfig())
    trainer = Trainer.create(st, tmp_path / "run", progress=False)
    assert trainer.train() == "done"
    trained = trainer.groups[0].learner.actor.member(0, trainer.groups[0].templates[0])
    torch.manual_seed(0)
    untrained = Actor(NetConfig())  # the same initialisation as the run's (seed 0)
    for n in (3, 4):
        held_out = 10_000 + n  # seeds never used in training
        r_t = evaluate_policy(trained, n, episodes=100, steps=60, seed=held_out).reward
        r_u = evaluate_policy(untrained, n, episodes=100, steps=60, seed=held_out).reward
        diff = r_t - r_u  # paired: both policies fly the same 100 flocks and leader paths
        gain, se = float(diff.mean()), float(diff.std() / 100**0.5)
        print(f"n={n}: trained {r_t.mean():.1f}, untrained {r_u.mean():.1f}, gain {gain:.1f} (paired se {se:.2f})")
        assert gain > 3 * se and gain > 0.05 * float(-r_u.mean()), (
            f"n={n}: trained {r_t.mean():.1f} vs untrained {r_u.mean():.1f} (paired se {se:.2f})"
        )
