"""Evaluate a follower policy: average reward (eq. 9) and collision rate over many flocks at once."""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import torch
from torch import nn

from fwflock.config import RewardConfig, ScenarioConfig, SimConfig
from fwflock.mdp.env import FlockEnv


class EvalResult(NamedTuple):
    """Per-episode metrics, each ``[E]`` (one flock per episode)."""

    reward: torch.Tensor
    """Mean reward per follower per step, eq. (9) for one episode."""
    collision_rate: torch.Tensor
    """Percentage of follower-steps whose nearest other follower is closer than 2 m."""


def evaluate_policy(
    actor: nn.Module | None,
    n_followers: int,
    episodes: int = 200,
    steps: int = 180,
    seed: int = 0,
    sim: SimConfig | None = None,
    reward: RewardConfig | None = None,
    scenario: ScenarioConfig | None = None,
) -> EvalResult:
    """Fly ``episodes`` flocks of ``n_followers`` for ``steps`` steps with deterministic actions.

    All episodes run as one batch of flocks; a given ``seed`` gives every policy the same initial
    flocks and leader commands (the leader and the disturbances draw from the env's generator in the
    same order whatever the followers do). ``actor=None`` holds a = 0 (a do-nothing baseline).
    """
    sc = dataclasses.replace(
        scenario or ScenarioConfig(), min_followers=n_followers, max_followers=n_followers, max_steps=steps
    )
    env = FlockEnv(episodes, sim, sc, reward, seed=seed)
    obs = env.reset()
    total = torch.zeros(episodes, dtype=torch.float64)
    coll = torch.zeros(episodes, dtype=torch.float64)
    count = torch.zeros(episodes, dtype=torch.float64)
    with torch.no_grad():
        for _ in range(steps):
            a = torch.zeros(episodes, n_followers, 2) if actor is None else actor(obs.s_e, obs.s_o, obs.s_o_mask)
            res = env.step(a)
            acted = res.acted.to(torch.float64)
            total += (res.reward.total.to(torch.float64) * acted).sum(1)
            coll += (res.reward.collided.to(torch.float64) * acted).sum(1)
            count += acted.sum(1)
            obs = res.obs
    return EvalResult(reward=total / count, collision_rate=100 * coll / count)
