"""How close two followers must come, whatever they do: bounds for one pair of one flock.

The pair's states are the flock's at the reset, or with ``--at`` each one's view of the two at those
decision steps of a flight (the policy of ``--checkpoint``, with ``--shield`` behind the default
shield, through the links of ``--delay``/``--loss``). From them, under eq. (1) without disturbance,
each follower flies every plan of ``--plan`` actions from the shield's 3 x 3 grid over the action
box (eqs. 4-5; -a_r, 0, +a_r with -a_v, 0, +a_v), then holds its last setpoints, for ``--steps``
decision steps; the distance is taken at the end of each step, where the evaluation counts
collisions. The report gives:

- the best joint plan: the widest closest approach any two plans reach together, an upper bound on
  what any pair of controllers could do (coordinated and omniscient, disturbances aside);
- each follower's guarantee: the widest closest approach it can keep against the other's worst plan
  (max-min), with plans of ``--plan`` steps and of one step (the shield's: one action, then held);
- where both fly their own max-min plan.

Usage::

    python experiments/pair_bounds.py --followers 20 --episodes 200 --seed 61000 --flock 108 --pair 6 9
    python experiments/pair_bounds.py --checkpoint lstm --followers 20 --seed 61000 --leader s_turns \
        --flock 26 --pair 0 1 --at 26 27 28 --shield --delay 1 --loss 0.1
"""

from __future__ import annotations

import argparse
import dataclasses
import sys

import torch

from fwflock.config import ConfigError, LinkConfig, ScenarioConfig, ShieldConfig
from fwflock.eval.evaluate import as_controller, evaluate_policy
from fwflock.eval.policy import load_policy
from fwflock.mdp.env import FlockEnv
from fwflock.safety.shield import _others, _own  # the shield's own view of the states it received
from fwflock.sim.kinematics import FixedWingKinematics, action_bounds, action_to_setpoint


def plans(sim, length: int, steps: int) -> torch.Tensor:
    """``[9^length, steps, 2]``: every plan of ``length`` grid actions, then a = 0 (setpoints held)."""
    a_r, a_v = action_bounds(sim)
    grid = torch.cartesian_prod(torch.tensor([-a_r, 0.0, a_r]), torch.tensor([-a_v, 0.0, a_v])).double()
    pick = torch.cartesian_prod(*[torch.arange(9)] * length).view(-1, length)
    out = torch.zeros(pick.shape[0], steps, 2, dtype=torch.float64)
    out[:, :length] = grid[pick]
    return out


def fly(sim, state: torch.Tensor, plan: torch.Tensor) -> torch.Tensor:
    """Positions ``[P, steps, 2]`` at the end of each step of ``state [6]`` flying each plan."""
    kin = FixedWingKinematics(sim)
    st = state.double().expand(plan.shape[0], 6).clone()
    eta = torch.zeros(plan.shape[0], 3, dtype=torch.float64)
    out = []
    for t in range(plan.shape[1]):
        st = kin.step(st, action_to_setpoint(st, plan[:, t], sim), eta)  # eqs. (4)-(5)
        out.append(st[:, :2].clone())
    return torch.stack(out, 1)


def bounds(sim, s_i: torch.Tensor, s_j: torch.Tensor, plan: int, steps: int) -> dict[str, float]:
    """The report's numbers for followers ``s_i`` and ``s_j`` (states ``[6]``)."""
    out: dict[str, float] = {"distance": float((s_i[:2] - s_j[:2]).norm())}
    rel_v = s_j[4] * torch.stack((s_j[2].cos(), s_j[2].sin())) - s_i[4] * torch.stack((s_i[2].cos(), s_i[2].sin()))
    rel_p = s_j[:2] - s_i[:2]
    out["closing_speed"] = float(-(rel_v @ rel_p) / rel_p.norm())
    for length in sorted({plan, 1}, reverse=True):
        p = plans(sim, length, steps)
        d = (fly(sim, s_i, p)[:, None] - fly(sim, s_j, p)[None]).norm(dim=-1).amin(-1)  # [P_i, P_j]
        worst_i, worst_j = d.amin(1), d.amin(0)
        out[f"joint_{length}"] = float(d.max())
        out[f"guarantee_i_{length}"] = float(worst_i.max())
        out[f"guarantee_j_{length}"] = float(worst_j.max())
        out[f"both_maxmin_{length}"] = float(d[worst_i.argmax(), worst_j.argmax()])
    return out


