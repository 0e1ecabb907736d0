"""``fwflock evaluate``, ``compare`` and ``robustness``: the test protocol, side by side, under imperfect links."""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path
from typing import Any

from fwflock import checks
from fwflock.cli.common import (
    add_force,
    add_intent,
    add_shield,
    add_source,
    add_wind,
    cells_bar,
    check_grid,
    describe,
    describe_wind,
    evaluation_args,
    leader_names,
    link_config,
    policy_source,
    scenario_config,
    shield_config,
)
from fwflock.config import ConfigError


def _cmd_evaluate(args: argparse.Namespace) -> int:

    from fwflock.eval.evaluate import evaluate_table, format_table

    leaders, path = evaluation_args(args)
    ctrl, sim, reward, what = policy_source(args)
    shield, links, scenario = shield_config(args), link_config(args), scenario_config(args)
    with cells_bar(len(leaders) * len(args.followers), args.no_progress) as bar:
        rows = evaluate_table(
            ctrl, args.followers, episodes=args.episodes, steps=args.steps, seed=args.seed, sim=sim, reward=reward,
            leaders=leaders, shield=shield, links=links, scenario=scenario, on_cell=bar.update,
        )  # fmt: skip
    extras = (", shielded" if shield else "") + ("" if links.perfect else f", links {describe(links)}")
    extras += describe_wind(args)
    print(f"# {what}{extras}; seed {args.seed}; deterministic actions; mean ± std over episodes")
    print(format_table(rows))
    if path is not None:
        doc = {
            "checkpoint": str(args.checkpoint) if args.checkpoint else None,
            "controller": args.controller or "policy",
            "seed": args.seed,
            "shield": dataclasses.asdict(shield) if shield else None,
            "links": dataclasses.asdict(links),
            "wind": {"wind_max": args.wind, "gust_sigma": args.gusts},
            "results": rows,
        }
        path.write_text(json.dumps(doc, indent=2))
        print(f"json: {path}")
    return 0


def _methods(names: list[str]) -> dict[str, list[str]]:
    """``--checkpoint`` entries as {method: its policy files}: ``NAME=A,B,C`` (several training seeds),
    a training folder holding several runs (one method, each run a seed), or one file or name."""
    out: dict[str, list[str]] = {}
    for entry in names:
        name, sep, files = entry.partition("=")
        if sep:
            paths = [f for f in files.split(",") if f]
            if not name or not paths:
                raise ConfigError(f"--checkpoint NAME=FILE[,FILE...] needs a name and files (got {entry!r})")
        elif Path(entry).is_dir() and not (Path(entry) / "actor.safetensors").exists():
            runs = sorted(str(p.parent) for p in Path(entry).glob("*/actor.safetensors"))
            name, paths = (Path(entry).name, runs) if len(runs) > 1 else (entry, [entry])
        else:
            name, paths = entry, [entry]
        if name in out:
            raise ConfigError(f"--checkpoint names {name!r} twice")
        out[name] = paths
    return out


