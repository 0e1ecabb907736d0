"""The embedding interface, its registry, and small shared pieces (activations, masked pooling).

A set embedding maps the other followers' states ``s_o [B, J, 5]`` with a validity mask ``[B, J]``
to one fixed-length vector ``[B, out_dim]`` (paper Sec. III-B). Padded rows must never change the
result, and a follower with no other followers (J = 0, or an all-false mask) must work too.
Register a new embedding in one file with :func:`register_embedding`; the actor, the critic and
the trainer find it by name.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import Tensor, nn

from fwflock.config import NetConfig
from fwflock.registry import Registry

EMBEDDINGS: Registry[Embedding] = Registry("embedding")


def register_embedding(name: str) -> Callable[[type[Embedding]], type[Embedding]]:
    """Class decorator that makes an embedding available under ``name`` (``--embedding name``)."""

    def deco(cls: type[Embedding]) -> type[Embedding]:
        cls.name = name
        return EMBEDDINGS.register(name)(cls)

    return deco


def build_embedding(cfg: NetConfig, in_dim: int = 5) -> Embedding:
    """Instantiate the embedding ``cfg.embedding``."""
    return EMBEDDINGS.lookup(cfg.embedding, "NetConfig.embedding")(cfg, in_dim)


class Embedding(nn.Module):
    """Base class: ``forward(s_o [B, J, F], mask [B, J] bool) -> [B, out_dim]``."""

    name = "base"
    out_dim: int

    def __init__(self, cfg: NetConfig, in_dim: int = 5) -> None:
        super().__init__()
        self.cfg = cfg
        self.in_dim = in_dim

    def forward(self, s_o: Tensor, mask: Tensor) -> Tensor:
        raise NotImplementedError


class Dense(nn.Linear):
    """``nn.Linear`` that also runs with stacked weights, for populations.

    With the usual ``weight [out, in]`` it is ``nn.Linear``. When a population swaps in stacked
    ``weight [P, out, in]`` and ``bias [P, out]`` (see :class:`~fwflock.nets.Population`), the input's
    leading dimensions must start with P (``[P, ..., in]``, or ``[P*M, ..., in]`` flattened with P
    outermost) and each copy's slice is multiplied by its own weights in one batched matmul.
    """

    def forward(self, x: Tensor) -> Tensor:
        return dense(x, self.weight, self.bias)


def dense(x: Tensor, w: Tensor, b: Tensor | None) -> Tensor:
    """``x @ w.T + b`` for a plain ``w [out, in]`` or stacked ``w [P, out, in]`` (see :class:`Dense`)."""
    if w.dim() == 2:
        return torch.nn.functional.linear(x, w, b)
    p = w.shape[0]
    flat = x.reshape(p, -1, x.shape[-1])  # [P, M, in]
    wt = w.transpose(1, 2)
    y = torch.bmm(flat, wt) if b is None else torch.baddbmm(b.unsqueeze(1), flat, wt)  # [P, M, out]
    return y.reshape(*x.shape[:-1], w.shape[1])


def activation(name: str) -> nn.Module:
    """An activation module by name (see ``fwflock.config.ACTIVATIONS``)."""
    return {
        "relu": nn.ReLU,
        "tanh": nn.Tanh,
        "elu": nn.ELU,
        "sigmoid": nn.Sigmoid,
        "identity": nn.Identity,
    }[name]()


def mlp(in_dim: int, widths: tuple[int, ...], last_relu: bool) -> nn.Sequential:
    """Dense layers with ReLU between them (and after the last one if ``last_relu``)."""
    layers: list[nn.Module] = []
    for k, w in enumerate(widths):
        layers.append(Dense(in_dim, w))
        if k < len(widths) - 1 or last_relu:
            layers.append(nn.ReLU())
        in_dim = w
    return nn.Sequential(*layers)


def masked_mean(x: Tensor, mask: Tensor) -> Tensor:
    """Mean of ``x [B, J, C]`` over the rows where ``mask [B, J]``; 0 where there are none."""
    m = mask.unsqueeze(-1).to(x.dtype)
    return (x * m).sum(-2) / m.sum(-2).clamp(min=1.0)


def masked_max(x: Tensor, mask: Tensor) -> Tensor:
    """Max of ``x [B, J, C]`` over the rows where ``mask [B, J]``; 0 where there are none."""
    neg = torch.finfo(x.dtype).min
    out = (
        x.masked_fill(~mask.unsqueeze(-1), neg).amax(-2)
        if x.shape[-2] > 0
        else x.new_zeros(x.shape[:-2] + x.shape[-1:])
    )
    return torch.where(mask.any(-1, keepdim=True), out, torch.zeros_like(out))


def masked_softmax(scores: Tensor, mask: Tensor) -> Tensor:
    """Softmax of ``scores [B, J]`` over the valid rows; all zeros where there are none."""
    neg = torch.finfo(scores.dtype).min
    w = torch.softmax(scores.masked_fill(~mask, neg), dim=-1)
    return w * mask.to(w.dtype)
