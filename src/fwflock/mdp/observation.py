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

from fwflock.sim.kinematics import PHI, PSI, V, X, Y, wrap_angle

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


@lru_cache(maxsize=64)
def _after_ego(n: int, device: str) -> Tensor:
    return others_index(n, device) > torch.arange(n - 1, device=device)  # [N, N-1]: row k is slot k+1


def select_others(t: Tensor) -> Tensor:
    """``[B, N]`` -> ``[B, N, N-1]``: for each ego i, the values of every other slot, in slot order.

    Equivalent to ``t[:, others_index(N)]``, written as a select between two shifted slices so
    that it needs no gather (faster in eager mode, and vectorizable by torch.compile).
    """
    n = t.shape[1]
    after = _after_ego(n, str(t.device))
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
    # Contiguous components: elementwise ops on strided column views are slow on CPU.
    fx, fy, fpsi, fphi, fv = followers[..., :5].movedim(-1, 0).contiguous().unbind(0)  # each [B, N]
    lx, ly, lpsi = leader[:, None, X], leader[:, None, Y], leader[:, None, PSI]  # [B, 1]
    cl, sl = torch.cos(lpsi), torch.sin(lpsi)
    dx, dy = fx - lx, fy - ly  # [B, N]
    s_e = torch.stack(
        (
            cl * dx + sl * dy,  # eq. (2): s_1^e, rotated into the leader's frame
            -sl * dx + cl * dy,  # s_2^e
            wrap_angle(fpsi - lpsi),  # s_3^e = psi_e - psi_l in [-pi, pi)
            fphi,  # s_4^e = phi_e
            leader[:, None, PHI].expand_as(dx),  # s_5^e = phi_l
            leader_setpoint[:, None, 0].expand_as(dx),  # s_6^e = phi_d^l
            fv,  # s_7^e = v_e
            leader[:, None, V].expand_as(dx),  # s_8^e = v_l
            leader_setpoint[:, None, 1].expand_as(dx),  # s_9^e = v_d^l
        ),
        dim=-1,
    )  # [B, N, 9]

    ce, se = torch.cos(fpsi)[..., None], torch.sin(fpsi)[..., None]  # [B, N, 1]
    ox, oy = select_others(fx) - fx[..., None], select_others(fy) - fy[..., None]  # [B, N, N-1]
    s_o = torch.stack(
        (
            ce * ox + se * oy,  # eq. (3): s_{1,j}^o, rotated into the ego's frame
            -se * ox + ce * oy,  # s_{2,j}^o
            wrap_angle(select_others(fpsi) - fpsi[..., None]),  # s_{3,j}^o = psi_j - psi_e in [-pi, pi)
            select_others(fphi),  # s_{4,j}^o = phi_j
            select_others(fv),  # s_{5,j}^o = v_j
        ),
        dim=-1,
    )  # [B, N, N-1, 5]
    s_o_mask = select_others(active) & active[..., None]  # [B, N, N-1]
    s_o = s_o * s_o_mask[..., None]
    s_e = s_e * active[..., None]
    return Observation(s_e=s_e, s_o=s_o, s_o_mask=s_o_mask, ego_mask=active)


def unpad(obs: Observation, flock: int = 0) -> dict[int, tuple[Tensor, Tensor]]:
    """The variable-length view of one flock: ``{slot: (s_e [9], s_o [n_others, 5])}``.

    Only active followers appear; each ``s_o`` holds only the active other followers, in slot order.
    """
    out = {}
    for i in obs.ego_mask[flock].nonzero().flatten().tolist():  # per follower by design: a decentralized view
        out[i] = (obs.s_e[flock, i], obs.s_o[flock, i][obs.s_o_mask[flock, i]])
    return out