def _cmd_compare(args: argparse.Namespace) -> int:

    from fwflock.config import RewardConfig, SimConfig
    from fwflock.eval.evaluate import as_controller, evaluate_table, format_comparison
    from fwflock.eval.policy import SHIPPED, load_policy
    from fwflock.eval.rule import rule_controller

    leaders, path = evaluation_args(args)
    shield, links, scenario = shield_config(args), link_config(args), scenario_config(args)
    methods = _methods(args.checkpoint or ["rule", *sorted(p.stem for p in SHIPPED.glob("*.safetensors"))])
    sources = {}
    for name, files in methods.items():  # load every policy first, so that a bad one fails before any work
        for file in files:
            if file == "rule":
                sources[name, file] = (rule_controller(SimConfig(), RewardConfig()), SimConfig(), RewardConfig())
            else:
                pol = load_policy(file)
                sources[name, file] = (as_controller(pol.actor), pol.sim, pol.reward)
    per_file = {}
    with cells_bar(len(sources) * len(leaders) * len(args.followers), args.no_progress) as bar:
        for (name, file), (ctrl, sim, reward) in sources.items():
            bar.set_description(name)
            per_file[name, file] = evaluate_table(
                ctrl, args.followers, episodes=args.episodes, steps=args.steps, seed=args.seed, sim=sim,
                reward=reward, leaders=leaders, shield=shield, links=links, scenario=scenario, on_cell=bar.update,
                per_episode=len(methods[name]) > 1,
            )  # fmt: skip
    results = {name: _pooled([per_file[name, f] for f in files]) for name, files in methods.items()}
    extras = (", shielded" if shield else "") + ("" if links.perfect else f", links {describe(links)}")
    extras += describe_wind(args)
    seeded = [name for name, files in methods.items() if len(files) > 1]
    print(
        f"# {args.episodes} flocks per (leader, n), {args.steps} steps, seed {args.seed}{extras}; deterministic "
        "actions; means over flocks" + (" and training seeds" if seeded else "")
    )
    for title, metric, digits in (
        ("reward per follower-step, eq. (9)", "reward", 2),
        ("collision rate [%]", "collision_rate", 3),
        ("mean rho [m]", "mean_rho", 1),
        ("fraction of follower-steps in [d1, d2] (information)", "annulus_fraction", 2),
        *((("share of follower-steps the shield overrode", "shield_rate", 4),) if shield else ()),
    ):
        print(f"\n## {title}\n")
        print(format_comparison(results, metric, digits))
    if seeded:
        print(_seed_table(results, seeded))
    if path is not None:
        doc = {
            "seed": args.seed, "episodes": args.episodes, "steps": args.steps,
            "wind": {"wind_max": args.wind, "gust_sigma": args.gusts}, "results": results,
            "per_seed": {name: {f: per_file[name, f] for f in methods[name]} for name in seeded},
        }  # fmt: skip
        path.write_text(json.dumps(doc, indent=2))
        print(f"\njson: {path}")
    return 0


def _pooled(tables: list[list[dict[str, Any]]]) -> list[dict[str, Any]]:
    """One method's rows from its seeds' rows: each metric's mean over seeds and flocks, and, with
    several seeds, ``over_seeds`` (mean, 95 % bootstrap interval, IQM; :mod:`fwflock.eval.stats`)."""
    import numpy as np

    from fwflock.eval.evaluate import METRICS
    from fwflock.eval.stats import summarize_seeds

    if len(tables) == 1:
        return tables[0]
    rows = []
    for cells in zip(*tables):
        row = {k: cells[0][k] for k in ("leader", "followers", "episodes", "steps")}
        row["over_seeds"] = {}
        for m in METRICS:
            scores = np.array([c["per_episode"][m] for c in cells])  # [seeds, flocks]
            row[f"{m}_mean"] = float(scores.mean())
            row[f"{m}_var"] = float(scores.var())
            if m in ("reward", "collision_rate", "mean_rho"):
                row["over_seeds"][m] = summarize_seeds(scores)
        rows.append(row)
    return rows


