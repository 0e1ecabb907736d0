"""Shared replay memory D (Algorithm 1), preallocated, one ring per run, stacked for P runs.

Every transition ``(s, a, r, s')`` of every follower of a run goes into that run's ring; the
variable-length s^o is stored padded to J = N-1 others, with its mask. All fields of a transition
sit side by side in one float row, so a minibatch for all P runs is one gather.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import Tensor


class Batch(NamedTuple):
    """A minibatch, each field ``[P, B, ...]``."""

    s_e: Tensor
    s_o: Tensor
    mask: Tensor
    action: Tensor
    reward: Tensor
    s2_e: Tensor
    s2_o: Tensor
    mask2: Tensor


class ReplayBuffer:
    """P ring buffers of ``capacity`` transitions each, with ``J`` padded other followers.

    Args:
        runs: P, the number of runs sharing the storage tensor (each has its own ring).
        capacity: N transitions per run.
        others: J, padded other followers per observation.
        device: torch device.
    """

    def __init__(self, runs: int, capacity: int, others: int, device: str | torch.device = "cpu") -> None:
        self.runs, self.capacity, self.others = runs, capacity, others
        j = others
        # Row layout: s_e 9 | s_o 5J | mask J | a 2 | r 1 | s2_e 9 | s2_o 5J | mask2 J
        self._sizes = [9, 5 * j, j, 2, 1, 9, 5 * j, j]
        self.row = sum(self._sizes)
        self.storage = torch.zeros(runs, capacity, self.row, device=device)
        self.pos = torch.zeros(runs, dtype=torch.long, device=device)
        self.size = torch.zeros(runs, dtype=torch.long, device=device)

    def add(
        self,
        valid: Tensor,
        s_e: Tensor,
        s_o: Tensor,
        mask: Tensor,
        action: Tensor,
        reward: Tensor,
        s2_e: Tensor,
        s2_o: Tensor,
        mask2: Tensor,
    ) -> None:
        """Store the transitions where ``valid [P, K]``; fields are ``[P, K, ...]`` (K followers)."""
        p, k = valid.shape
        rows = torch.cat(
            (
                s_e.reshape(p, k, -1),
                s_o.reshape(p, k, -1),
                mask.reshape(p, k, -1).to(self.storage.dtype),
                action.reshape(p, k, -1),
                reward.reshape(p, k, 1),
                s2_e.reshape(p, k, -1),
                s2_o.reshape(p, k, -1),
                mask2.reshape(p, k, -1).to(self.storage.dtype),
            ),
            dim=-1,
        ).to(self.storage.dtype)  # [P, K, row]
        rank = valid.long().cumsum(1) - 1  # position of each valid transition within its run
        slot = (self.pos[:, None] + rank) % self.capacity  # [P, K]
        run = torch.arange(p, device=valid.device)[:, None].expand(p, k)
        self.storage[run[valid], slot[valid]] = rows[valid]
        count = valid.sum(1)
        self.pos = (self.pos + count) % self.capacity
        self.size = torch.clamp(self.size + count, max=self.capacity)

    def sample(self, batch_size: int, generators: list[torch.Generator]) -> Batch:
        """Sample ``batch_size`` transitions per run uniformly, each run with its own generator."""
        # One small draw per run: each run keeps its own random stream (a loop over runs, not UAVs).
        u = torch.stack([torch.rand(batch_size, generator=g, device=self.storage.device) for g in generators])
        idx = (u * self.size[:, None]).long().clamp(max=self.capacity - 1)  # [P, B]
        run = torch.arange(self.runs, device=idx.device)[:, None]
        rows = self.storage[run, idx]  # [P, B, row]: one gather for every field
        f = rows.split(self._sizes, dim=-1)
        j = self.others
        pb = rows.shape[:2]
        return Batch(
            s_e=f[0],
            s_o=f[1].reshape(*pb, j, 5),
            mask=f[2] > 0.5,
            action=f[3],
            reward=f[4].squeeze(-1),
            s2_e=f[5],
            s2_o=f[6].reshape(*pb, j, 5),
            mask2=f[7] > 0.5,
        )

    def state_dict(self) -> dict[str, Tensor]:
        return {"storage": self.storage, "pos": self.pos, "size": self.size}

    def load_state_dict(self, state: dict[str, Tensor]) -> None:
        for k in ("storage", "pos", "size"):
            if state[k].shape != getattr(self, k).shape:
                raise ValueError(
                    f"replay {k} has shape {list(state[k].shape)}, expected {list(getattr(self, k).shape)}"
                )
            getattr(self, k).copy_(state[k])
