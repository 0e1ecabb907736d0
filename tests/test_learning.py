"""A short PS-CACER run must learn a policy that reads its state: it must beat the untrained net,
the best constant action (a policy that ignores the state), and its actions must vary with the state.

Catches: a learner that only fits a bias (the failure of sigma read in half-ranges), a dropped
reward scale or positive-TD filter that stops learning, and a broken actor update.
"""

import dataclasses
import itertools
import math

import pytest
import torch

from fwflock.config import NetConfig, RewardConfig, ScenarioConfig, SimConfig
from fwflock.eval.evaluate import evaluate_policy
from fwflock.mdp.env import FlockEnv
from fwflock.nets import Actor
from fwflock.train import PRESETS, Settings, Trainer

# The `scaled` preset (sigma in rad and m/s, rewards x 0.01), shortened: 250 episodes of n = 3-4,
# exploration annealed over the first 150, and the critic at lr 1e-3 so that it keeps up.
SHORT = {
    "episodes": 250,
    "sigma_episodes": 150,
    "lr_critic": 1e-3,
    "buffer_size": 20_000,
    "log_every": 50,
    "checkpoint_every": 1000,
}
HELD_OUT = 10_000  # seeds never used in training


def _constant(a_r: float, a_v: float):
    def act(obs):
        return torch.tensor([a_r, a_v]).expand(*obs.s_e.shape[:2], 2) * obs.ego_mask[..., None]

    return act


@pytest.mark.slow  # about 3 minutes of training on two cores
def test_short_run_learns_a_state_dependent_policy(tmp_path):
    cfg = dataclasses.replace(PRESETS["scaled"].train, **SHORT)
    scenario = ScenarioConfig(min_followers=3, max_followers=4)
    st = Settings(["semp"], [0], "scaled", cfg, SimConfig(), scenario, RewardConfig(), NetConfig())
    trainer = Trainer.create(st, tmp_path / "run", progress=False)
    assert trainer.train() == "done"
    trained = trainer.groups[0].learner.actor.member(0, trainer.groups[0].templates[0])
    torch.manual_seed(0)
    untrained = Actor(NetConfig())  # the same initialisation as the run's (seed 0)
    grid = list(itertools.product([k * math.pi / 36 for k in (-2, -1, 0, 1, 2)], (-1.0, 0.0, 1.0)))
    for n in (3, 4):
        seed = HELD_OUT + n
        r_t = evaluate_policy(trained, n, episodes=60, steps=60, seed=seed).reward
        others = {"untrained": evaluate_policy(untrained, n, episodes=60, steps=60, seed=seed).reward}
        consts = {g: evaluate_policy(_constant(*g), n, episodes=60, steps=60, seed=seed).reward for g in grid}
        best = max(consts, key=lambda g: float(consts[g].mean()))
        others[f"best constant {best}"] = consts[best]
        for name, r_o in others.items():
            diff = r_t - r_o  # paired: the same 60 flocks and leader paths
            gain, se = float(diff.mean()), float(diff.std() / 60**0.5)
            print(f"n={n}: trained {r_t.mean():.1f}, {name} {r_o.mean():.1f}, gain {gain:.1f} (paired se {se:.2f})")
            assert gain > 3 * se and gain > 0.1 * float(-r_o.mean()), f"n={n}: no gain over {name}"
    # State dependence: over held-out observations the roll action varies by a good part of its range.
    env = FlockEnv(64, SimConfig(), dataclasses.replace(scenario, max_steps=60), seed=HELD_OUT)
    obs, acts = env.reset(), []
    with torch.no_grad():
        for _ in range(30):
            a = trained(obs.s_e, obs.s_o, obs.s_o_mask)
            acts.append(a[obs.ego_mask])
            obs = env.step(a).obs
    spread = torch.cat(acts).std(0) / torch.tensor([math.pi / 18, 1.0])  # in half-ranges
    print(f"action s.d. over states, in half-ranges: a_r {spread[0]:.2f}, a_v {spread[1]:.2f}")
    assert float(spread[0]) > 0.25
