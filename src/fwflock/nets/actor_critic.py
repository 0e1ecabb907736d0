"""Actor and critic (paper Fig. 3): the same architecture up to the output layer.

``s^e -> Dense(se_hidden, ReLU)``; ``s^o -> Embedding``; the two are concatenated and pass through
three dense layers (``NetConfig.trunk`` with ``trunk_activations``), then the output layer: tanh for
the actor (2 values, scaled to the action box of eqs. 4-5), linear for the critic (V(s)).
Inputs are raw observations; :class:`~fwflock.nets.normalize.ObsNormalizer` runs first.

Shapes: ``s_e [B, 9]``, ``s_o [B, J, 5]``, ``mask [B, J]`` -> actor ``[B, 2]``, critic ``[B]``.
Any leading batch shape works (e.g. ``[B, N, ...]`` for every follower of a flock at once).
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn

from fwflock.config import NetConfig, RewardConfig, SimConfig
from fwflock.mdp.observation import S_E_DIM, S_O_DIM
from fwflock.nets.base import Dense, activation, build_embedding
from fwflock.nets.normalize import ObsNormalizer


class FlockNet(nn.Module):
    """The shared body of actor and critic, plus an output layer of ``out_dim`` units."""

    def __init__(
        self,
        out_dim: int,
        cfg: NetConfig | None = None,
        sim: SimConfig | None = None,
        reward: RewardConfig | None = None,
    ) -> None:
        super().__init__()
        self.cfg = cfg = cfg or NetConfig()
        self.normalizer = ObsNormalizer(sim, reward)
        self.se_layer = nn.Sequential(Dense(S_E_DIM, cfg.se_hidden), nn.ReLU())
        self.embedding = build_embedding(cfg, S_O_DIM)
        layers: list[nn.Module] = []
        width = cfg.se_hidden + self.embedding.out_dim  # Merge (concatenate)
        for w, act in zip(cfg.trunk, cfg.trunk_activations):
            layers += [Dense(width, w), activation(act)]
            width = w
        self.trunk = nn.Sequential(*layers)
        self.head = Dense(width, out_dim)

    def features(self, s_e: Tensor, s_o: Tensor, mask: Tensor) -> Tensor:
        lead = s_e.shape[:-1]
        s_e, s_o = self.normalizer(s_e, s_o)
        m = math.prod(lead)  # explicit (J = 0 makes -1 ambiguous); symbolic under torch.export
        emb = self.embedding(s_o.reshape(m, *s_o.shape[-2:]), mask.reshape(m, mask.shape[-1]))
        z = torch.cat((self.se_layer(s_e), emb.reshape(*lead, -1)), dim=-1)
        return self.trunk(z)


class Actor(FlockNet):
    """Act_theta(s): deterministic action ``[..., 2]`` = tanh(head) * (pi/18, 1) (Sec. II-C-2)."""

    action_high: Tensor  # [2] buffer: (a_r, a_v) half-widths of the action box

    def __init__(self, cfg: NetConfig | None = None, sim: SimConfig | None = None, reward: RewardConfig | None = None):
        super().__init__(2, cfg, sim, reward)
        sim = sim or SimConfig()
        self.register_buffer("action_high", torch.tensor([sim.max_roll_action, sim.max_speed_action]))

    def forward(self, s_e: Tensor, s_o: Tensor, mask: Tensor) -> Tensor:
        return torch.tanh(self.head(self.features(s_e, s_o, mask))) * self.action_high


class Critic(FlockNet):
    """V_theta(s): the state value ``[...]`` (linear output)."""

    def __init__(self, cfg: NetConfig | None = None, sim: SimConfig | None = None, reward: RewardConfig | None = None):
        super().__init__(1, cfg, sim, reward)

    def forward(self, s_e: Tensor, s_o: Tensor, mask: Tensor) -> Tensor:
        return self.head(self.features(s_e, s_o, mask)).squeeze(-1)


def parameter_count(module: nn.Module) -> int:
    """Number of trainable parameters."""
    return sum(p.numel() for p in module.parameters() if p.requires_grad)
