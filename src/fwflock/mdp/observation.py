"""Each follower's state: the ego-leader joint state s^e (eq. 2) and the other followers s^o (eq. 3).

Padded layout, batch first: ``s_e [B, N, 9]``; ``s_o [B, N, N-1, 5]``, where row ``k`` of ego ``i``
is slot ``k`` if ``k < i`` else slot ``k + 1`` (every slot but the ego, in slot order); and
``s_o_mask [B, N, N-1]``, true where that other follower is active (and so is the ego). Padded
entries are zero. :func:`unpad` gives the variable-length view for decentralized use.
"""

from __future__ import annotations

from functools import lru_cache
from typing import NamedTuple

import torch
from torch import Tensor

from fwflock.sim.kinematics import PHI, PSI, V, X, Y, stack_features, wrap_angle

S_E_DIM = 9
S_O_DIM = 5


class Observation(NamedTuple):
    """Padded observations of every follower slot of every flock."""

    s_e: Tensor
    """``[B, N, 9]`` ego-follower/leader joint state, eq. (2)."""
    s_o: Tensor
    """``[B, N, N-1, 5]`` ego-follower/other-follower joint states, eq. (3); zero where masked."""
    s_o_mask: Tensor
    """``[B, N, N-1]`` bool, which rows of ``s_o`` are real."""
    ego_mask: Tensor
    """``[B, N]`` bool, which ego followers are active."""


@lru_cache(maxsize=64)
def _others_index(n: int, device: str) -> Tensor:
    ar = torch.arange(n - 1, device=device)
    i = torch.arange(n, device=device)[:, None]
    return ar[None, :] + (ar[None, :] >= i).long()  # [N, N-1]: every slot but i, in order


def others_index(n: int, device: torch.device | str = "cpu") -> Tensor:
    """``[N, N-1]`` long: row i lists the slots other than i, in increasing order."""
    return _others_index(n, str(torch.device(device)))


def select_others(t: Tensor) -> Tensor:
    """``[B, N]`` -> ``[B, N, N-1]``: for each ego i, the values of every other slot, in slot order.

    Equivalent to ``t[:, others_index(N)]``, written as a select between two shifted slices so
    that it needs no gather (faster in eager mode, and vectorizable by torch.compile).
    """
    n = t.shape[1]
    k, i = torch.arange(n - 1, device=t.device), torch.arange(n, device=t.device)
    after = k[None, :] >= i[:, None]  # [N, N-1]: row k of ego i is slot k+1 (past the ego) or slot k
    return torch.where(after, t[:, None, 1:], t[:, None, : n - 1])


def observe(leader: Tensor, leader_setpoint: Tensor, followers: Tensor, active: Tensor) -> Observation:
    """Build eqs. (2)-(3) for every follower slot.

    Args:
        leader: ``[B, 6]`` leader states.
        leader_setpoint: ``[B, 2]`` leader setpoints (phi_d^l, v_d^l).
        followers: ``[B, N, 6]`` follower states.
        active: ``[B, N]`` bool active slots.

    Returns:
        The padded :class:`Observation`.
    """
    fx, fy, fpsi, fphi, fv = followers[..., :5].unbind(-1)  # each [B, N]
    lx, ly, lpsi = leader[:, None, X], leader[:, None, Y], leader[:, None, PSI]  # [B, 1]
    cl, sl = torch.cos(lpsi), torch.sin(lpsi)
    dx, dy = fx - lx, fy - ly  # [B, N]
    ego = active.to(fx.dtype)  # zeroes inactive rows
    s_e = stack_features(
        (
            (cl * dx + sl * dy) * ego,  # eq. (2): s_1^e, rotated into the leader's frame
            (-sl * dx + cl * dy) * ego,  # s_2^e
            wrap_angle(fpsi - lpsi) * ego,  # s_3^e = psi_e - psi_l in [-pi, pi)
            fphi * ego,  # s_4^e = phi_e
            leader[:, None, PHI] * ego,  # s_5^e = phi_l
            leader_setpoint[:, None, 0] * ego,  # s_6^e = phi_d^l
            fv * ego,  # s_7^e = v_e
            leader[:, None, V] * ego,  # s_8^e = v_l
            leader_setpoint[:, None, 1] * ego,  # s_9^e = v_d^l
        )
    )  # [B, N, 9]

    ce, se = torch.cos(fpsi)[..., None], torch.sin(fpsi)[..., None]  # [B, N, 1]
    ox, oy = select_others(fx) - fx[..., None], select_others(fy) - fy[..., None]  # [B, N, N-1]
    s_o_mask = select_others(active) & active[..., None]  # [B, N, N-1]
    real = s_o_mask.to(fx.dtype)  # zeroes padded rows
    s_o = stack_features(
        (
            (ce * ox + se * oy) * real,  # eq. (3): s_{1,j}^o, rotated into the ego's frame
            (-se * ox + ce * oy) * real,  # s_{2,j}^o
            wrap_angle(select_others(fpsi) - fpsi[..., None]) * real,  # s_{3,j}^o = psi_j - psi_e in [-pi, pi)
            select_others(fphi) * real,  # s_{4,j}^o = phi_j
            select_others(fv) * real,  # s_{5,j}^o = v_j
        )
    )  # [B, N, N-1, 5]
    return Observation(s_e=s_e, s_o=s_o, s_o_mask=s_o_mask, ego_mask=active)