def _seed_table(results: dict[str, list[dict[str, Any]]], seeded: list[str]) -> str:
    lines = [
        "\n## over training seeds: reward mean [95 % bootstrap interval over seeds x flocks], IQM\n",
        "| leader | n | "
        + " | ".join(f"{m} ({results[m][0]['over_seeds']['reward']['seeds']} seeds)" for m in seeded)
        + " |",
        "|---|---|" + "---|" * len(seeded),
    ]
    for k, row in enumerate(results[seeded[0]]):
        cells = []
        for m in seeded:
            o = results[m][k]["over_seeds"]["reward"]
            cells.append(f"{o['mean']:.2f} [{o['ci_low']:.2f}, {o['ci_high']:.2f}], IQM {o['iqm']:.2f}")
        lines.append(f"| {row['leader']} | {row['followers']} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _cmd_robustness(args: argparse.Namespace) -> int:
    from fwflock.eval.policy import load_policy
    from fwflock.eval.robustness import robustness

    leaders = leader_names(args.leader)
    check_grid(args, "one cell of this grid", workers=True)
    for name in args.checkpoint:
        if name != "rule":
            load_policy(name)  # a bad one fails before any work
    shield = shield_config(args)
    md = robustness(
        args.out, policies=args.checkpoint, followers=args.followers, delays=args.delays, losses=args.losses,
        leaders=leaders, episodes=args.episodes, steps=args.steps, seed=args.seed, shield=shield,
        workers=args.workers, ray_address=args.ray, progress=not args.no_progress, intent=args.intent,
        commands=args.commands,
    )  # fmt: skip
    print(md.read_text())
    print(f"report: {md}\njson: {md.with_suffix('.json')}\nheatmap: {md.parent / 'collision_heatmap.png'}")
    return 0


def add_evaluate(sub: argparse._SubParsersAction) -> None:
    ev = sub.add_parser("evaluate", help="the paper's test protocol: reward and collision rate per squad size")
    add_source(ev)
    ev.add_argument("--followers", type=int, nargs="+", default=[4, 6, 8, 10], help="squad sizes n")
    ev.add_argument("--episodes", type=int, default=200, help="flocks per n")
    ev.add_argument("--steps", type=int, default=180, help="steps per episode")
    ev.add_argument("--seed", type=checks.seed, default=0, help="seed of the test flocks (the same for every method)")
    ev.add_argument(
        "--leader",
        nargs="+",
        default=["random"],
        help="leader(s): random (the paper's), path, mixture, a suite path, or 'suite' for all of "
        "random straight_speed gentle s_turns racetrack orbit jsbsim",
    )
    ev.add_argument("--json", help="write the results here")
    add_wind(ev)
    add_shield(ev, links=True)
    ev.add_argument("--threads", type=checks.THREADS, default=1, help="torch threads")
    ev.add_argument("--no-progress", action="store_true", help="no progress bar")
    ev.set_defaults(func=_cmd_evaluate)
    add_force(ev)


def add_compare(sub: argparse._SubParsersAction) -> None:
    cp = sub.add_parser(
        "compare", help="the rule controller and policies side by side behind each leader (default: suite)"
    )
    cp.add_argument(
        "--checkpoint", nargs="+",
        help="policies to compare; 'rule' is the rule controller (default: rule + shipped). NAME=A,B,C, or a "
        "training folder of several runs, is one method over several training seeds: its mean, a 95 %% bootstrap "
        "interval over seeds x flocks and its IQM",
    )  # fmt: skip
    cp.add_argument("--leader", nargs="+", default=["suite"], help="leader(s), or 'suite' (default)")
    cp.add_argument("--followers", type=int, nargs="+", default=[6], help="squad sizes n")
    cp.add_argument("--episodes", type=int, default=50, help="flocks per (leader, n)")
    cp.add_argument("--steps", type=int, default=180, help="steps per episode")
    cp.add_argument("--seed", type=checks.seed, default=0, help="seed of the test flocks (the same for every policy)")
    cp.add_argument("--json", help="write every metric here")
    add_wind(cp)
    add_shield(cp, links=True)
    cp.add_argument("--threads", type=checks.THREADS, default=1, help="torch threads")
    cp.add_argument("--no-progress", action="store_true", help="no progress bar")
    cp.set_defaults(func=_cmd_compare)
    add_force(cp)


def add_robustness(sub: argparse._SubParsersAction) -> None:
    rb = sub.add_parser(
        "robustness", help="policies and the rule controller under link delay and loss, with and without the shield"
    )
    rb.add_argument("--checkpoint", nargs="+", default=["semp", "rule"], help="policies (names, files) and/or 'rule'")
    rb.add_argument("--out", default="runs/robustness", help="output folder")
    rb.add_argument("--followers", type=int, nargs="+", default=[4, 8, 12, 16, 20], help="squad sizes n")
    rb.add_argument("--delays", type=int, nargs="+", default=[0, 1, 2], help="link delays [steps of 1 s]")
    rb.add_argument("--losses", type=float, nargs="+", default=[0.0, 0.1, 0.3], help="packet loss probabilities")
    rb.add_argument("--leader", nargs="+", default=["random"], help="leader(s), or 'suite'")
    rb.add_argument("--episodes", type=int, default=50, help="flocks per cell")
    rb.add_argument("--steps", type=int, default=180, help="steps per episode")
    rb.add_argument(
        "--seed", type=checks.seed, default=60000, help="seed of the flocks and the packets (shared by every cell)"
    )
    add_shield(rb, switch=False)  # the grid flies every cell with and without the shield
    add_intent(rb)
    rb.add_argument("--workers", type=int, default=2, help="local worker processes")
    rb.add_argument(
        "--ray", metavar="ADDRESS", type=checks.ray_address, help="run the cells on Ray ('local' starts one here)"
    )
    rb.add_argument("--no-progress", action="store_true", help="no progress bar")
    rb.set_defaults(func=_cmd_robustness)
    add_force(rb)
