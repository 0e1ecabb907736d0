"""The separation shield's settings under imperfect radio links: which variant leaves fewest collisions.

Every variant flies the same flocks (one seed), the same policy and the same packets, so the
differences are the shield's. Each row: collision-steps (follower-steps closer than the collision
distance to another follower), the collision rate, the reward (eq. 9), the shield's share of
follower-steps, and the mean rho. The first row is the policy without the shield. With ``--events``
the report also lists, for each shielded variant, every pair that came closer than the collision
distance: when, how far apart it was when it chose the step's actions, whom the shield overrode,
and how old each one's last received state of the other was.

Usage::

    python experiments/shield_variants.py --checkpoint semp --followers 20 --episodes 100 --seed 7 \\
        --delay 1 --loss 0.1 --out experiments/results/safety/shield_variants.md
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import torch
from tqdm import tqdm

from fwflock.config import ConfigError, LinkConfig
from fwflock.eval.evaluate import CollisionEvent, evaluate_policy
from fwflock.eval.policy import load_policy
from shield_research import ResearchShieldConfig

OFF = {"react": "off"}
"""Each of the first variants changes one setting of ``react off`` (the others' coming action held)."""

VARIANTS: list[tuple[str, dict | None]] = [
    ("no shield", None),
    ("react off", OFF),
    ("stale_margin 0", {**OFF, "stale_margin": 0.0}),
    ("stale_margin 4 m", {**OFF, "stale_margin": 4.0}),
    ("margin 12 m", {**OFF, "margin": 12.0}),
    ("horizon 6 s", {**OFF, "horizon": 6.0}),
    ("stale_levels 3 (the others' setpoint changes)", {**OFF, "stale_levels": 3}),
    ("manoeuvre right", {**OFF, "manoeuvre": "right"}),
    ("manoeuvre right, stale_margin 0", {**OFF, "manoeuvre": "right", "stale_margin": 0.0}),
    ("react fallback (the default: the others' coming action, in the manoeuvre)", {"react": "fallback"}),
    ("react always (also in the decision to take over)", {"react": "always"}),
    ("react tiered (else the widest worst case among those safe if the others hold)", {"react": "tiered"}),
    ("react agreed (else its half of a plan agreed with the closest other; agree_age 0)", {"react": "agreed"}),
    ("react fallback, doubting only the coming step (doubt step)", {"doubt": "step"}),
    ("react agreed, doubting only the coming step", {"react": "agreed", "doubt": "step"}),
    ("react agreed on any state (agree_age 30)", {"react": "agreed", "agree_age": 30}),
    ("react agreed on any state, doubting only the coming step", {"react": "agreed", "agree_age": 30, "doubt": "step"}),
    ("react fallback, margin 10 m", {"margin": 10.0}),
    ("react fallback, margin 12 m", {"margin": 12.0}),
    ("react fallback, horizon 6 s", {"horizon": 6.0}),
]


def run(
    checkpoint: str,
    n: int,
    episodes: int,
    seed: int,
    links: LinkConfig,
    pick: list[int] | None = None,
    events: bool = False,
    leader: str = "random",
) -> list[dict]:
    pol = load_policy(checkpoint)
    rows = []
    chosen = [VARIANTS[k] for k in pick] if pick else VARIANTS
    for name, over in tqdm(chosen, desc="variants"):
        shield = None if over is None else ResearchShieldConfig(**over)
        found: list[CollisionEvent] | None = [] if events and shield is not None else None
        r = evaluate_policy(
            pol.actor, n, episodes, 180, seed, pol.sim, pol.reward, leader=leader, shield=shield, links=links,
            events=found,
        )  # fmt: skip
        rate = float(r.collision_rate.mean())
        rows.append(
            {
                "variant": name,
                "shield": None if shield is None else dataclasses.asdict(shield),
                "collision_steps": round(float(r.collision_rate.sum()) / 100 * 180 * n),
                "collision_rate": rate,
                "reward": float(r.reward.mean()),
                "shield_rate": float(r.shield_rate.mean()),
                "mean_rho": float(r.mean_rho.mean()),
                **({} if found is None else {"events": [e._asdict() for e in found]}),
            }
        )
    return rows


def table(rows: list[dict], head: str) -> str:
    out = [head, "", "| variant | collision-steps | collision rate [%] | reward | shield share | mean rho [m] |"]
    out.append("|---|---|---|---|---|---|")
    for r in rows:
        out.append(
            f"| {r['variant']} | {r['collision_steps']} | {r['collision_rate']:.4f} | {r['reward']:.2f} | "
            f"{r['shield_rate']:.4f} | {r['mean_rho']:.1f} |"
        )
    listed = [r for r in rows if "events" in r]
    if listed and not any(r["events"] for r in listed):
        out += ["", "No pair came closer than the collision distance behind the shield."]
    elif listed:
        out += ["", "Collisions behind the shield (flock, step, followers):", ""]
        out += [
            "| variant | flock | step | pair | distance [m] | at the decision [m] | overridden "
            "| age of the 2nd at the 1st / the 1st at the 2nd [steps] |"
        ]
        out.append("|---|---|---|---|---|---|---|---|")
        for r in listed:
            for e in r["events"]:
                who = ", ".join(str(k) for k, o in zip(e["pair"], e["shielded"]) if o) or "neither"
                ages = "-" if e["age"] is None else f"{e['age'][0]} / {e['age'][1]}"
                out.append(
                    f"| {r['variant']} | {e['flock']} | {e['step']} | {e['pair'][0]}-{e['pair'][1]} | "
                    f"{e['distance']:.2f} | {e['before']:.2f} | {who} | {ages} |"
                )
    return "\n".join(out) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", default="semp")
    p.add_argument("--followers", type=int, default=20)
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed", type=int, default=7)
    p.add_argument("--delay", type=int, default=1)
    p.add_argument("--loss", type=float, default=0.1)
    p.add_argument("--leader", default="random", help="the leader (a name of the suite, or random)")
    p.add_argument(
        "--intent", action=argparse.BooleanOptionalAction, default=True,
        help="packets carry the sender's chosen setpoints (LinkConfig; default: on)",
    )  # fmt: skip
    p.add_argument(
        "--commands", action=argparse.BooleanOptionalAction, default=True,
        help="the station sends the leader's commands to every follower (LinkConfig; default: on)",
    )  # fmt: skip
    p.add_argument("--pick", type=int, nargs="+", help="only these variants (0-based rows of the table)")
    p.add_argument(
        "--events", action="store_true",
        help="also list every pair closer than the collision distance behind each shielded variant",
    )  # fmt: skip
    p.add_argument("--out", help="write the table here (and the rows as JSON beside it)")
    args = p.parse_args(argv)
    try:
        if args.followers < 2 or args.episodes < 1:
            raise ConfigError("--followers must be >= 2 and --episodes >= 1")
        links = LinkConfig(delay=args.delay, loss=args.loss, intent=args.intent, commands=args.commands)
        torch.set_num_threads(1)
        if args.pick and not all(0 <= k < len(VARIANTS) for k in args.pick):
            raise ConfigError(f"--pick must be rows 0..{len(VARIANTS) - 1} (got {args.pick})")
        rows = run(
            args.checkpoint, args.followers, args.episodes, args.seed, links, args.pick, args.events, args.leader
        )
    except ConfigError as e:
        print(f"shield_variants: error: {e}", file=sys.stderr)
        return 2
    head = (
        f"# {args.checkpoint}, n = {args.followers}, {args.episodes} flocks x 180 steps, seed {args.seed}, "
        f"leader {args.leader}, "
        f"links: delay {args.delay} step(s), loss {args.loss:g}, dead reckoning"
        + (" on sent intents" if args.intent else " on held roll and airspeed")
        + (", the station's commands to every follower" if args.commands else "")
    )
    text = table(rows, head)
    print(text)
    if args.out:
        out = Path(args.out)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(text)
        out.with_suffix(".json").write_text(json.dumps(rows, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
