"""``fwflock fly`` and ``fwflock squad``: one flight, and the dynamic-squad test (Fig. 5)."""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

from fwflock import checks
from fwflock.cli.common import (
    LEADER_HELP,
    MAX_FLOCK,
    MAX_STEPS,
    add_force,
    add_set,
    add_shield,
    add_source,
    leader_names,
    parse_set,
    policy_source,
    shield_config,
)
from fwflock.config import ConfigError, split_overrides

FLY_CONTROLLERS = ("random", "zero")


def _cmd_fly(args: argparse.Namespace) -> int:
    import torch

    from fwflock.eval.plots import plot_flight
    from fwflock.eval.rollout import fly, random_controller, zero_controller
    from fwflock.mdp.env import FlockEnv
    from fwflock.sim.scenarios import join_schedule

    if args.followers < 1:
        raise ConfigError(f"--followers must be >= 1 (got {args.followers})")
    if args.join < 0:
        raise ConfigError(f"--join must be >= 0 (got {args.join})")
    if args.steps < 1:
        raise ConfigError(f"--steps must be >= 1 (got {args.steps})")
    if args.join and not 1 <= args.join_at < args.steps:
        raise ConfigError(f"--join-at must be in [1, {args.steps - 1}] (got {args.join_at})")
    if args.followers + args.join > MAX_FLOCK:
        raise ConfigError(f"--followers + --join must be at most {MAX_FLOCK} (got {args.followers + args.join})")
    if args.steps > MAX_STEPS:
        raise ConfigError(f"--steps must be at most {MAX_STEPS} (got {args.steps})")
    leader_names([args.leader], suite=False)
    torch.manual_seed(args.seed)  # the only global seeding; the env owns its generator
    n = args.followers + args.join
    overrides = {"max_followers": n, "min_followers": 1, "max_steps": args.steps, "leader": args.leader}
    given = parse_set(args.set)
    for key, flag in (("max_followers", "--followers/--join"), ("min_followers", "--followers"),
                      ("max_steps", "--steps"), ("leader", "--leader")):  # fmt: skip
        if key in given:
            raise ConfigError(f"--set {key}: fly sets it from {flag}; give that instead")
    overrides.update(given)
    sim, scenario, reward = split_overrides(overrides)
    env = FlockEnv(1, sim, scenario, reward, seed=args.seed)
    controller = random_controller(env, args.seed) if args.controller == "random" else zero_controller
    join = torch.tensor(join_schedule(args.followers, args.join, args.join_at))
    flight = fly(env, controller, args.steps, join_step=join)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    fig = plot_flight(flight, out / "flight.png", reward, title=f"{args.controller} followers, {args.leader} leader")
    flight.write_csv(out / "trajectory.csv")
    config = {
        "command": "fly",
        "args": {k: v for k, v in vars(args).items() if k not in ("func", "outputs")},
        "sim": dataclasses.asdict(sim),
        "scenario": dataclasses.asdict(scenario),
        "reward": dataclasses.asdict(reward),
    }
    (out / "config.json").write_text(json.dumps(config, indent=2))
    mean_r = float(flight.reward[flight.active[1:]].mean())
    print(f"flew {args.steps} steps with {args.followers}+{args.join} followers ({args.controller} controller)")
    print(f"mean reward per follower-step: {mean_r:.2f}; collisions: {int(flight.collided.sum())}")
    print(f"figure: {fig}\ntrajectory: {out / 'trajectory.csv'}\nconfig: {out / 'config.json'}")
    return 0


def _cmd_squad(args: argparse.Namespace) -> int:
    import torch

    from fwflock.eval.plots import animate_flight, plot_flight
    from fwflock.eval.squad import flight_summary, fly_squad

    if args.initial < 1 or args.join < 0 or args.steps < 1:
        raise ConfigError("--initial must be >= 1, --join >= 0 and --steps >= 1")
    if args.initial + args.join > MAX_FLOCK or args.steps > MAX_STEPS:
        raise ConfigError(
            f"--initial + --join must be at most {MAX_FLOCK} and --steps at most {MAX_STEPS} "
            f"(got {args.initial + args.join} and {args.steps})"
        )
    if args.join and not 1 <= args.join_at < args.steps:
        raise ConfigError(f"--join-at must be in [1, {args.steps - 1}] (got {args.join_at})")
    torch.set_num_threads(args.threads)
    leader_names([args.leader], suite=False)
    ctrl, sim, reward, what = policy_source(args)
    guard = None
    if (shield := shield_config(args)) is not None:
        from fwflock.safety.shield import Shield

        guard = Shield.build(sim, shield)
        ctrl = guard.wrap(ctrl, record=True)
        what += ", shielded"
    flight = fly_squad(
        ctrl, sim, reward, seed=args.seed, initial=args.initial, join=args.join, join_at=args.join_at,
        steps=args.steps, leader=args.leader,
    )  # fmt: skip
    if guard is not None:
        flight.shielded = guard.record_flock0()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    title = f"{what}: {args.initial} followers, {args.join} join at step {args.join_at}"
    fig = plot_flight(flight, out / "squad.png", reward, title=title if len(title) < 100 else "")
    flight.write_csv(out / "trajectory.csv")
    summary = {"source": what, "seed": args.seed, **flight_summary(flight, reward)}
    if guard is not None:
        summary["shield_rate"] = guard.rate
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    print(json.dumps(summary, indent=2))
    print(f"figure: {fig}\ntrajectory: {out / 'trajectory.csv'}\nsummary: {out / 'summary.json'}")
    if not args.no_gif:
        print(f"animation: {animate_flight(flight, out / 'squad.gif', reward)}")
    return 0


def add_fly(sub: argparse._SubParsersAction) -> None:
    fly = sub.add_parser("fly", help="fly one simulated flock and write a trajectory plot")
    fly.add_argument("--followers", type=int, default=4, help="followers present from step 0")
    fly.add_argument("--join", type=int, default=0, help="followers that join mid-flight")
    fly.add_argument("--join-at", type=int, default=100, help="step at which the --join followers join")
    fly.add_argument("--steps", type=int, default=200, help="decision steps (seconds) to fly")
    fly.add_argument("--seed", type=checks.seed, default=0, help="random seed")
    fly.add_argument("--leader", default="random", help=LEADER_HELP)
    fly.add_argument("--controller", choices=FLY_CONTROLLERS, default="random", help="follower controller")
    fly.add_argument("--out", default="runs/fly", help="output folder")
    add_set(fly, "SimConfig/ScenarioConfig/RewardConfig")
    fly.set_defaults(func=_cmd_fly)
    add_force(fly)


def add_squad(sub: argparse._SubParsersAction) -> None:
    sq = sub.add_parser("squad", help="the dynamic-squad test (Fig. 5): 4 followers, 4 more join at step 100")
    add_source(sq)
    sq.add_argument("--out", default="runs/squad", help="output folder")
    sq.add_argument("--seed", type=checks.seed, default=0, help="random seed of the flight")
    sq.add_argument("--initial", type=int, default=4, help="followers from step 0")
    sq.add_argument("--join", type=int, default=4, help="followers that join")
    sq.add_argument("--join-at", type=int, default=100, help="step at which they join")
    sq.add_argument("--steps", type=int, default=200, help="steps (seconds) to fly")
    sq.add_argument("--leader", default="random", help=LEADER_HELP)
    sq.add_argument("--no-gif", action="store_true", help="skip the animated GIF")
    add_shield(sq)
    sq.add_argument("--threads", type=checks.THREADS, default=1, help="torch threads")
    sq.set_defaults(func=_cmd_squad)
    add_force(sq)