def observe_received(
    own: Tensor, leader: Tensor, leader_setpoint: Tensor, others: Tensor, active: Tensor
) -> Observation:
    """Eqs. (2)-(3) from what each follower has received, not from one shared truth.

    Args:
        own: ``[B, N, 6]`` each follower's own state (known exactly).
        leader: ``[B, N, 6]`` the leader's state as follower i received it.
        leader_setpoint: ``[B, N, 2]`` the leader's setpoints as follower i received them.
        others: ``[B, N, N, 6]`` slot j's state as follower i received it (row i, column j; the
            diagonal is ignored).
        active: ``[B, N]`` bool active slots.

    With every view equal to the truth this is :func:`observe` exactly (tested).
    """
    n = own.shape[1]
    fx, fy, fpsi, fphi, fv = own[..., :5].unbind(-1)  # [B, N]
    lx, ly, lpsi = leader[..., X], leader[..., Y], leader[..., PSI]  # [B, N]
    cl, sl = torch.cos(lpsi), torch.sin(lpsi)
    dx, dy = fx - lx, fy - ly
    ego = active.to(fx.dtype)
    s_e = stack_features(
        (
            (cl * dx + sl * dy) * ego,  # eq. (2), as in observe(), with the leader as received
            (-sl * dx + cl * dy) * ego,
            wrap_angle(fpsi - lpsi) * ego,
            fphi * ego,
            leader[..., PHI] * ego,
            leader_setpoint[..., 0] * ego,
            fv * ego,
            leader[..., V] * ego,
            leader_setpoint[..., 1] * ego,
        )
    )
    idx = others_index(n, own.device)  # [N, N-1]
    rows = torch.arange(n, device=own.device)[:, None].expand(n, n - 1)
    seen = others[:, rows, idx]  # [B, N, N-1, 6]: every other slot as ego i received it
    ox, oy = seen[..., X] - fx[..., None], seen[..., Y] - fy[..., None]
    ce, se = torch.cos(fpsi)[..., None], torch.sin(fpsi)[..., None]
    s_o_mask = select_others(active) & active[..., None]
    real = s_o_mask.to(fx.dtype)
    s_o = stack_features(
        (
            (ce * ox + se * oy) * real,  # eq. (3), as in observe()
            (-se * ox + ce * oy) * real,
            wrap_angle(seen[..., PSI] - fpsi[..., None]) * real,
            seen[..., PHI] * real,
            seen[..., V] * real,
        )
    )
    return Observation(s_e=s_e, s_o=s_o, s_o_mask=s_o_mask, ego_mask=active)


def unpad(obs: Observation, flock: int = 0) -> dict[int, tuple[Tensor, Tensor]]:
    """The variable-length view of one flock: ``{slot: (s_e [9], s_o [n_others, 5])}``.

    Only active followers appear; each ``s_o`` holds only the active other followers, in slot order.
    """
    out = {}
    for i in obs.ego_mask[flock].nonzero().flatten().tolist():  # per follower by design: a decentralized view
        out[i] = (obs.s_e[flock, i], obs.s_o[flock, i][obs.s_o_mask[flock, i]])
    return out
