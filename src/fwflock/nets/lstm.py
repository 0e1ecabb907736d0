"""The LSTM baseline (Sui et al., after Everett et al., IROS 2018), Table II.

The other followers are fed one per step in reverse order of their distance to the ego follower:
farthest first, nearest last; the final hidden state (64 cells) is the embedding. Padded rows are
sorted first and skipped by a masked update, so they never touch the state. The cell is written
out with two dense layers (the same gates as ``nn.LSTMCell``; a test checks it) so that it runs
with stacked weights for population training.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from fwflock.config import NetConfig
from fwflock.nets.base import Dense, Embedding, register_embedding


class LSTMCell(nn.Module):
    """``nn.LSTMCell`` semantics (gates i, f, g, o) from two dense layers."""

    def __init__(self, in_dim: int, hidden: int) -> None:
        super().__init__()
        self.hidden = hidden
        self.ih = Dense(in_dim, 4 * hidden)
        self.hh = Dense(hidden, 4 * hidden)

    def forward(self, x: Tensor, h: Tensor, c: Tensor) -> tuple[Tensor, Tensor]:
        i, f, g, o = (self.ih(x) + self.hh(h)).chunk(4, dim=-1)
        c = torch.sigmoid(f) * c + torch.sigmoid(i) * torch.tanh(g)
        h = torch.sigmoid(o) * torch.tanh(c)
        return h, c


@register_embedding("lstm")
class LSTMEmbedding(Embedding):
    """Farthest-to-nearest LSTM over the other followers; output is the last hidden state."""

    def __init__(self, cfg: NetConfig, in_dim: int = 5) -> None:
        super().__init__(cfg, in_dim)
        self.cell = LSTMCell(in_dim, cfg.lstm_hidden)
        self.out_dim = cfg.lstm_hidden

    @staticmethod
    def order(s_o: Tensor, mask: Tensor) -> Tensor:
        """``[B, J]`` indices: padded rows first, then the real ones from farthest to nearest.

        The order among padded rows (skipped anyway) and among exactly equal distances is unspecified;
        a plain (not stable) sort is one that ONNX export supports.
        """
        dist = (s_o[..., 0] ** 2 + s_o[..., 1] ** 2).masked_fill(~mask, float("inf"))  # squared: same order
        return torch.argsort(dist, dim=-1, descending=True)

    def forward(self, s_o: Tensor, mask: Tensor) -> Tensor:
        x = s_o.masked_fill(~mask.unsqueeze(-1), 0.0)
        idx = self.order(x, mask)
        x = torch.gather(x, -2, idx.unsqueeze(-1).expand_as(x))
        m = torch.gather(mask, -1, idx)
        h = x.new_zeros((*x.shape[:-2], self.out_dim))
        c = torch.zeros_like(h)
        # A loop over sequence positions (at most N-1 = 9 in training), as any LSTM must run.
        for t in range(x.shape[-2]):
            h_new, c_new = self.cell(x[..., t, :], h, c)
            keep = m[..., t : t + 1]
            h = torch.where(keep, h_new, h)
            c = torch.where(keep, c_new, c)
        return h
