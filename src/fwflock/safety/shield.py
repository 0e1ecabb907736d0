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
  policy's action (in units of the box's half-widths); when none does, the one with the widest
  predicted separation.

With imperfect links (:mod:`fwflock.safety.links`) each other follower's state has an age: each step
of it takes ``stale_margin`` off that follower's predicted distance, and with ``stale_levels`` > 1
the prediction also flies it with each of a grid of setpoint changes it may have made since.

With each follower's drift (its ground velocity less its air velocity, the wind it flies in) from
the caller and ``ShieldConfig.ground`` (default on), the prediction flies ground tracks: each other
follower also moves by its drift less the ego's (:func:`relative_drift`), held over the horizon, and
a sample t seconds ahead must keep ``margin + drift_error * t``. A wind common to the squad cancels
in the difference, so in steady wind the prediction is eq. (1)'s; the turbulence each UAV meets on
its own does not.

With ``ShieldConfig.react`` (default ``fallback``) the manoeuvre is chosen against the others'
coming action too, which no link carries: each other follower also flies each of 3 x 3 setpoint
changes of up to one action, the closest counts, and "keeps ``margin``" and "the widest predicted
separation" are against the other's worst reply (``always``: the decision to take over as well;
``off``: the others hold). Research variants of the choice (tiered, a plan agreed by a close pair,
a right turn first) subclass :class:`Shield` in ``experiments/shield_research.py``.

Geometrically: a follower about to pass another close turns and/or changes speed away, by the
least change that restores the margin within the horizon. Both followers of a close pair decide
alone; each decides to take over assuming the other holds its roll and airspeed, and each turns away.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import ClassVar

import torch
from torch import Tensor

from fwflock.config import ShieldConfig, SimConfig
from fwflock.mdp.observation import Observation, select_others
from fwflock.sim.kinematics import FixedWingKinematics, action_bounds, stack_features

Controller = Callable[[Observation], Tensor]


def _own(obs: Observation) -> Tensor:
    """``[B, N, 6]`` each follower's own state in its frame: at the origin, heading 0, its roll and
    airspeed (s_4^e, s_7^e)."""
    s_e = obs.s_e
    zero = torch.zeros_like(s_e[..., 0])
    return stack_features((zero, zero, zero, s_e[..., 3], s_e[..., 6], zero))


def _others(obs: Observation, sim: SimConfig) -> Tensor:
    """``[B, N, J, 6]`` the other followers' states as received, in each follower's frame (eq. 3)."""
    ox, oy, opsi, ophi, ov = obs.s_o.unbind(-1)
    ov = torch.where(obs.s_o_mask, ov, torch.full_like(ov, sim.v_min))  # padded rows: finite
    return stack_features((ox, oy, opsi, ophi, ov, torch.zeros_like(ox)))


def relative_drift(drift: Tensor, psi: Tensor) -> Tensor:
    """``[B, N, N-1, 2]`` each other follower's drift less the ego's, in the ego's frame and the s^o
    layout (eq. 3), from every follower's drift ``drift [B, N, 2]`` (x, y) [m/s] and heading
    ``psi [B, N]`` [rad], both in the world frame."""
    dx = select_others(drift[..., 0]) - drift[..., 0, None]  # [B, N, N-1]
    dy = select_others(drift[..., 1]) - drift[..., 1, None]
    c, s = torch.cos(psi)[..., None], torch.sin(psi)[..., None]
    return torch.stack((c * dx + s * dy, -s * dx + c * dy), -1)  # rotated as eq. (3) rotates positions


