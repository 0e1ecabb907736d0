"""SA, social attentive pooling (Chen et al., "Crowd-Robot Interaction", ICRA 2019), Table II.

With the layers used there: ``e_j = mlp1(s_j)`` (150-100, ReLU), ``h_j = mlp2(e_j)`` (100-50),
attention scores ``alpha_j = mlp_att([e_j, mean_k e_k])`` (100-100-1), and the embedding is the
softmax(alpha)-weighted sum of the ``h_j`` over the followers present.
"""

from __future__ import annotations

from typing import cast

from torch import Tensor

from fwflock.config import NetConfig
from fwflock.nets.base import Dense, Embedding, dense, masked_mean, masked_softmax, mlp, register_embedding


@register_embedding("sa")
class SocialAttention(Embedding):
    """Social attentive pooling; output size ``sa_mlp2[-1]`` (50 by default)."""

    def __init__(self, cfg: NetConfig, in_dim: int = 5) -> None:
        super().__init__(cfg, in_dim)
        self.mlp1 = mlp(in_dim, cfg.sa_mlp1, last_relu=True)
        self.mlp2 = mlp(cfg.sa_mlp1[-1], cfg.sa_mlp2, last_relu=False)
        self.attention = mlp(2 * cfg.sa_mlp1[-1], (*cfg.sa_attention, 1), last_relu=False)
        self.out_dim = cfg.sa_mlp2[-1]

    def forward(self, s_o: Tensor, mask: Tensor) -> Tensor:
        x = s_o.masked_fill(~mask.unsqueeze(-1), 0.0)
        e = self.mlp1(x)  # [B, J, 100]
        h = self.mlp2(e)  # [B, J, 50]
        g = masked_mean(e, mask)  # [B, 100]: mean over the crowd
        # The first attention layer on [e_j, g] is W_e e_j + (W_g g + b): the crowd's half is the
        # same for every j, so it is computed once per sample rather than J times.
        first, c = cast(Dense, self.attention[0]), e.shape[-1]  # mlp() starts with a Dense layer
        a = dense(e, first.weight[..., :c], None) + dense(g, first.weight[..., c:], first.bias).unsqueeze(-2)
        scores = self.attention[1:](a).squeeze(-1)  # [B, J]
        w = masked_softmax(scores, mask)  # [B, J]
        return (w.unsqueeze(-1) * h).sum(-2)  # [B, 50]
