"""A non-learned reference: potential-field leader-follower flocking with separation.

Each follower uses only its own observation (eqs. 2-3, the same inputs as the learned policy) and
drives the same roll and airspeed setpoints (eqs. 4-5). In the leader's frame it wants the velocity

    v* = (v_l, 0)                                   follow the leader
       + clip(k_r (rho* - rho), +-c_r) p / rho      radial pull to rho* = (d1 + d2) / 2
       + sum_j k_s (R / d_j - 1) (-o_j / d_j)       push from followers closer than R

It turns toward v*'s heading at ``heading_gain`` per radian plus the leader's own turn rate (fed
forward from phi_l), converts the turn rate to a bank angle through eq. (1)'s
``dpsi/dt = -(g / v) tan(phi)``, and flies at |v*| within [v_min, v_max]. The actions are the
differences between these setpoints and the current roll and airspeed, clipped to the action box.
Gains live in :class:`~fwflock.config.RuleConfig`.
"""

from __future__ import annotations

import torch

from fwflock.config import RewardConfig, RuleConfig, SimConfig
from fwflock.eval.rollout import Controller
from fwflock.mdp.observation import Observation
from fwflock.sim.kinematics import wrap_angle


def rule_controller(
    sim: SimConfig | None = None, reward: RewardConfig | None = None, rule: RuleConfig | None = None
) -> Controller:
    """The reference controller as a function of a batch's observations (see the module docstring)."""
    sim, reward, rule = sim or SimConfig(), reward or RewardConfig(), rule or RuleConfig()
    rho_star = 0.5 * (reward.d1 + reward.d2)

    def act(obs: Observation) -> torch.Tensor:
        s_e, s_o, mask = obs.s_e, obs.s_o, obs.s_o_mask
        px, py, dpsi, phi, v = s_e[..., 0], s_e[..., 1], s_e[..., 2], s_e[..., 3], s_e[..., 6]
        phi_l, v_l = s_e[..., 4], s_e[..., 7]
        rho = torch.hypot(px, py).clamp(min=1e-3)
        pull = (rule.radial_gain * (rho_star - rho)).clamp(-rule.max_radial_speed, rule.max_radial_speed)
        # Separation, in the ego's frame: away from each close other follower.
        ox, oy = s_o[..., 0], s_o[..., 1]
        d = torch.hypot(ox, oy).clamp(min=1e-3)
        close = mask & (d < rule.separation_radius)
        push = torch.where(close, rule.separation_gain * (rule.separation_radius / d - 1), 0.0) / d
        sx, sy = -(push * ox).sum(-1), -(push * oy).sum(-1)
        cos_e, sin_e = torch.cos(dpsi), torch.sin(dpsi)  # ego frame -> leader frame
        wx = v_l + pull * px / rho + cos_e * sx - sin_e * sy
        wy = pull * py / rho + sin_e * sx + cos_e * sy
        err = wrap_angle(torch.atan2(wy, wx) - dpsi)  # heading error, leader frame
        leader_rate = -sim.g / v_l.clamp(min=1.0) * torch.tan(phi_l)
        rate = rule.heading_gain * err + leader_rate  # desired dpsi/dt
        phi_d = torch.atan(-rate * v / sim.g).clamp(-sim.roll_bound, sim.roll_bound)  # eq. (1) inverted
        v_d = torch.hypot(wx, wy).clamp(sim.v_min, sim.v_max)
        a_r = (phi_d - phi).clamp(-sim.max_roll_action, sim.max_roll_action)
        a_v = (v_d - v).clamp(-sim.max_speed_action, sim.max_speed_action)
        a = torch.stack((a_r, a_v), -1)
        return a * obs.ego_mask.unsqueeze(-1).to(a.dtype)

    return act


__all__ = ["rule_controller"]
