"""Fly one flock with a follower controller and record the flight."""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

import numpy as np
import torch

from fwflock.mdp.env import FlockEnv
from fwflock.mdp.observation import Observation

Controller = Callable[[Observation], torch.Tensor]
"""Maps the padded observation of a batch to ``[B, N, 2]`` actions."""


@dataclass
class Flight:
    """A recorded flight of flock 0 of an env. Arrays are numpy, time first."""

    states: np.ndarray
    """``[T+1, 1+N, 5]`` (x, y, psi, phi, v) of the leader (index 0) and the follower slots."""
    active: np.ndarray
    """``[T+1, N]`` bool, which followers were in the squad."""
    reward: np.ndarray
    """``[T, N]`` eq. (8) per follower per step (0 where inactive)."""
    collided: np.ndarray
    """``[T, N]`` bool collision flags."""
    shielded: np.ndarray | None = None
    """``[T, N]`` bool, where the separation shield replaced the policy's action (None: no shield)."""

    @property
    def steps(self) -> int:
        return self.reward.shape[0]

    def rho(self) -> np.ndarray:
        """``[T+1, N]`` distance of each follower to the leader [m]; NaN where inactive."""
        d = np.linalg.norm(self.states[:, 1:, :2] - self.states[:, :1, :2], axis=-1)
        return np.where(self.active, d, np.nan)

    def pair_distances(self) -> tuple[np.ndarray, np.ndarray]:
        """``[T+1, N, N]`` distances between follower slots [m], and which entries are pairs of
        active followers (each pair once: i < j)."""
        pos = self.states[:, 1:, :2]
        d = np.linalg.norm(pos[:, :, None] - pos[:, None, :], axis=-1)
        n = d.shape[1]
        pair = self.active[:, :, None] & self.active[:, None, :] & np.triu(np.ones((n, n), dtype=bool), 1)[None]
        return d, pair

    def min_gap(self) -> np.ndarray:
        """``[T+1]`` minimum distance between active followers [m]; NaN with fewer than two."""
        d, pair = self.pair_distances()
        d = np.where(pair, d, np.inf).min(axis=(1, 2))
        return np.where(np.isfinite(d), d, np.nan)

    def write_csv(self, path: str | Path | TextIO) -> None:
        """One row per UAV per step: ``step, uav, role, active, x, y, psi, phi, v``, to a file or text stream."""
        with contextlib.nullcontext(path) if hasattr(path, "write") else open(path, "w", newline="") as fh:
            fh.write(CSV_HEADER)
            for t in range(self.states.shape[0]):
                fh.write(csv_step(t, self.states[t], self.active[t]))


CSV_HEADER = "step,uav,role,active,x,y,psi,phi,v\r\n"
"""The header of :meth:`Flight.write_csv` (CSV's own CRLF line ends)."""


def csv_step(t: int, states: np.ndarray, active: np.ndarray) -> str:
    """The rows of step ``t`` in :meth:`Flight.write_csv`'s format: ``states`` ``[1+N, 5]``, ``active`` ``[N]``."""
    rows = [f"{t},0,leader,1,{','.join(f'{v:.6g}' for v in states[0])}\r\n"]
    for u in range(1, states.shape[0]):
        rows.append(f"{t},{u},follower,{int(active[u - 1])},{','.join(f'{v:.6g}' for v in states[u])}\r\n")
    return "".join(rows)


def fly(env: FlockEnv, controller: Controller, steps: int, **reset_kwargs) -> Flight:
    """Reset ``env`` with ``reset_kwargs``, fly ``steps`` decision steps, and record flock 0."""
    obs = env.reset(**reset_kwargs)
    f = env.flock
    states = [f.state[0, :, :5].cpu().numpy().copy()]
    active = [f.active[0].cpu().numpy().copy()]
    rewards, collided = [], []
    for _ in range(steps):
        res = env.step(controller(obs))
        obs = res.obs
        states.append(f.state[0, :, :5].cpu().numpy().copy())
        active.append(f.active[0].cpu().numpy().copy())
        rewards.append(res.reward.total[0].cpu().numpy().copy())
        collided.append(res.reward.collided[0].cpu().numpy().copy())
    n = env.n_slots
    return Flight(
        states=np.stack(states),
        active=np.stack(active),
        reward=np.stack(rewards) if rewards else np.zeros((0, n)),
        collided=np.stack(collided) if collided else np.zeros((0, n), dtype=bool),
    )


def random_controller(env: FlockEnv, seed: int = 0) -> Controller:
    """Uniform random actions from the action box (an untrained baseline)."""
    gen = torch.Generator(device=env.flock.device).manual_seed(seed)
    high = env.flock.action_high

    def act(obs: Observation) -> torch.Tensor:
        u = torch.rand((*obs.s_e.shape[:2], 2), generator=gen, device=high.device, dtype=high.dtype)
        return (2 * u - 1) * high

    return act


def zero_controller(obs: Observation) -> torch.Tensor:
    """Hold the current roll and airspeed (a = 0)."""
    return torch.zeros((*obs.s_e.shape[:2], 2), dtype=obs.s_e.dtype, device=obs.s_e.device)
