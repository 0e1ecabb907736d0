"""Reward, eqs. (6)-(8), and the collision flag used by the collision-rate metric (Sec. IV-B)."""

from __future__ import annotations

import math
from typing import NamedTuple

import torch
from torch import Tensor

from fwflock.config import RewardConfig
from fwflock.mdp.observation import Observation


class Reward(NamedTuple):
    """Per-follower reward terms, each ``[B, N]`` (zero for inactive slots)."""

    total: Tensor
    """r = r_l + sum_j r_c^j, eq. (8)."""
    flocking: Tensor
    """r_l, eq. (6)."""
    collision: Tensor
    """sum_j r_c^j over active other followers, eq. (7)."""
    rho: Tensor
    """Distance to the leader rho [m]."""
    min_gap: Tensor
    """Distance to the nearest active other follower [m]; inf when there is none."""
    collided: Tensor
    """bool: the nearest other follower is closer than ``collision_distance``."""


def flocking_reward(s_e: Tensor, cfg: RewardConfig) -> tuple[Tensor, Tensor]:
    """Eq. (6) from s^e ``[..., 9]``. Returns (r_l, rho), each ``[...]``."""
    rho = torch.hypot(s_e[..., 0], s_e[..., 1])
    d_e = torch.clamp(torch.maximum(cfg.m * (cfg.d1 - rho), rho - cfg.d2), min=0.0)  # max{m(d1-rho), 0, rho-d2}
    r_l = -torch.maximum(d_e, cfg.d1 * s_e[..., 2].abs() / (math.pi * (1.0 + cfg.omega * d_e)))  # eq. (6)
    return r_l, rho


def collision_penalty(s_o: Tensor, s_o_mask: Tensor, cfg: RewardConfig) -> tuple[Tensor, Tensor]:
    """Eq. (7) summed over the other followers, from s^o ``[..., J, 5]`` and its mask ``[..., J]``.

    Returns:
        (sum_j r_c^j ``[...]``, rho_j^o ``[..., J]`` with inf where masked).
    """
    rho_o = torch.hypot(s_o[..., 0], s_o[..., 1]).masked_fill(~s_o_mask, math.inf)
    r_c = -torch.clamp(cfg.m * (cfg.d1 - rho_o), min=0.0)  # eq. (7); 0 where masked (rho = inf)
    return r_c.sum(-1), rho_o


def compute_reward(obs: Observation, cfg: RewardConfig) -> Reward:
    """Eqs. (6)-(8) and the collision flag for every follower slot."""
    r_l, rho = flocking_reward(obs.s_e, cfg)
    r_c, rho_o = collision_penalty(obs.s_o, obs.s_o_mask, cfg)
    min_gap = rho_o.amin(-1) if rho_o.shape[-1] > 0 else torch.full_like(rho, math.inf)
    ego = obs.ego_mask
    zero = torch.zeros((), dtype=r_l.dtype, device=r_l.device)
    r_l = torch.where(ego, r_l, zero)
    r_c = torch.where(ego, r_c, zero)
    return Reward(
        total=r_l + r_c,  # eq. (8)
        flocking=r_l,
        collision=r_c,
        rho=rho,
        min_gap=min_gap,
        collided=(min_gap < cfg.collision_distance) & ego,
    )