class Shield:
    """``shield(obs, actions) -> (safe actions, intervened)`` for a batch of padded observations.

    A subclass names the config it flies (:attr:`config_type`), and :meth:`build` picks the shield
    for a config by its type; the hooks :meth:`_doubt` and :meth:`_score` are where variants differ.
    """

    config_type: ClassVar[type[ShieldConfig]] = ShieldConfig
    _by_config: ClassVar[dict[type, type[Shield]]] = {}

    def __init_subclass__(cls, **kwargs) -> None:
        super().__init_subclass__(**kwargs)
        Shield._by_config[cls.config_type] = cls

    @staticmethod
    def build(sim: SimConfig, cfg: ShieldConfig) -> Shield:
        """The shield that flies ``cfg``: the registered subclass of the nearest config type."""
        for t in type(cfg).__mro__:
            if t in Shield._by_config:
                return Shield._by_config[t](sim, cfg)
        return Shield(sim, cfg)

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

    def _roll_out_together(self, *flights: tuple[Tensor, Tensor]) -> list[Tensor]:
        """:meth:`_roll_out` of several ``(state [..., 6], setpoint [..., 2])`` pairs of any shapes in
        one batch (a roll-out is a few thousand small ops, so each one saved counts) -> each pair's
        ``[S, ..., 2]``."""
        shapes = [state.shape[:-1] for state, _ in flights]
        state = torch.cat([s.reshape(-1, 6) for s, _ in flights])
        setpoint = torch.cat([sp.reshape(-1, 2) for _, sp in flights])
        path = self._roll_out(state, setpoint)  # [S, M, 2]
        sizes = [math.prod(shape) for shape in shapes]
        return [p.reshape(self.samples, *shape, 2) for p, shape in zip(path.split(sizes, 1), shapes, strict=True)]

    def _ego_start(self, state: Tensor, actions: Tensor) -> tuple[Tensor, Tensor]:
        """``state [..., 6]`` flying each of ``actions [..., K, 2]``: the start ``[..., K, 6]`` and, through
        eqs. (4)-(5), the setpoints held from there ``[..., K, 2]``."""
        sim = self.sim
        phi = (state[..., 3, None] + actions[..., 0]).clamp(-sim.roll_bound, sim.roll_bound)  # eq. (4)
        v = (state[..., 4, None] + actions[..., 1]).clamp(sim.v_min, sim.v_max)  # eq. (5)
        return state[..., None, :].expand(*actions.shape[:-1], 6), torch.stack((phi, v), -1)

    def _fly(self, state: Tensor, actions: Tensor) -> Tensor:
        """``state [..., 6]`` flying each of ``actions [..., K, 2]`` through eqs. (4)-(5), then holding
        those setpoints -> ``[S, ..., K, 2]`` positions at each sample."""
        start, setpoint = self._ego_start(state, actions)
        return self._roll_out(start.contiguous(), setpoint)

    def closest_approach(
        self,
        obs: Observation,
        actions: Tensor,
        age: Tensor | None = None,
        react: bool = False,
        drift: Tensor | None = None,
    ) -> Tensor:
        """``[B, N, K]`` predicted closest approach [m] of each follower to any other follower for
        each of ``K`` candidate actions ``actions [B, N, K, 2]``; +inf with no other follower.
        :meth:`separation` gives it to each other follower."""
        return self.separation(obs, actions, age, react, drift).amin(-1)

    def separation(
        self,
        obs: Observation,
        actions: Tensor,
        age: Tensor | None = None,
        react: bool = False,
        drift: Tensor | None = None,
    ) -> Tensor:
        """``[B, N, K, J]`` predicted closest approach [m] of each follower to each other follower
        (in the s^o layout, eq. 3) for each of ``K`` candidate actions ``actions [B, N, K, 2]``;
        +inf for padded rows.

        ``age [B, N, J]``: steps since each other follower's state was measured. Each step of age
        takes ``stale_margin`` off that follower's distance, and widens its hypotheses: it flies
        each of ``stale_levels`` x ``stale_levels`` setpoint changes of up to ``age`` actions, and
        the closest counts. ``react``: each other follower may also change its setpoints by up to
        one action in the coming step (``ShieldConfig.react``), with at least 3 x 3 hypotheses.
        ``drift [B, N, N-1, 2]``: each other follower's drift less the ego's, in the ego's frame
        (:func:`relative_drift`), used with ``ShieldConfig.ground``."""
        return self._separation(_own(obs), _others(obs, self.sim), obs.s_o_mask, actions, age, react, drift)

    def _separation(
        self,
        own: Tensor,
        others: Tensor,
        mask: Tensor,
        actions: Tensor,
        age: Tensor | None,
        react: bool,
        drift: Tensor | None = None,
    ) -> Tensor:
        """:meth:`separation` of ``own [B, N, 6]`` from ``others [B, N, J, 6]`` where ``mask [B, N, J]``,
        all in one frame."""
        sim, cfg = self.sim, self.cfg
        dt = own.dtype
        o_phi, o_v = others[..., 3][None], others[..., 4][None]
        others = others[None]  # [1, B, N, J, 6]
        doubt = torch.zeros_like(mask, dtype=dt) if age is None else age.to(dt)  # steps of the other's flight to guess
        levels = cfg.stale_levels
        if react:
            doubt, levels = self._doubt(doubt), max(levels, 3)
        if levels > 1 and bool((doubt > 0).any()):
            a_r, a_v = action_bounds(sim)
            unit = torch.linspace(-1.0, 1.0, levels, dtype=dt)
            hyp = torch.cartesian_prod(unit, unit)  # [H, 2]: roll and airspeed changes per step of doubt
            steps = doubt[None]
            o_phi = (o_phi + hyp[:, 0, None, None, None] * a_r * steps).clamp(-sim.roll_bound, sim.roll_bound)
            o_v = (o_v + hyp[:, 1, None, None, None] * a_v * steps).clamp(sim.v_min, sim.v_max)
            others = others.expand(hyp.shape[0], -1, -1, -1, -1)
        ego_path, other_path = self._roll_out_together(  # [S, B, N, K, 2] and [S, H, B, N, J, 2]
            self._ego_start(own, actions), (others.expand(*o_phi.shape, 6), torch.stack((o_phi, o_v), -1))
        )
        other_path = other_path.permute(0, 2, 3, 1, 4, 5)  # [S, B, N, H, J, 2]
        ground = drift is not None and cfg.ground
        if ground:  # ground tracks: the other's drift less the ego's, held, moves it by t * drift
            t = cfg.resolution * torch.arange(1, self.samples + 1, dtype=dt)  # [S] seconds ahead
            other_path = other_path + t[:, None, None, None, None, None] * drift.to(dt)[None, :, :, None]
        d = torch.linalg.vector_norm(ego_path[:, :, :, :, None, None] - other_path[:, :, :, None], dim=-1)
        if ground and cfg.drift_error > 0:  # the drift's error over t seconds: margin + drift_error * t
            d = d - (cfg.drift_error * t)[:, None, None, None, None, None]
        if age is not None:  # d: [S, B, N, K, H, J]
            d = d - (cfg.stale_margin * age.to(dt))[None, :, :, None, None, :]
        d = d.masked_fill(~mask[None, :, :, None, None, :], math.inf)
        return d.amin(dim=(0, 4)).to(dt)

    def __call__(
        self, obs: Observation, actions: Tensor, age: Tensor | None = None, drift: Tensor | None = None
    ) -> tuple[Tensor, Tensor]:
        """The actions to fly ``[B, N, 2]`` and which followers the shield overrode ``[B, N]``.

        ``age [B, N, J]``: steps since each other follower's state was measured (from
        :meth:`fwflock.safety.links.Links.others_age`); ``drift [B, N, J, 2]``: each other
        follower's drift less the ego's (:func:`relative_drift`); see :meth:`separation`.
        """
        m = self.cfg.margin
        act = obs.ego_mask & obs.s_o_mask.any(-1)
        react = self.cfg.react
        policy = self.closest_approach(obs, actions[:, :, None], age, react == "always", drift)
        intervene = act & (policy[..., 0] < m)
        self.decisions += int(obs.ego_mask.sum())
        out = actions.clone()
        if intervene.any():  # the candidates, only for the followers that need them
            b, i = intervene.nonzero(as_tuple=True)
            sub = Observation(obs.s_e[b, i][:, None], obs.s_o[b, i][:, None], obs.s_o_mask[b, i][:, None], None)
            a = actions[b, i]  # [M, 2]
            grid = self.grid.to(a.dtype)
            cands = torch.cat((a[:, None], grid.expand(a.shape[0], -1, -1)), dim=1)  # [M, 1+K, 2]
            sub_age = None if age is None else age[b, i][:, None]
            sub_drift = None if drift is None else drift[b, i][:, None]
            per_other = self.separation(sub, cands[:, None], sub_age, react != "off", sub_drift)[:, 0]  # [M, 1+K, J]
            score = self._score(sub, cands, per_other, sub_age, i, actions.shape[1])
            out[b, i] = cands[torch.arange(a.shape[0]), score.argmax(-1)]
            self.interventions += int(b.numel())
        return out, intervene

    def _doubt(self, doubt: Tensor) -> Tensor:
        """Steps of another follower's flight to guess, with ``react``, from ``doubt [B, N, J]`` its
        state's age: the age plus the coming step, the most it may have changed since."""
        return doubt + 1

    def _score(
        self, sub: Observation, cands: Tensor, per_other: Tensor, age: Tensor | None, slot: Tensor, n: int
    ) -> Tensor:
        """``[M, 1+K]`` the score of each candidate ``cands [M, 1+K, 2]`` (the policy's action first)
        for the ``M`` followers the shield overrides (``sub`` their observations, ``slot [M]`` their
        slots of ``n``); the highest flies. ``per_other [M, 1+K, J]``: each candidate's predicted
        separation from each other follower (against their worst reply with ``react``). Those that
        keep ``margin`` rank by the least change from the policy's action (in half-widths of the
        box), above all others, which rank by their separation."""
        sep = per_other.amin(-1)
        change = ((cands - cands[:, :1]) / self.scale.to(cands.dtype)).abs().sum(-1)
        return torch.where(sep >= self.cfg.margin, 1e6 - change, sep)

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


__all__ = ["Shield", "relative_drift"]
