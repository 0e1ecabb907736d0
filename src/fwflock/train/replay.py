"""Shared replay memory D (Algorithm 1), preallocated, one ring per run, stacked for P runs.

Every transition ``(s, a, r, s')`` of every follower of a run goes into that run's ring; the
variable-length s^o is stored padded to J = N-1 others, with its mask. All fields of a transition
sit side by side in one float row, so a minibatch for all P runs is one gather.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import Tensor

from fwflock.compiling import compile_static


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
        compile: ``torch.compile`` :meth:`add` (its shapes never depend on the data).
    """

    def __init__(
        self, runs: int, capacity: int, others: int, device: str | torch.device = "cpu", compile: bool = False
    ) -> None:
        self.runs, self.capacity, self.others = runs, capacity, others
        j = others
        # Row layout: s_e 9 | s_o 5J | mask J | a 2 | r 1 | s2_e 9 | s2_o 5J | mask2 J
        self._sizes = [9, 5 * j, j, 2, 1, 9, 5 * j, j]
        self.row = sum(self._sizes)
        # One spare row per run past the ring: followers that did not act write their rows there, so
        # that every step writes the same number of rows (static shapes) and no stored row is touched.
        self._store = torch.zeros(runs, capacity + 1, self.row, device=device)
        self.storage = self._store[:, :capacity]
        self.pos = torch.zeros(runs, dtype=torch.long, device=device)
        self.size = torch.zeros(runs, dtype=torch.long, device=device)
        self.add_fn = _add
        """The write as a pure function (in place on its tensor arguments), for a caller's own compiled step."""
        self._add = compile_static(_add) if compile else _add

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
        fields = (s_e, s_o, mask, action, reward, s2_e, s2_o, mask2)
        self._add(self._store, self.pos, self.size, valid, fields)

    def sample_indices(self, batch_size: int, generators: list[torch.Generator]) -> Tensor:
        """``[P, B]`` slots drawn uniformly from each run's filled part, each run with its own generator."""
        # One small draw per run: each run keeps its own random stream (a loop over runs, not UAVs).
        u = torch.stack([torch.rand(batch_size, generator=g, device=self._store.device) for g in generators])
        return (u * self.size[:, None]).long().clamp(max=self.capacity - 1)

    def sample(self, batch_size: int, generators: list[torch.Generator]) -> Batch:
        """Sample ``batch_size`` transitions per run uniformly, each run with its own generator."""
        return gather(self._store, self.sample_indices(batch_size, generators), self._sizes, self.others)

    def state_dict(self) -> dict[str, Tensor]:
        return {"storage": self.storage, "pos": self.pos, "size": self.size}

    def load_state_dict(self, state: dict[str, Tensor]) -> None:
        for k in ("storage", "pos", "size"):
            if state[k].shape != getattr(self, k).shape:
                raise ValueError(
                    f"replay {k} has shape {list(state[k].shape)}, expected {list(getattr(self, k).shape)}"
                )
            getattr(self, k).copy_(state[k])


def _add(store: Tensor, pos: Tensor, size: Tensor, valid: Tensor, fields: tuple[Tensor, ...]) -> None:
    """In place: append each run's valid rows to its ring in ``store [P, capacity + 1, row]``."""
    p, k = valid.shape
    capacity = store.shape[1] - 1
    rows = torch.cat([f.reshape(p, k, -1).to(store.dtype) for f in fields], dim=-1)  # [P, K, row]
    rank = valid.long().cumsum(1) - 1  # position of each valid transition within its run
    slot = torch.where(valid, (pos[:, None] + rank) % capacity, capacity)  # [P, K]; the spare row if not valid
    run = torch.arange(p, device=valid.device)[:, None].expand(p, k)
    store[run, slot] = rows
    count = valid.sum(1)
    pos.copy_((pos + count) % capacity)
    size.copy_(torch.clamp(size + count, max=capacity))


def gather(store: Tensor, idx: Tensor, sizes: list[int], others: int) -> Batch:
    """The minibatch at slots ``idx [P, B]`` of ``store [P, slots, row]``: one gather for every field."""
    run = torch.arange(store.shape[0], device=idx.device)[:, None]
    rows = store[run, idx]  # [P, B, row]
    f = rows.split(sizes, dim=-1)
    pb = rows.shape[:2]
    return Batch(
        s_e=f[0],
        s_o=f[1].reshape(*pb, others, 5),
        mask=f[2] > 0.5,
        action=f[3],
        reward=f[4].squeeze(-1),
        s2_e=f[5],
        s2_o=f[6].reshape(*pb, others, 5),
        mask2=f[7] > 0.5,
    )
