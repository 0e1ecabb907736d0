"""The shield's research variants: ``react`` tiered and agreed, ``doubt`` step, ``manoeuvre`` right.

They were measured against the default (``react = "fallback"``) and do no better where it counts
(docs/research/); they live here, beside the experiments that measured them, as a subclass of
:class:`fwflock.safety.shield.Shield` and its config, so that the package keeps one way to shield.

Every ``fwflock`` command that takes ``--shield`` flies them through this script::

    python experiments/shield_research.py --react agreed --agree-age 30 -- \
        compare --checkpoint semp --followers 12 --episodes 20 --shield

- ``--react tiered``: when no candidate keeps ``margin`` against every reply, the one with the
  widest worst case among those that keep it if the others hold, and when none does that either,
  the widest if they hold.
- ``--react agreed``: that last resort, for a pair each of whom is the other's closest (everyone
  holding), becomes a plan both compute alike: each flies its half of the grid pair of actions that
  keeps the two ``margin`` apart, and each clear of everyone else against their worst reply, by the
  least change from holding, or when none does the widest. Separations count in quanta of
  :data:`PLAN_QUANTUM` and ties go by the rules of the air (a right turn first), so that the two
  views, which differ by rounding and by what the links delivered, choose the same plan; nothing is
  sent for it. ``--agree-age``: the most steps of the partner's flight that the follower's state of
  it may leave to guess for a joint plan (0: only states it knows every step of).
- ``--doubt step``: behind a stale state, doubt one action of the other's whatever the age (the
  default doubts age + 1).
- ``--manoeuvre right``: a right turn (roll action +a_r) whenever one keeps the margin, as in the
  rules of the air.

Their own predictions (tiered's "if the others hold", the agreed plans) fly air tracks, eq. (1)
alone; the base shield's ground tracks (``ShieldConfig.ground``) reach only the separations it
computes itself. They were measured on the kinematic model in calm air, where the two are the same.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass

import torch
from torch import Tensor

import fwflock.cli
import fwflock.cli.common
from fwflock.config import REACTS, ConfigError, ShieldConfig, field
from fwflock.mdp.observation import Observation, others_index
from fwflock.safety.shield import Shield, _others, _own

RESEARCH_REACTS = (*REACTS, "tiered", "agreed")
MANOEUVRES = ("nearest", "right")
DOUBTS = ("age", "step")

PLAN_QUANTUM = 0.25
"""[m] With ``react = "agreed"``, predicted separations closer than this rank alike (a grid the two
followers of a pair share, so that rounding in their own frames does not split their choice)."""


@dataclass(frozen=True)
class ResearchShieldConfig(ShieldConfig):
    """:class:`fwflock.config.ShieldConfig` with the research variants (see the module)."""

    react: str = field("fallback", choices=RESEARCH_REACTS)
    """As :attr:`fwflock.config.ShieldConfig.react`, or ``tiered`` or ``agreed`` (see the module)."""
    manoeuvre: str = field("nearest", choices=MANOEUVRES)
    """``nearest`` the policy's action, or ``right``: a right turn whenever one keeps the margin."""
    doubt: str = field("age", choices=DOUBTS)
    """Behind a stale state, doubt ``age`` + 1 actions of the other's, or one (``step``)."""
    agree_age: int = field(0, lo=0, hi=30, unit="steps")
    """With ``react = "agreed"``: the most steps of the partner's flight left to guess for a plan."""


class ResearchShield(Shield):
    """The shield with :class:`ResearchShieldConfig`'s variants; :meth:`Shield.build` picks it."""

    config_type = ResearchShieldConfig
    cfg: ResearchShieldConfig

    def __init__(self, sim=None, cfg: ResearchShieldConfig | None = None) -> None:
        super().__init__(sim, cfg or ResearchShieldConfig())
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

    def _doubt(self, doubt: Tensor) -> Tensor:
        return doubt + 1 if self.cfg.doubt == "age" else torch.ones_like(doubt)

    def _score(
        self, sub: Observation, cands: Tensor, per_other: Tensor, age: Tensor | None, slot: Tensor, n: int
    ) -> Tensor:
        m, react = self.cfg.margin, self.cfg.react
        sep = per_other.amin(-1)
        a = cands[:, 0]
        change = ((cands - a[:, None]) / self.scale.to(a.dtype)).abs().sum(-1)
        if self.cfg.manoeuvre == "right":  # a safe right turn first (roll action +a_r: psi falls, eq. 1)
            change = change + 100.0 * (cands[..., 0] < self.scale[0].to(a.dtype) - 1e-6)
        if react == "tiered":
            # safe and nearest the policy, else safe if the others hold with the widest worst case,
            # else the widest if they hold
            held = self.closest_approach(sub, cands[:, None], age)[:, 0]
            return torch.where(sep >= m, 2e6 - change, torch.where(held >= m, 1e6 + sep, held))
        # safe and nearest the policy, else widest. `agreed` was measured with 2e6, whose float32
        # spacing (0.125) merges candidates nearer than that in `change` where 1e6's (0.0625) does not
        top = 2e6 if react == "agreed" else 1e6
        score = torch.where(sep >= m, top - change, sep)
        if react == "agreed":
            self._agree(sub, score, per_other, sep, age, slot, n)
        return score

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


def main(argv: list[str] | None = None) -> int:
    """``shield_research.py [variant flags] -- <fwflock command>``: the command, its ``--shield``
    flying :class:`ResearchShieldConfig` with the variant flags."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--react", choices=RESEARCH_REACTS, help="overrides the command's --shield-react")
    p.add_argument("--manoeuvre", choices=MANOEUVRES, default="nearest")
    p.add_argument("--doubt", choices=DOUBTS, default="age")
    p.add_argument("--agree-age", type=int, default=0)
    p.add_argument("command", nargs=argparse.REMAINDER, help="the fwflock command line, after --")
    args = p.parse_args(argv)
    command = args.command[1:] if args.command[:1] == ["--"] else args.command
    extra = {"manoeuvre": args.manoeuvre, "doubt": args.doubt, "agree_age": args.agree_age}
    if args.react is not None:
        extra["react"] = args.react

    def config(**fields) -> ResearchShieldConfig:
        return ResearchShieldConfig(**{**fields, **extra})

    try:
        config()
    except ConfigError as e:
        print(f"shield_research: error: {e}", file=sys.stderr)
        return 2
    fwflock.cli.common.SHIELD_CONFIG = config
    try:
        return fwflock.cli.main(command)
    finally:
        fwflock.cli.common.SHIELD_CONFIG = None


if __name__ == "__main__":
    sys.exit(main())
