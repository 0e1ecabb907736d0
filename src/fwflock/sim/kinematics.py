"""Stochastic fixed-wing kinematics, eq. (1), and the action-to-setpoint rules, eqs. (4)-(5).

The state of one UAV is xi = (x, y, psi, phi, v) (paper, Sec. II-B). We carry one more column, the
roll rate p, which only the optional second-order roll response uses (it stays 0 otherwise), so
every state tensor is ``[..., 6]`` with columns :data:`X`, :data:`Y`, :data:`PSI`, :data:`PHI`,
:data:`V`, :data:`P`. Setpoints are ``[..., 2]``: (phi_d, v_d). Disturbances are ``[..., 3]``:
(eta_x, eta_y, eta_psi), held constant over one decision step.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import Tensor

from fwflock.config import SimConfig

X, Y, PSI, PHI, V, P = range(6)
STATE_DIM = 6
XI_DIM = 5  # the paper's (x, y, psi, phi, v)


def wrap_angle(a: Tensor) -> Tensor:
    """Wrap angles to [-pi, pi)."""
    return torch.remainder(a + math.pi, 2 * math.pi) - math.pi


def batch_fastest(t: Tensor) -> Tensor:
    """The same tensor, stored with its first (batch) index varying fastest in memory.

    Shape and values are unchanged: only the strides are reversed (column-major order). The
    simulator keeps its state this way because every op then runs over B contiguous values. Small
    inner dimensions (N = 10 UAVs, 5 features) otherwise leave vector units mostly idle and make
    torch.compile's CPU loops scalar; measured in ``benchmarks/sim_throughput.py``.
    """
    rev = tuple(reversed(range(t.ndim)))
    return t.permute(rev).contiguous().permute(rev)


def stack_features(cols: Sequence[Tensor]) -> Tensor:
    """``torch.stack(cols, dim=-1)``, with the result stored batch-fastest (see :func:`batch_fastest`)."""
    nd = cols[0].ndim
    rev = tuple(reversed(range(nd)))
    return torch.stack([c.permute(rev) for c in cols], 0).permute(tuple(reversed(range(nd + 1))))


def action_to_setpoint(state: Tensor, action: Tensor, cfg: SimConfig) -> Tensor:
    """Turn actions into setpoints, eqs. (4)-(5).

    Args:
        state: ``[..., 6]`` current states (only phi and v are read).
        action: ``[..., 2]`` actions (a_r [rad], a_v [m/s]), already inside the action box.
        cfg: simulator config (r_bd, v_min, v_max).

    Returns:
        ``[..., 2]`` setpoints (phi_d, v_d).
    """
    phi_d = (state[..., PHI] + action[..., 0]).clamp(-cfg.roll_bound, cfg.roll_bound)  # eq. (4)
    v_d = (state[..., V] + action[..., 1]).clamp(cfg.v_min, cfg.v_max)  # eq. (5)
    return stack_features((phi_d, v_d))


def action_bounds(cfg: SimConfig) -> tuple[float, float]:
    """Half-widths of the action box (a_r, a_v), Sec. II-C-2."""
    return cfg.max_roll_action, cfg.max_speed_action


class FixedWingKinematics:
    """Eq. (1): planar fixed-wing kinematics with autopilot lags and Gaussian disturbances.

    ``dx/dt = v cos(psi) + eta_x``, ``dy/dt = v sin(psi) + eta_y``,
    ``dpsi/dt = -(g / v) tan(phi) + eta_psi``, ``dphi/dt = f_phi(phi, phi_d)``,
    ``dv/dt = f_v(v, v_d)``. Options of ours beside the paper's form (off by default):
    ``SimConfig.turn_rate_factor`` k scales the turn rate, and ``tau_speed_down`` gives f_v its own
    lag when slowing down.

    f_v is a first-order lag with time constant tau_v. f_phi is a first-order lag with tau_phi, or,
    with ``roll_model='second_order'``, ``d2phi/dt2 = w^2 (phi_d - phi) - 2 zeta w dphi/dt``. The
    paper defers these responses to its refs. [14, 15]; the forms and constants are ours
    (:class:`~fwflock.config.SimConfig`).

    One decision step of ``cfg.dt`` seconds is integrated with ``cfg.substeps`` classical RK4
    steps; setpoints and disturbances are held over the step. Headings leave wrapped to [-pi, pi).
    """

    def __init__(self, cfg: SimConfig) -> None:
        self.cfg = cfg
        self.h = cfg.dt / cfg.substeps  # seconds per RK4 sub-step
        self.second_order = cfg.roll_model == "second_order"

    @staticmethod
    def _lag_stages(z: float | Tensor) -> tuple[float | Tensor, float | Tensor, float | Tensor, float | Tensor]:
        """RK4 on the first-order lag e' = -e / tau, in closed form (z = h / tau, a float or per-UAV).

        Returns the factors c2, c3, c4, c_next with e_stage = c * e. They are exactly the stage
        values and the update of classical RK4 for this linear ODE, so the lag rows of eq. (1) are
        integrated by the same RK4 as the rest, with a few ops instead of a dozen.
        """
        c2 = 1.0 - z / 2
        c3 = 1.0 - z / 2 * c2
        c4 = 1.0 - z * c3
        c_next = 1.0 - z / 6 * (1.0 + 2 * c2 + 2 * c3 + c4)  # = 1 - z + z^2/2 - z^3/6 + z^4/24
        return c2, c3, c4, c_next

    def step(self, state: Tensor, setpoint: Tensor, eta: Tensor, dyn: Tensor | None = None) -> Tensor:
        """Advance one decision step.

        Args:
            state: ``[..., 6]`` states.
            setpoint: ``[..., 2]`` (phi_d, v_d), held over the step.
            eta: ``[..., 3]`` disturbances (eta_x, eta_y, eta_psi), held over the step.
            dyn: optional ``[..., 4]`` (broadcastable to the UAVs) per-UAV model parameters
                (tau_roll, tau_speed, tau_speed_down, turn_rate_factor) in place of the config's
                (``ScenarioConfig.dynamics_randomization``).

        Returns:
            ``[..., 6]`` new states, headings wrapped to [-pi, pi), stored batch-fastest (see
            :func:`batch_fastest`).
        """
        cfg, h = self.cfg, self.h
        # Column views; fast when the inputs are stored batch-fastest (see batch_fastest).
        x, y, psi, phi, v, p = state.unbind(-1)
        phi_d, v_d = setpoint.unbind(-1)
        eta_x, eta_y, eta_psi = eta.unbind(-1)
        turn: float | Tensor  # a float from the config, or [...] per UAV from dyn
        if dyn is None:
            # f_v slows down with its own lag when tau_speed_down is set; the lag's exact solution
            # never crosses v_d, so the side is fixed for the whole step.
            down = cfg.tau_slowing
            tau_v = cfg.tau_speed if down == cfg.tau_speed else torch.where(v > v_d, down, cfg.tau_speed)
            cv = self._lag_stages(h / tau_v)
            cr = self._lag_stages(h / cfg.tau_roll)
            turn = -cfg.g * cfg.turn_rate_factor  # -k g of eq. (1) row 3 (k = 1: the paper's)
        else:
            tau_roll, tau_up, tau_down, k = dyn.unbind(-1)
            cv = self._lag_stages(h / torch.where(v > v_d, tau_down, tau_up))
            cr = self._lag_stages(h / tau_roll)
            turn = -cfg.g * k
        # A fixed loop over sub-steps, not over UAVs: every op is batched over [...].
        for _ in range(cfg.substeps):
            ev = v - v_d  # f_v: dv/dt = (v_d - v) / tau_v, eq. (1) row 5
            vs = (v, v_d + cv[0] * ev, v_d + cv[1] * ev, v_d + cv[2] * ev)  # v at the 4 RK4 stages
            if self.second_order:
                phis, p_next, phi_next = self._roll_second_order(phi, p, phi_d)
            else:
                er = phi - phi_d  # f_phi: dphi/dt = (phi_d - phi) / tau_phi, eq. (1) row 4
                phis = (phi, phi_d + cr[0] * er, phi_d + cr[1] * er, phi_d + cr[2] * er)
                phi_next, p_next = phi_d + cr[3] * er, p
            psi_s = psi
            for s, w in enumerate((1.0, 2.0, 2.0, 1.0)):  # the four RK4 stages
                kx = torch.addcmul(eta_x, vs[s], torch.cos(psi_s))  # eq. (1) row 1: v cos(psi) + eta_x
                ky = torch.addcmul(eta_y, vs[s], torch.sin(psi_s))  # eq. (1) row 2: v sin(psi) + eta_y
                # row 3: -k (g/v) tan(phi) + eta_psi; turn is a tensor exactly when dyn is given
                if isinstance(turn, Tensor):
                    kpsi = torch.addcdiv(eta_psi, turn * torch.tan(phis[s]), vs[s])
                else:
                    kpsi = torch.addcdiv(eta_psi, torch.tan(phis[s]), vs[s], value=turn)
                if s == 0:  # the first stage starts the weighted sums
                    acc_x, acc_y, acc_psi = kx, ky, kpsi
                else:
                    acc_x = acc_x.add(kx, alpha=w)
                    acc_y = acc_y.add(ky, alpha=w)
                    acc_psi = acc_psi.add(kpsi, alpha=w)
                if s < 3:
                    psi_s = psi.add(kpsi, alpha=h if s == 2 else h / 2)
            x = x.add(acc_x, alpha=h / 6)
            y = y.add(acc_y, alpha=h / 6)
            psi = psi.add(acc_psi, alpha=h / 6)
            phi, p = phi_next, p_next
            v = v_d + cv[3] * ev
        return stack_features((x, y, wrap_angle(psi), phi, v, p))

    def _roll_second_order(self, phi: Tensor, p: Tensor, phi_d: Tensor) -> tuple[tuple[Tensor, ...], Tensor, Tensor]:
        """Generic RK4 stages of the second-order roll response (phi, p); returns (phi stages, p', phi')."""
        cfg, h = self.cfg, self.h
        w2, c = cfg.roll_omega**2, 2 * cfg.roll_zeta * cfg.roll_omega

        def rate(ph: Tensor, pp: Tensor) -> tuple[Tensor, Tensor]:
            return pp, w2 * (phi_d - ph) - c * pp  # eq. (1) row 4, second-order f_phi

        k1 = rate(phi, p)
        s2 = (phi + h / 2 * k1[0], p + h / 2 * k1[1])
        k2 = rate(*s2)
        s3 = (phi + h / 2 * k2[0], p + h / 2 * k2[1])
        k3 = rate(*s3)
        s4 = (phi + h * k3[0], p + h * k3[1])
        k4 = rate(*s4)
        phi_next = phi + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        p_next = p + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        return (phi, s2[0], s3[0], s4[0]), p_next, phi_next