def views(pol, args, links: LinkConfig | None) -> tuple[dict[int, tuple[torch.Tensor, torch.Tensor]], list]:
    """Fly the whole evaluation batch (180 steps, so that the flocks are those of ``compare``) and
    keep, at each step of ``args.at``, follower i's and j's states of the pair in their own frames
    (its own and the other's as received, eqs. 2-3): ``{step: (view of i, view of j)}``, each
    ``[2, 6]`` (itself, the other), and the pair's collision events."""
    act, step, seen = as_controller(pol.actor), [0], {}
    i, j = args.pair

    def frame(obs, me: int, other: int) -> torch.Tensor:
        row = [k for k in range(args.followers) if k != me].index(other)  # its s^o row (eq. 3)
        return torch.stack((_own(obs)[args.flock, me], _others(obs, pol.sim)[args.flock, me, row]))

    def record(obs):
        if step[0] in args.at:
            seen[step[0]] = (frame(obs, i, j), frame(obs, j, i))
        step[0] += 1
        return act(obs)

    found: list = []
    shield = ShieldConfig() if args.shield else None
    evaluate_policy(
        record, args.followers, args.episodes, 180, args.seed, pol.sim, pol.reward, leader=args.leader,
        shield=shield, links=links, events=found,
    )  # fmt: skip
    return seen, [e for e in found if e.flock == args.flock and set(e.pair) == {i, j}]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", default="semp", help="whose SimConfig flies the flock (default: semp)")
    p.add_argument("--followers", type=int, default=20)
    p.add_argument("--episodes", type=int, default=200, help="the batch the flock belongs to")
    p.add_argument("--seed", type=int, default=61000)
    p.add_argument("--leader", default="random")
    p.add_argument("--flock", type=int, required=True)
    p.add_argument("--pair", type=int, nargs=2, required=True, metavar=("I", "J"))
    p.add_argument("--plan", type=int, default=2, help="actions per plan, 1..3 (then held)")
    p.add_argument("--steps", type=int, default=6, help="decision steps flown")
    p.add_argument("--at", type=int, nargs="+", help="decision steps of a flight to start from (default: the reset)")
    p.add_argument("--shield", action="store_true", help="with --at: the flight is behind the default shield")
    p.add_argument("--delay", type=int, default=0, help="with --at: the flight's link delay [steps]")
    p.add_argument("--loss", type=float, default=0.0, help="with --at: the flight's packet loss probability")
    p.add_argument(
        "--commands", action=argparse.BooleanOptionalAction, default=True,
        help="with --at: the station sends the leader's commands to every follower (LinkConfig; default: on)",
    )  # fmt: skip
    args = p.parse_args(argv)
    try:
        if not 0 <= args.flock < args.episodes:
            raise ConfigError(f"--flock must be in 0..{args.episodes - 1} (got {args.flock})")
        if not all(0 <= k < args.followers for k in args.pair) or args.pair[0] == args.pair[1]:
            raise ConfigError(f"--pair must be two different followers in 0..{args.followers - 1} (got {args.pair})")
        if not 1 <= args.plan <= 3 or not args.plan <= args.steps <= 60:
            raise ConfigError(f"--plan must be in 1..3 and --steps in plan..60 (got {args.plan}, {args.steps})")
        if args.at and not all(0 <= t < 180 for t in args.at):
            raise ConfigError(f"--at must be decision steps in 0..179 (got {args.at})")
        links = LinkConfig(delay=args.delay, loss=args.loss, commands=args.commands)
        pol = load_policy(args.checkpoint)
        sc = dataclasses.replace(
            ScenarioConfig(), min_followers=args.followers, max_followers=args.followers, leader=args.leader
        )
        env = FlockEnv(args.episodes, pol.sim, sc, pol.reward, seed=args.seed)
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    i, j = args.pair
    if args.at:
        return _report_flight(pol, args, links)
    env.reset()
    state = env.flock.state[args.flock]
    r = bounds(pol.sim, state[1 + i], state[1 + j], args.plan, args.steps)
    print(
        f"# flock {args.flock} of {args.episodes}, n = {args.followers}, seed {args.seed}, followers {i} and {j} at "
        f"the reset: {r['distance']:.2f} m apart, closing at {r['closing_speed']:.1f} m/s; eq. (1) without "
        f"disturbance, {args.steps} steps, distances at the end of each step\n"
    )
    print("| plans | best joint [m] | guarantee of " + f"{i} [m] | guarantee of {j} [m] | both fly their max-min [m] |")
    print("|---|---|---|---|---|")
    for length in sorted({args.plan, 1}, reverse=True):
        print(
            f"| {length} action(s), then held | {r[f'joint_{length}']:.2f} | {r[f'guarantee_i_{length}']:.2f} | "
            f"{r[f'guarantee_j_{length}']:.2f} | {r[f'both_maxmin_{length}']:.2f} |"
        )
    return 0


def _report_flight(pol, args, links: LinkConfig) -> int:
    """The ``--at`` report: the bounds from each follower's view at each step asked for."""
    i, j = args.pair
    seen, met = views(pol, args, None if links.perfect else links)
    flight = (
        f"{args.checkpoint}" + (" behind the shield" if args.shield else "")
        + ("" if links.perfect else f", links delay {links.delay} step(s), loss {links.loss:g}"
           + (", the station's commands" if links.commands else ", the leader's relay"))
    )  # fmt: skip
    print(
        f"# flock {args.flock} of {args.episodes}, n = {args.followers}, seed {args.seed}, leader {args.leader}, "
        f"{flight}; followers {i} and {j}, each from its own view at the decision; eq. (1) without disturbance, "
        f"{args.steps} steps, distances at the end of each step\n"
    )
    if met:
        print("The pair met: " + ", ".join(f"step {e.step} ({e.distance:.2f} m)" for e in met) + "\n")
    print(
        f"| step | plans | distance [m] | closing [m/s] | best joint [m] | guarantee of {i} [m] | "
        f"guarantee of {j} [m] | both fly their max-min [m] |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for t in sorted(seen):
        (own_i, other_i), (own_j, other_j) = seen[t]
        ri = bounds(pol.sim, own_i, other_i, args.plan, args.steps)  # i's view
        rj = bounds(pol.sim, own_j, other_j, args.plan, args.steps)  # j's view: i is "j" there
        for length in sorted({args.plan, 1}, reverse=True):
            print(
                f"| {t} | {length} action(s), then held | {ri['distance']:.2f} | {ri['closing_speed']:.1f} | "
                f"{ri[f'joint_{length}']:.2f} | {ri[f'guarantee_i_{length}']:.2f} | "
                f"{rj[f'guarantee_i_{length}']:.2f} | {ri[f'both_maxmin_{length}']:.2f} |"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
