"""The dynamic-squad test (paper Fig. 5): 4 followers fly with the leader, 4 more join at step 100."""

from __future__ import annotations

import math

import numpy as np
import torch

from fwflock.config import RewardConfig, ScenarioConfig, SimConfig
from fwflock.eval.rollout import Controller, Flight, fly
from fwflock.mdp.env import FlockEnv
from fwflock.sim.scenarios import join_schedule


def fly_squad(
    controller: Controller,
    sim: SimConfig | None = None,
    reward: RewardConfig | None = None,
    *,
    seed: int = 0,
    initial: int = 4,
    join: int = 4,
    join_at: int = 100,
    steps: int = 200,
    leader: str = "random",
) -> Flight:
    """Fly one flock: ``initial`` followers from step 0, ``join`` more from ``join_at``, ``steps`` steps."""
    schedule = join_schedule(initial, join, join_at)
    scenario = ScenarioConfig(min_followers=1, max_followers=len(schedule), max_steps=steps, leader=leader)
    env = FlockEnv(1, sim, scenario, reward, seed=seed)
    with torch.no_grad():
        return fly(env, controller, steps, join_step=torch.tensor(schedule))


def flight_summary(flight: Flight, reward: RewardConfig | None = None) -> dict[str, float | int]:
    """Mean rho, the fraction of follower-steps in [d1, d2], the closest approach, collisions, and
    the reward (eq. 9 over the flight's follower-steps).

    Every quantity but the reward is over the recorded steps 0..T and the followers active at each
    step, so it can be recomputed from ``trajectory.csv`` alone (a test does).
    """
    reward = reward or RewardConfig()
    rho = flight.rho()[flight.active]  # active follower-steps
    d, pair = flight.pair_distances()
    gap = flight.min_gap()
    acted = flight.active[1:]  # the followers that flew each step, whose reward eq. (8) is
    return {
        "steps": int(flight.steps),
        "reward": float(flight.reward[acted].mean()) if acted.any() else math.nan,
        "followers_at_start": int(flight.active[0].sum()),
        "followers_at_end": int(flight.active[-1].sum()),
        "mean_rho": float(rho.mean()) if rho.size else math.nan,
        "fraction_in_annulus": float(((rho >= reward.d1) & (rho <= reward.d2)).mean()) if rho.size else math.nan,
        "min_distance": float(np.nanmin(gap)) if np.isfinite(gap).any() else math.nan,
        "collisions": int((pair & (d < reward.collision_distance)).sum()),
        "d1": reward.d1,
        "d2": reward.d2,
        "collision_distance": reward.collision_distance,
    }


__all__ = ["flight_summary", "fly_squad"]
