"""Input normalization for the networks, in one place.

Positions are divided by d2 (the annulus' outer radius), angles (headings and rolls) by pi, and
airspeeds are mapped from [v_min, v_max] to [-1, 1]. Applied as ``(x - shift) / scale`` per feature.

========  =============================================  ===========================
tensor    features                                       normalization
========  =============================================  ===========================
s^e       s1, s2 (position in the leader's frame)        / d2
s^e       s3 (heading difference), s4-s6 (rolls)         / pi
s^e       s7-s9 (airspeeds and the leader's setpoint)    (v - (v_min+v_max)/2) / ((v_max-v_min)/2)
s^o       s1, s2 (position in the ego's frame)           / d2
s^o       s3 (heading difference), s4 (roll)             / pi
s^o       s5 (airspeed)                                  as above
========  =============================================  ===========================
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn

from fwflock.config import RewardConfig, SimConfig


class ObsNormalizer(nn.Module):
    """Fixed (not learned) affine normalization of s^e ``[..., 9]`` and s^o ``[..., 5]``."""

    # Buffers, declared for the type checker (nn.Module's __getattr__ says Tensor | Module).
    se_shift: Tensor  # [9]
    se_scale: Tensor  # [9]
    so_shift: Tensor  # [5]
    so_scale: Tensor  # [5]

    def __init__(self, sim: SimConfig | None = None, reward: RewardConfig | None = None) -> None:
        super().__init__()
        sim, reward = sim or SimConfig(), reward or RewardConfig()
        v_mid, v_half = (sim.v_min + sim.v_max) / 2, (sim.v_max - sim.v_min) / 2
        d, pi = reward.d2, math.pi
        self.register_buffer("se_shift", torch.tensor([0, 0, 0, 0, 0, 0, v_mid, v_mid, v_mid], dtype=torch.float32))
        self.register_buffer("se_scale", torch.tensor([d, d, pi, pi, pi, pi, v_half, v_half, v_half]))
        self.register_buffer("so_shift", torch.tensor([0, 0, 0, 0, v_mid], dtype=torch.float32))
        self.register_buffer("so_scale", torch.tensor([d, d, pi, pi, v_half]))

    def forward(self, s_e: Tensor, s_o: Tensor) -> tuple[Tensor, Tensor]:
        return (s_e - self.se_shift) / self.se_scale, (s_o - self.so_shift) / self.so_scale
