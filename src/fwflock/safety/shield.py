"""A runtime separation shield: a simplex-style fallback on each follower, decentralized.

Each follower works in its own frame, from its own observation (eqs. 2-3: its roll and airspeed in
s^e, every other follower's relative position, relative heading, roll and airspeed in s^o), so it
uses exactly the states it has received. It predicts its closest approach to every other follower
over ``ShieldConfig.horizon`` seconds with eq. (1) (no disturbance), the others holding their roll
and airspeed (constant setpoints), itself flying the candidate action through eqs. (4)-(5):

- the candidates are the policy's action and a grid over the action box, ``roll_levels`` x
  ``speed_levels`` actions evenly from -a to +a (3 x 3: each of -a_r, 0, +a_r with each of
  -a_v, 0, +a_v), so every manoeuvre lies in the box;
- when the policy's action keeps the predicted approach at least ``margin`` from every other
  follower, it flies unchanged;
- otherwise the follower flies the candidate, among those that keep ``margin``, closest to the
  policy's action (in units of the box's half-widths; with ``manoeuvre="right"``, a right turn
  first whenever one keeps the margin); when none does, the one with the widest predicted
  separation.

With imperfect links (:mod:`fwflock.safety.links`) each other follower's state has an age: each step
of it takes ``stale_margin`` off that follower's predicted distance, and with ``stale_levels`` > 1
the prediction also flies it with each of a grid of setpoint changes it may have made since.

With ``ShieldConfig.react`` (default ``fallback``) the manoeuvre is chosen against the others'
coming action too, which no link carries: each other follower also flies each of 3 x 3 setpoint
changes of up to one action, the closest counts, and "keeps ``margin``" and "the widest predicted
separation" are against the other's worst reply (``always``: the decision to take over as well).
``tiered`` puts a tier between the two: when no candidate keeps ``margin`` against every reply, the
one with the widest worst case among those that keep it if the others hold, and when none does
that either, the widest if they hold.

Geometrically: a follower about to pass another close turns and/or changes speed away, by the
least change that restores the margin within the horizon. Both followers of a close pair decide
alone; each decides to take over assuming the other holds its roll and airspeed, and each turns away.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import torch
from torch import Tensor

from fwflock.config import ShieldConfig, SimConfig
from fwflock.mdp.observation import Observation
from fwflock.sim.kinematics import FixedWingKinematics, action_bounds, stack_features

Controller = Callable[[Observation], Tensor]


class Shield:
    """``shield(obs, actions) -> (safe actions, intervened)`` for a batch of padded observations."""

    def __init__(self, sim: SimConfig | None = None, cfg: ShieldConfig | None = None) -> None:
        self.sim, self.cfg = sim or SimConfig(), cfg or ShieldConfig()
        c = self.cfg
        self.samples = max(1, round(c.horizon / c.resolution))
        sub = max(1, math.ceil(self.sim.substeps * c.resolution / self.sim.dt))
        self.kinematics = FixedWingKinematics(dataclasses.replace(self.sim, dt=c.resolution, substeps=sub))
        a_r, a_v = action_bounds(self.sim)
        rolls = torch.linspace(-a_r, a_r, c.roll_levels) if c.roll_levels > 1 else torch.zeros(1)
        speeds = torch.linspace(-a_v, a_v, c.speed_levels) if c.speed_levels > 1 else torch.zeros(1)
        self.grid = torch.cartesian_prod(rolls, speeds)  # [K, 2]
        self.scale = torch.tensor([a_r, a_v])
        self.interventions = 0
        self.decisions = 0
        self.record: list[Tensor] | None = None

    def _roll_out(self, state: Tensor, setpoint: Tensor) -> Tensor:
        """``[..., 6]`` states and held setpoints -> ``[S, ..., 2]`` positions at each sample."""
        eta = torch.zeros((*state.shape[:-1], 3), dtype=state.dtype)
        out = []
        for _ in range(self.samples):
            state = self.kinematics.step(state, setpoint, eta)
            out.append(state[..., :2])
        return torch.stack(out)

    def closest_approach(
        self, obs: Observation, actions: Tensor, age: Tensor | None = None, react: bool = False
    ) -> Tensor:
        """``[B, N, K]`` predicted closest approach [m] of each follower to any other follower for
        each of ``K`` candidate actions ``actions [B, N, K, 2]``; +inf with no other follower.

        ``age [B, N, J]``: steps since each other follower's state was measured. Each step of age
        takes ``stale_margin`` off that follower's distance, and widens its hypotheses: it flies
        each of ``stale_levels`` x ``stale_levels`` setpoint changes of up to ``age`` actions, and
        the closest counts. ``react``: each other follower may also change its setpoints by up to
        one action in the coming step (``ShieldConfig.react``), with at least 3 x 3 hypotheses."""
        sim, cfg, s_e, s_o = self.sim, self.cfg, obs.s_e, obs.s_o
        dt = s_e.dtype
        zero = torch.zeros_like(s_e[..., 0])
        phi, v = s_e[..., 3], s_e[..., 6]  # the ego's own roll and airspeed (s_4^e, s_7^e)
        own = stack_features((zero, zero, zero, phi, v, zero))  # [B, N, 6]: the ego frame
        k = actions.shape[2]
        own = own[:, :, None].expand(-1, -1, k, -1)
        phi_d = (phi[..., None] + actions[..., 0]).clamp(-sim.roll_bound, sim.roll_bound)  # eq. (4)
        v_d = (v[..., None] + actions[..., 1]).clamp(sim.v_min, sim.v_max)  # eq. (5)
        ego_path = self._roll_out(own.contiguous(), torch.stack((phi_d, v_d), -1))  # [S, B, N, K, 2]
        ox, oy, opsi, ophi, ov = s_o.unbind(-1)  # [B, N, J]: as received, in the ego's frame
        ov_safe = torch.where(obs.s_o_mask, ov, torch.full_like(ov, sim.v_min))  # padded rows: finite
        others = stack_features((ox, oy, opsi, ophi, ov_safe, torch.zeros_like(ox)))[None]  # [1, B, N, J, 6]
        o_phi, o_v = ophi[None], ov_safe[None]
        doubt = torch.zeros_like(ov) if age is None else age.to(dt)  # steps of the other's flight to guess
        levels = cfg.stale_levels
        if react:
            doubt, levels = doubt + 1, max(levels, 3)
        if levels > 1 and bool((doubt > 0).any()):
            a_r, a_v = action_bounds(sim)
            unit = torch.linspace(-1.0, 1.0, levels, dtype=dt)
            hyp = torch.cartesian_prod(unit, unit)  # [H, 2]: roll and airspeed changes per step of doubt
            steps = doubt[None]
            o_phi = (o_phi + hyp[:, 0, None, None, None] * a_r * steps).clamp(-sim.roll_bound, sim.roll_bound)
            o_v = (o_v + hyp[:, 1, None, None, None] * a_v * steps).clamp(sim.v_min, sim.v_max)
            others = others.expand(hyp.shape[0], -1, -1, -1, -1)
        other_path = self._roll_out(others.contiguous(), torch.stack((o_phi, o_v), -1))  # [S, H, B, N, J, 2]
        other_path = other_path.permute(0, 2, 3, 1, 4, 5)  # [S, B, N, H, J, 2]
        d = torch.linalg.vector_norm(ego_path[:, :, :, :, None, None] - other_path[:, :, :, None], dim=-1)
        if age is not None:  # d: [S, B, N, K, H, J]
            d = d - (cfg.stale_margin * age.to(dt))[None, :, :, None, None, :]
        d = d.masked_fill(~obs.s_o_mask[None, :, :, None, None, :], math.inf)
        return d.amin(dim=(0, 4, 5)).to(dt)

    def __call__(self, obs: Observation, actions: Tensor, age: Tensor | None = None) -> tuple[Tensor, Tensor]:
        """The actions to fly ``[B, N, 2]`` and which followers the shield overrode ``[B, N]``.

        ``age [B, N, J]``: steps since each other follower's state was measured (from
        :meth:`fwflock.safety.links.Links.others_age`); see :meth:`closest_approach`.
        """
        m = self.cfg.margin
        act = obs.ego_mask & obs.s_o_mask.any(-1)
        react = self.cfg.react
        intervene = act & (self.closest_approach(obs, actions[:, :, None], age, react == "always")[..., 0] < m)
        self.decisions += int(obs.ego_mask.sum())
        out = actions.clone()
        if intervene.any():  # the candidates, only for the followers that need them
            b, i = intervene.nonzero(as_tuple=True)
            sub = Observation(obs.s_e[b, i][:, None], obs.s_o[b, i][:, None], obs.s_o_mask[b, i][:, None], None)
            a = actions[b, i]  # [M, 2]
            grid = self.grid.to(a.dtype)
            cands = torch.cat((a[:, None], grid.expand(a.shape[0], -1, -1)), dim=1)  # [M, 1+K, 2]
            sub_age = None if age is None else age[b, i][:, None]
            sep = self.closest_approach(sub, cands[:, None], sub_age, react != "off")[:, 0]  # [M, 1+K]
            change = ((cands - a[:, None]) / self.scale.to(a.dtype)).abs().sum(-1)
            if self.cfg.manoeuvre == "right":  # a safe right turn first (roll action +a_r: psi falls, eq. 1)
                change = change + 100.0 * (cands[..., 0] < self.scale[0].to(a.dtype) - 1e-6)
            if react == "tiered":
                # safe and nearest the policy, else safe if the others hold with the widest worst case,
                # else the widest if they hold
                held = self.closest_approach(sub, cands[:, None], sub_age)[:, 0]
                score = torch.where(sep >= m, 2e6 - change, torch.where(held >= m, 1e6 + sep, held))
            else:
                score = torch.where(sep >= m, 1e6 - change, sep)  # safe and nearest the policy, else widest
            out[b, i] = cands[torch.arange(a.shape[0]), score.argmax(-1)]
            self.interventions += int(b.numel())
        return out, intervene

    @property
    def rate(self) -> float:
        """Share of follower decisions the shield has overridden so far."""
        return self.interventions / max(1, self.decisions)

    def wrap(self, controller: Controller, record: bool = False) -> Controller:
        """``controller`` with the shield between it and the followers; ``record`` keeps flock 0's
        interventions of every call (:meth:`record_flock0`)."""
        if record:
            self.record = []

        def act(obs: Observation) -> Tensor:
            out, over = self(obs, controller(obs))
            if self.record is not None:
                self.record.append(over[0].clone())
            return out

        return act

    def record_flock0(self):
        """``[T, N]`` numpy bool: where the shield overrode flock 0's followers, step by step."""
        import numpy as np

        if not self.record:
            return np.zeros((0, 0), dtype=bool)
        return torch.stack(self.record).cpu().numpy()


__all__ = ["Shield"]
