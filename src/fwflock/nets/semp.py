"""SEMP, the paper's embedding (Sec. III-B, Fig. 2), and CNNMP, the same without SE blocks.

Conv1's filter spans exactly one follower's 5 features with stride 5, and Conv2's filter spans
Conv1's channels, so each convolution is one dense layer applied to every follower with shared
weights; we implement them as dense layers over the last axis (``Dense``, an ``nn.Linear``; a
test checks the equivalence with ``nn.Conv1d``). Each is followed by a Squeeze-and-Excitation
block (Hu et al., CVPR 2018) whose squeeze is the mean over the followers present. Max-pooling
over followers then gives an output that is independent of the number and order of followers.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from fwflock.config import NetConfig
from fwflock.nets.base import Dense, Embedding, activation, masked_max, masked_mean, register_embedding


class SqueezeExcitation(nn.Module):
    """Channel attention over a set: ``x [B, J, C] -> x * sigmoid(W2 relu(W1 mean_j x_j))``."""

    def __init__(self, channels: int, reduction: int) -> None:
        super().__init__()
        hidden = max(1, channels // reduction)
        self.fc1 = Dense(channels, hidden)  # excitation, ReLU
        self.fc2 = Dense(hidden, channels)  # excitation, sigmoid

    def forward(self, x: Tensor, mask: Tensor) -> Tensor:
        z = masked_mean(x, mask)  # squeeze: GlobalAvgPooling over the followers present, [B, C]
        s = torch.sigmoid(self.fc2(torch.relu(self.fc1(z))))  # excitation, [B, C]
        return x * s.unsqueeze(-2)  # Multiply: channel-wise scaling


@register_embedding("semp")
class SEMP(Embedding):
    """Conv1 -> SE -> Conv2 -> SE -> MaxPooling over followers -> Flatten (Fig. 2)."""

    use_se = True

    def __init__(self, cfg: NetConfig, in_dim: int = 5) -> None:
        super().__init__(cfg, in_dim)
        c1, c2 = cfg.conv_channels
        self.conv1 = Dense(in_dim, c1)  # Conv1: kernel = stride = len(s_j^o)
        self.conv2 = Dense(c1, c2)  # Conv2: kernel = stride = Conv1's filters
        self.act = activation(cfg.conv_activation)
        self.se1 = SqueezeExcitation(c1, cfg.se_reduction) if self.use_se else None
        self.se2 = SqueezeExcitation(c2, cfg.se_reduction) if self.use_se else None
        self.out_dim = c2
        # ReLU features are >= 0, so zeroing padded rows before a plain max is an exact masked max
        # (0 when no follower is present). The max is taken by argmax + gather, whose backward is
        # one scatter (the gradient goes to the arg max, as in any max-pooling layer); amax's
        # tie-splitting backward compiles to a kernel several times slower on CPU (eager keeps amax,
        # which is faster there; the two differ only in how a tie's gradient is shared).
        self._nonneg = cfg.conv_activation in ("relu", "sigmoid")

    def forward(self, s_o: Tensor, mask: Tensor) -> Tensor:
        x = s_o.masked_fill(~mask.unsqueeze(-1), 0.0)  # padded rows can hold anything, even NaN
        h = self.act(self.conv1(x))  # [B, J, C1]
        if self.se1 is not None:
            h = self.se1(h, mask)
        h = self.act(self.conv2(h))  # [B, J, C2]
        if self.se2 is not None:
            h = self.se2(h, mask)
        if self._nonneg and h.shape[-2] > 0:
            h = h * mask.unsqueeze(-1).to(h.dtype)
            if not torch.compiler.is_compiling():
                return h.amax(-2)  # MaxPooling over followers + Flatten (eager: amax is fastest)
            arg = h.detach().argmax(-2, keepdim=True)  # [B, 1, C2]
            return torch.gather(h, -2, arg).squeeze(-2)  # the same max, compile-friendly backward
        return masked_max(h, mask)  # MaxPooling over followers + Flatten, [B, C2]


@register_embedding("cnnmp")
class CNNMP(SEMP):
    """SEMP without its two SE blocks (the paper's CNNMP baseline, Sec. IV-B)."""

    use_se = False
