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

``agreed`` replaces that last resort, for a pair each of whom is the other's closest (every
follower holding), by a plan both compute alike: each flies its half of the grid pair of actions
that keeps the two ``margin`` apart, and each clear of everyone else against their worst reply, by
the least change from holding, or when none does the widest. Separations count in quanta of
:data:`PLAN_QUANTUM` and ties go by the rules of the air (a right turn first), so that the two
views, which differ by rounding and by what the links delivered, choose the same plan; nothing is
sent for it. Its trigger stays each follower's own (its policy's action against the others holding).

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
from fwflock.mdp.observation import Observation, others_index
from fwflock.sim.kinematics import FixedWingKinematics, action_bounds, stack_features

Controller = Callable[[Observation], Tensor]

PLAN_QUANTUM = 0.25
"""[m] With ``react = "agreed"``, predicted separations closer than this rank alike (a grid the two
followers of a pair share, so that rounding in their own frames does not split their choice)."""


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
        # react = "agreed": each joint plan's change from holding (in half-widths), and an order between
        # plans otherwise equal: the rules of the air, a right turn first, then the airspeed held, then slower
        unit = self.grid / self.scale
        g = unit.shape[0]
        order = sorted(range(g), key=lambda k: (-unit[k, 0].item(), abs(unit[k, 1].item()), unit[k, 1].item()))
        pref = torch.empty(g)
        pref[order] = torch.arange(g, dtype=pref.dtype)
        cost = unit.abs().sum(-1)
        self.plan_cost = cost[:, None] + cost[None, :]  # [G, G]: the lower slot's action, the higher slot's
        self.plan_order = -(g * pref[:, None] + pref[None, :]) / g**2  # in (-1, 0]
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

    def _fly(self, state: Tensor, actions: Tensor) -> Tensor:
        """``state [..., 6]`` flying each of ``actions [..., K, 2]`` through eqs. (4)-(5), then holding
        those setpoints -> ``[S, ..., K, 2]`` positions at each sample."""
        sim = self.sim
        phi = (state[..., 3, None] + actions[..., 0]).clamp(-sim.roll_bound, sim.roll_bound)  # eq. (4)
        v = (state[..., 4, None] + actions[..., 1]).clamp(sim.v_min, sim.v_max)  # eq. (5)
        start = state[..., None, :].expand(*actions.shape[:-1], 6)
        return self._roll_out(start.contiguous(), torch.stack((phi, v), -1))

    def _partner(self, others: Tensor, partner: Tensor) -> Tensor:
        """``[B, N, 6]``: row ``partner [B, N]`` of ``others [B, N, J, 6]``."""
        return others.gather(2, partner[..., None, None].expand(-1, -1, 1, others.shape[-1]))[:, :, 0]

    def joint(self, obs: Observation, partner: Tensor) -> Tensor:
        """``[B, N, G, G]`` predicted closest approach [m] of each follower to one other follower
        (``partner [B, N]``, its row in s^o) when the first flies grid action ``g`` and the partner
        grid action ``h`` (each then holding its setpoints), from the states as received."""
        own = _own(obs)
        other = self._partner(_others(obs, self.sim), partner)
        grid = self.grid.to(own.dtype).expand(*own.shape[:-1], -1, -1)
        ego, mate = self._fly(own, grid), self._fly(other, grid)  # [S, B, N, G, 2]
        d = torch.linalg.vector_norm(ego[:, :, :, :, None] - mate[:, :, :, None], dim=-1)
        return d.amin(0)

    def held_pairs(self, obs: Observation) -> Tensor:
        """``[B, N, 1+J, 1+J]`` each follower's view of every pair's predicted closest approach [m]
        when all hold their roll and airspeed, itself first then its s^o rows; +inf on the diagonal
        and for padded rows."""
        everyone = torch.cat((_own(obs)[:, :, None], _others(obs, self.sim)), 2)  # [B, N, 1+J, 6]
        path = self._roll_out(everyone, everyone[..., [3, 4]])  # [S, B, N, 1+J, 2]
        d = torch.linalg.vector_norm(path[..., :, None, :] - path[..., None, :, :], dim=-1).amin(0)
        real = torch.cat((torch.ones_like(obs.s_o_mask[..., :1]), obs.s_o_mask), -1)
        eye = torch.eye(real.shape[-1], dtype=torch.bool)
        return d.masked_fill(~(real[..., :, None] & real[..., None, :]) | eye, math.inf)

    def partner_clearance(self, obs: Observation, partner: Tensor, age: Tensor | None = None) -> Tensor:
        """``[B, N, G]`` each follower's view of how close its partner (``partner [B, N]``, its row in
        s^o) would come to anyone but the two of them, flying each grid action, against their worst
        reply (:meth:`separation` with ``react``), from the states as received."""
        others = _others(obs, self.sim)
        mate = self._partner(others, partner)  # [B, N, 6]
        mask = obs.s_o_mask.scatter(2, partner[..., None], False)
        grid = self.grid.to(mate.dtype).expand(*mate.shape[:-1], -1, -1)
        return self._separation(mate, others, mask, grid, age, True).amin(-1)

    def closest_approach(
        self, obs: Observation, actions: Tensor, age: Tensor | None = None, react: bool = False
    ) -> Tensor:
        """``[B, N, K]`` predicted closest approach [m] of each follower to any other follower for
        each of ``K`` candidate actions ``actions [B, N, K, 2]``; +inf with no other follower.
        :meth:`separation` gives it to each other follower."""
        return self.separation(obs, actions, age, react).amin(-1)

    def separation(self, obs: Observation, actions: Tensor, age: Tensor | None = None, react: bool = False) -> Tensor:
        """``[B, N, K, J]`` predicted closest approach [m] of each follower to each other follower
        (in the s^o layout, eq. 3) for each of ``K`` candidate actions ``actions [B, N, K, 2]``;
        +inf for padded rows.

        ``age [B, N, J]``: steps since each other follower's state was measured. Each step of age
        takes ``stale_margin`` off that follower's distance, and widens its hypotheses: it flies
        each of ``stale_levels`` x ``stale_levels`` setpoint changes of up to ``age`` actions, and
        the closest counts. ``react``: each other follower may also change its setpoints by up to
        one action in the coming step (``ShieldConfig.react``), with at least 3 x 3 hypotheses."""
        return self._separation(_own(obs), _others(obs, self.sim), obs.s_o_mask, actions, age, react)

    def _separation(
        self, own: Tensor, others: Tensor, mask: Tensor, actions: Tensor, age: Tensor | None, react: bool
    ) -> Tensor:
        """:meth:`separation` of ``own [B, N, 6]`` from ``others [B, N, J, 6]`` where ``mask [B, N, J]``,
        all in one frame."""
        sim, cfg = self.sim, self.cfg
        dt = own.dtype
        ego_path = self._fly(own, actions)  # [S, B, N, K, 2]
        o_phi, o_v = others[..., 3][None], others[..., 4][None]
        others = others[None]  # [1, B, N, J, 6]
        doubt = torch.zeros_like(mask, dtype=dt) if age is None else age.to(dt)  # steps of the other's flight to guess
        levels = cfg.stale_levels
        if react:
            doubt, levels = (doubt + 1 if cfg.doubt == "age" else torch.ones_like(doubt)), max(levels, 3)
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
        d = d.masked_fill(~mask[None, :, :, None, None, :], math.inf)
        return d.amin(dim=(0, 4)).to(dt)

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
            per_other = self.separation(sub, cands[:, None], sub_age, react != "off")[:, 0]  # [M, 1+K, J]
            sep = per_other.amin(-1)  # [M, 1+K]
            change = ((cands - a[:, None]) / self.scale.to(a.dtype)).abs().sum(-1)
            if self.cfg.manoeuvre == "right":  # a safe right turn first (roll action +a_r: psi falls, eq. 1)
                change = change + 100.0 * (cands[..., 0] < self.scale[0].to(a.dtype) - 1e-6)
            if react == "tiered":
                # safe and nearest the policy, else safe if the others hold with the widest worst case,
                # else the widest if they hold
                held = self.closest_approach(sub, cands[:, None], sub_age)[:, 0]
                score = torch.where(sep >= m, 2e6 - change, torch.where(held >= m, 1e6 + sep, held))
            else:
                # safe and nearest the policy, else widest. `agreed` was measured with 2e6, whose float32
                # spacing (0.125) merges candidates nearer than that in `change` where 1e6's (0.0625) does not
                top = 2e6 if react == "agreed" else 1e6
                score = torch.where(sep >= m, top - change, sep)
                if react == "agreed":
                    self._agree(sub, score, per_other, sep, sub_age, i, actions.shape[1])
            out[b, i] = cands[torch.arange(a.shape[0]), score.argmax(-1)]
            self.interventions += int(b.numel())
        return out, intervene

    def _agree(
        self, sub: Observation, score: Tensor, per_other: Tensor, sep: Tensor, age: Tensor | None,
        slot: Tensor, n: int,
    ) -> None:  # fmt: skip
        """``react = "agreed"``: rewrites, in place, ``fallback``'s ``score [M, 1+K]`` of each
        candidate (the highest flies) for the ``M`` followers the shield overrides, ``sub`` their
        observations, ``per_other [M, 1+K, J]`` each candidate's separation from each other follower
        against its worst reply and ``sep [M, 1+K]`` the closest of them.

        A candidate that keeps ``margin`` against every reply wins as with ``fallback``. When none
        does, and its closest other with everyone holding (:meth:`held_pairs`) has it as its own
        closest, and its state of that partner leaves at most ``agree_age`` steps to guess, it
        flies its half of the joint plan both can compute: among the grid's pairs of actions, the
        one that keeps the two ``margin`` apart (:meth:`joint`) and each of them ``margin`` clear of
        everyone else against their worst reply (:meth:`partner_clearance` for the partner) by the
        least change from holding, else the widest (:meth:`_plan_score`), indexed by the pair's
        slots so that both read the same plan. Otherwise the widest worst case, as ``fallback``."""
        alone = ~(sep >= self.cfg.margin).any(-1)  # [M]: no candidate is safe against every reply
        if not alone.any():
            return
        pairs = self.held_pairs(sub)[:, 0]  # [M, 1+J, 1+J]: itself first, then its s^o rows
        partner = pairs[:, 0].argmin(-1) - 1  # [M]: its row in s^o
        mutual = pairs.gather(1, (1 + partner)[:, None, None].expand(-1, 1, pairs.shape[-1]))[:, 0].argmin(-1) == 0
        alone &= mutual  # each is the other's closest: both can tell they are a pair
        if age is not None:  # and its state of the partner leaves at most `agree_age` steps to guess
            alone &= age[:, 0].gather(1, partner[:, None])[:, 0] <= self.cfg.agree_age
        if not alone.any():
            return
        g = self.grid.shape[0]
        mine = per_other[:, 1:].scatter(2, partner[:, None, None].expand(-1, g, 1), math.inf).amin(-1)  # [M, G]
        theirs = self.partner_clearance(sub, partner[:, None], age)[:, 0]  # [M, G]
        d = self.joint(sub, partner[:, None])[:, 0]  # [M, G, G]: its action, the partner's
        d = torch.minimum(d, torch.minimum(mine[:, :, None], theirs[:, None, :]))
        first = slot < others_index(n)[slot, partner]  # its half is the first of the pair's (slot order)
        plan = torch.where(first[:, None, None], d, d.transpose(1, 2))  # [M, lower slot's, higher slot's]
        best = self._plan_score(plan).flatten(1).argmax(-1)  # the same for both, up to their views' differences
        own = 1 + torch.where(first, best // g, best % g)  # [M]: its half, a candidate index
        rows = alone.nonzero(as_tuple=True)[0]
        score[rows] = -math.inf
        score[rows, own[rows]] = 0.0

    def _plan_score(self, d: Tensor) -> Tensor:
        """The score of each joint plan ``[..., G, G]`` (lower slot's action, higher slot's) from its
        predicted separation ``d``: those that keep ``margin`` first, by the least change, then the
        widest; separations counted in whole quanta of :data:`PLAN_QUANTUM`, so that two followers
        whose views differ by a rounding error rank alike, and ties go by :attr:`plan_order`."""
        q = torch.floor(d.clamp(max=99.0) / PLAN_QUANTUM)  # whole quanta, at most 396
        cost, order = self.plan_cost.to(d.dtype), self.plan_order.to(d.dtype)
        return torch.where(d >= self.cfg.margin, 1e6 - 1e3 * cost, 0.0) + q + order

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
