"""The ``fwflock`` command line. User mistakes print one line and exit with code 2."""

from __future__ import annotations

import argparse
import ast
import dataclasses
import json
import sys
from pathlib import Path
from typing import Any, NoReturn

from fwflock import checks
from fwflock.config import ConfigError, split_overrides

FLY_CONTROLLERS = ("random", "zero")
MAX_FLOCK = 200
"""The most UAVs in one flock a command flies (fly, evaluate, compare, squad)."""
MAX_STEPS = 100_000
"""The most decision steps of one flight."""
EVAL_PAIR_BYTES, EVAL_UAV_BYTES = 640, 4096
"""Memory per UAV pair and per UAV of a flock under evaluation (for the estimate checked before it)."""
LEADER_HELP = (
    "leader: random (the paper's), path (random pre-planned paths), mixture, straight, schedule, or a "
    "leader-suite path: straight_speed gentle s_turns racetrack orbit jsbsim"
)


def _parse_set(items: list[str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        if not sep or not key:
            raise ConfigError(f"--set expects KEY=VALUE (got {item!r})")
        try:
            out[key] = ast.literal_eval(raw)
        except (ValueError, SyntaxError):
            out[key] = raw
    return out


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
    _leaders([args.leader], suite=False)
    torch.manual_seed(args.seed)  # the only global seeding; the env owns its generator
    n = args.followers + args.join
    overrides = {"max_followers": n, "min_followers": 1, "max_steps": args.steps, "leader": args.leader}
    given = _parse_set(args.set)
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


def _cmd_nets(args: argparse.Namespace) -> int:
    from fwflock.config import NetConfig
    from fwflock.nets import EMBEDDINGS, Actor, Critic, parameter_count

    names = args.embedding or sorted(EMBEDDINGS)
    for n in names:
        EMBEDDINGS.lookup(n, "--embedding")
    print("| embedding | output dim | embedding params | actor params | critic params |")
    print("|---|---|---|---|---|")
    for n in names:
        actor, critic = Actor(NetConfig(embedding=n)), Critic(NetConfig(embedding=n))
        print(
            f"| {n} | {actor.embedding.out_dim} | {parameter_count(actor.embedding)} | {parameter_count(actor)} "
            f"| {parameter_count(critic)} |"
        )
    return 0


def _cmd_train(args: argparse.Namespace) -> int:
    import torch

    from fwflock.config import NetConfig, RewardConfig, ScenarioConfig, SimConfig, TrainConfig
    from fwflock.train.checkpoint import CheckpointError
    from fwflock.train.settings import PRESET_ENV
    from fwflock.train.trainer import PRESETS, Settings, Trainer, TrainingError

    if args.device.startswith("cuda") and not torch.cuda.is_available():
        raise ConfigError(f"--device {args.device} asked for, but no CUDA device is available")
    torch.use_deterministic_algorithms(True, warn_only=True)
    try:
        if args.resume:
            given = [
                flag
                for flag, val in (
                    ("--embedding", args.embedding),
                    ("--seeds", args.seeds),
                    ("--preset", args.preset),
                    ("--set", args.set or None),
                    ("--compile", args.compile or None),
                    ("--out", args.out),
                    ("--delay/--loss/--position-noise", None if _link_config(args).perfect else True),
                    ("--init", args.init),
                )
                if val is not None
            ]
            if given:
                raise ConfigError(
                    f"--resume rebuilds the run from its config.json; drop {', '.join(given)} "
                    "(only --episodes may change, to extend it)"
                )
            trainer = Trainer.resume(args.resume, progress=not args.no_progress, episodes=args.episodes)
            out = Path(args.resume)
        else:
            if args.out is None:
                raise ConfigError("--out is required (or --resume RUN_DIR)")
            args.embedding = args.embedding or ["semp"]
            args.seeds = args.seeds if args.seeds is not None else [0]
            args.preset = args.preset or "robust"
            if args.preset not in PRESETS:
                raise ConfigError(f"--preset must be one of {sorted(PRESETS)} (got {args.preset!r})")
            train_fields = {f.name for f in dataclasses.fields(TrainConfig)}
            net_fields = {f.name for f in dataclasses.fields(NetConfig)}
            overrides = _parse_set(args.set)
            env_fields = {f.name for c in (SimConfig, ScenarioConfig, RewardConfig) for f in dataclasses.fields(c)}
            for key in overrides:
                if key not in train_fields | net_fields | env_fields:
                    raise ConfigError(
                        f"--set {key}: unknown setting; known: TrainConfig {', '.join(sorted(train_fields))}; "
                        f"NetConfig {', '.join(sorted(net_fields))}; and the environment's "
                        f"(SimConfig, ScenarioConfig, RewardConfig: see fwflock.config)"
                    )
            t_over = {k: v for k, v in overrides.items() if k in train_fields}
            n_over = {k: tuple(v) if isinstance(v, list) else v for k, v in overrides.items() if k in net_fields}
            e_over = {k: v for k, v in overrides.items() if k not in train_fields and k not in net_fields}
            if args.episodes is not None:
                t_over["episodes"] = args.episodes
            if args.compile:
                t_over["compile"] = True
            train = dataclasses.replace(PRESETS[args.preset], **t_over)
            sim, scenario, reward = split_overrides({**PRESET_ENV.get(args.preset, {}), **e_over})
            settings = Settings(
                embeddings=list(args.embedding),
                seeds=list(args.seeds),
                preset=args.preset,
                train=train,
                sim=sim,
                scenario=scenario,
                reward=reward,
                net=NetConfig(**n_over),
                device=args.device,
                links=_link_config(args),
                init=str(args.init) if args.init else "",
            )
            trainer = Trainer.create(settings, args.out, progress=not args.no_progress)
            out = Path(args.out)
        status = trainer.train()
    except CheckpointError as e:
        print(f"fwflock: error: {e}", file=sys.stderr)
        return 2
    except TrainingError as e:
        print(
            f"fwflock: training stopped: {e}; the last good checkpoint is {out / 'checkpoint.safetensors'}",
            file=sys.stderr,
        )
        return 1
    if status == "interrupted":
        print(f"interrupted at episode {trainer.episode}; checkpoint saved. Resume with: fwflock train --resume {out}")
        return 130
    print(f"done: {trainer.episode} episodes in {trainer.wall:.0f} s; run folder {out}")
    return 0


EVAL_CONTROLLERS = ("rule", "zero")


def _policy_source(args: argparse.Namespace):
    """(controller, sim, reward, description) from --checkpoint or --controller."""
    from fwflock.config import RewardConfig, SimConfig

    if (args.checkpoint is None) == (args.controller is None):
        raise ConfigError("give exactly one of --checkpoint PATH or --controller {rule,zero}")
    if args.checkpoint is not None:
        from fwflock.eval.evaluate import as_controller
        from fwflock.eval.policy import load_policy

        pol = load_policy(args.checkpoint)
        what = pol.name if pol.name.startswith(pol.net.embedding) else f"{pol.name} ({pol.net.embedding})"
        return as_controller(pol.actor), pol.sim, pol.reward, what
    from fwflock.eval.evaluate import as_controller
    from fwflock.eval.rule import rule_controller

    sim, reward = SimConfig(), RewardConfig()
    ctrl = rule_controller(sim, reward) if args.controller == "rule" else as_controller(None)
    return ctrl, sim, reward, f"{args.controller} controller"


def _cells_bar(total: int, off: bool):
    """A progress bar over (policy, leader, n) cells, on stderr so that the tables on stdout stay clean."""
    from tqdm import tqdm

    return tqdm(total=total, unit="cell", disable=off, dynamic_ncols=True)


def _cmd_evaluate(args: argparse.Namespace) -> int:

    from fwflock.eval.evaluate import evaluate_table, format_table

    leaders, path = _evaluation_args(args)
    ctrl, sim, reward, what = _policy_source(args)
    shield, links = _shield_config(args), _link_config(args)
    with _cells_bar(len(leaders) * len(args.followers), args.no_progress) as bar:
        rows = evaluate_table(
            ctrl, args.followers, args.episodes, args.steps, args.seed, sim, reward, leaders, shield, links, bar.update
        )
    extras = (", shielded" if shield else "") + ("" if links.perfect else f", links {_describe(links)}")
    print(f"# {what}{extras}; seed {args.seed}; deterministic actions; mean ± std over episodes")
    print(format_table(rows))
    if path is not None:
        doc = {
            "checkpoint": str(args.checkpoint) if args.checkpoint else None,
            "controller": args.controller or "policy",
            "seed": args.seed,
            "shield": dataclasses.asdict(shield) if shield else None,
            "links": dataclasses.asdict(links),
            "results": rows,
        }
        path.write_text(json.dumps(doc, indent=2))
        print(f"json: {path}")
    return 0


def _describe(links) -> str:
    commands = "; the station's commands to every follower" if links.commands else ""
    return f"delay {links.delay} step(s), loss {links.loss:g}, position noise {links.position_noise:g} m{commands}"


def _evaluation_args(args: argparse.Namespace) -> tuple[tuple[str, ...], Path | None]:
    """Check evaluate's and compare's shared options; returns (leaders, --json path or None)."""
    import torch

    if not args.followers or min(args.followers) < 1 or max(args.followers) > MAX_FLOCK:
        raise ConfigError(f"--followers must be integers in [1, {MAX_FLOCK}] (got {args.followers})")
    for flag, val, hi in (("--episodes", args.episodes, 100_000), ("--steps", args.steps, MAX_STEPS)):
        if not 1 <= val <= hi:
            raise ConfigError(f"{flag} must be in [1, {hi}] (got {val})")
    checks.memory(_evaluation_bytes(max(args.followers), args.episodes), "this evaluation")
    torch.set_num_threads(args.threads)
    return _leaders(args.leader), (Path(args.json) if args.json else None)


def _evaluation_bytes(n: int, episodes: int) -> int:
    """An estimate of what evaluating ``episodes`` flocks of ``n`` followers holds in memory: they fly
    as one batch, so the pairwise observations of every flock are held at once."""
    return episodes * ((n + 1) ** 2 * EVAL_PAIR_BYTES + (n + 1) * EVAL_UAV_BYTES)


def _add_shield(p: argparse.ArgumentParser, links: bool = False, switch: bool = True) -> None:
    from fwflock.config import REACTS, ShieldConfig

    d = ShieldConfig()
    if switch:
        p.add_argument("--shield", action="store_true", help="the separation shield between policy and followers")
    p.add_argument("--shield-margin", type=float, default=d.margin, help="predicted approach that triggers it [m]")
    p.add_argument("--shield-horizon", type=float, default=d.horizon, help="its prediction horizon [s]")
    p.add_argument(
        "--shield-stale-margin", type=float, default=d.stale_margin, help="margin added per step of a state's age [m]"
    )
    p.add_argument(
        "--shield-react", choices=REACTS, default=d.react,
        help="doubt the others' coming action in the manoeuvre (fallback), also in taking over (always), "
        "or not (off); see ShieldConfig.react",
    )  # fmt: skip
    if links:
        _add_links(p)


def _add_links(p: argparse.ArgumentParser) -> None:
    p.add_argument("--delay", type=int, default=0, help="radio link delay [steps]")
    p.add_argument("--loss", type=float, default=0.0, help="radio packet loss probability [0, 1)")
    p.add_argument("--position-noise", type=float, default=0.0, help="noise on received positions, s.d. [m]")
    p.add_argument("--no-dead-reckoning", action="store_true", help="use received states as they are")
    _add_intent(p)


def _add_intent(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--intent", action=argparse.BooleanOptionalAction, default=True,
        help="packets carry the setpoints each follower chose (default: on)",
    )  # fmt: skip
    p.add_argument(
        "--commands", action=argparse.BooleanOptionalAction, default=True,
        help="the station sends the leader's commands to every follower as it flies them (default: on; "
        "--no-commands: the paper's relay, the followers hear them in the leader's broadcast)",
    )  # fmt: skip


SHIELD_CONFIG = None
"""The config type that ``--shield`` builds (None: :class:`fwflock.config.ShieldConfig`); the
research variants in ``experiments/shield_research.py`` put theirs here."""


def _shield_config(args: argparse.Namespace):
    """The ShieldConfig that ``--shield`` asks for, or None (validated either way)."""
    from fwflock.config import ShieldConfig

    cfg = (SHIELD_CONFIG or ShieldConfig)(
        margin=args.shield_margin,
        horizon=args.shield_horizon,
        stale_margin=args.shield_stale_margin,
        react=args.shield_react,
    )
    return cfg if getattr(args, "shield", True) else None


def _link_config(args: argparse.Namespace):
    from fwflock.config import LinkConfig

    return LinkConfig(
        delay=args.delay,
        loss=args.loss,
        position_noise=args.position_noise,
        dead_reckoning=not args.no_dead_reckoning,
        intent=args.intent,
        commands=args.commands,
    )


def _leaders(names: list[str], suite: bool = True) -> tuple[str, ...]:
    """``--leader`` names, with ``suite`` expanded to the leader suite; unknown names exit 2."""
    from fwflock.sim.leaders import LEADER_SUITE, LEADERS

    if not suite and "suite" in names:
        raise ConfigError("--leader must name one leader here, not 'suite' (use fwflock evaluate or compare)")
    out: list[str] = []
    for name in names:
        if name != "suite" and name not in LEADERS:
            accepted = sorted(LEADERS) + (["suite"] if suite else [])
            raise ConfigError(f"--leader must be one of {accepted} (got {name!r})")
        for n in LEADER_SUITE if name == "suite" else (name,):
            if n not in out:
                out.append(n)
    return tuple(out)


# Commands whose --out is a folder they fill, and those whose --out is one file: claimed before any
# work (fwflock.outputs). train, reproduce and gcs keep runs and recordings by their own rules.
OUT_FOLDERS = ("fly", "squad", "highfi", "highfi-check", "highfi-fit", "robustness")
OUT_FILES = ("export",)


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

    leaders, path = _evaluation_args(args)
    shield, links = _shield_config(args), _link_config(args)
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
    with _cells_bar(len(sources) * len(leaders) * len(args.followers), args.no_progress) as bar:
        for (name, file), (ctrl, sim, reward) in sources.items():
            bar.set_description(name)
            per_file[name, file] = evaluate_table(
                ctrl, args.followers, args.episodes, args.steps, args.seed, sim, reward, leaders, shield, links,
                bar.update, per_episode=len(methods[name]) > 1,
            )  # fmt: skip
    results = {name: _pooled([per_file[name, f] for f in files]) for name, files in methods.items()}
    extras = (", shielded" if shield else "") + ("" if links.perfect else f", links {_describe(links)}")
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
            "seed": args.seed, "episodes": args.episodes, "steps": args.steps, "results": results,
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
    _leaders([args.leader], suite=False)
    ctrl, sim, reward, what = _policy_source(args)
    guard = None
    if (shield := _shield_config(args)) is not None:
        from fwflock.safety.shield import Shield

        guard = Shield.build(sim, shield)
        ctrl = guard.wrap(ctrl, record=True)
        what += ", shielded"
    flight = fly_squad(ctrl, sim, reward, args.seed, args.initial, args.join, args.join_at, args.steps, args.leader)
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


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from fwflock.reproduce import StoppedError, reproduce

    try:
        files = reproduce(
            args.out,
            args.preset,
            tuple(args.embedding),
            tuple(args.seeds) if args.seeds is not None else None,
            args.workers,
            args.ray,
            episodes=args.episodes,
        )
    except StoppedError as e:
        print(
            f"fwflock: reproduce stopped ({e}); finished runs are kept and the others resume from their checkpoints:"
            " run the same command again",
            file=sys.stderr,
        )
        return 130
    print((Path(args.out) / "report" / "table2.md").read_text())
    for name, path in files.items():
        print(f"{name}: {path}")
    return 0


def _cmd_package(args: argparse.Namespace) -> int:
    from fwflock.eval.policy import load_policy, package_run, run_folder, write_model_card
    from fwflock.outputs import claim_file
    from fwflock.train.checkpoint import CheckpointError

    claim_file(args.out, "--out", "package-policy", args.force)  # can it be written at all
    source = load_policy(args.run).source  # the run must hold a policy before anything is written
    out = args.outputs.file(args.out, "--out", inputs=[source, *sorted(run_folder(source).glob("*"))])
    args.outputs.file(out.parent / "MODEL_CARD.md", "--out's folder: MODEL_CARD.md")
    for other in sorted(out.parent.glob("*.safetensors")):  # the card lists every policy there
        if other.resolve() != out.resolve():
            try:
                load_policy(other)
            except CheckpointError as e:
                raise ConfigError(
                    f"--out {out}: {other.name} beside it is not a policy file, and the folder's model card lists "
                    f"every policy there ({str(e).splitlines()[0]}); pick another folder"
                ) from None
    path = package_run(args.run, out)
    pol = load_policy(path)
    print(json.dumps({k: v for k, v in pol.info.items() if k != "train"}, indent=2))
    print(f"policy: {path}\nmodel card: {write_model_card(path.parent)}")
    return 0


def _cmd_export(args: argparse.Namespace) -> int:
    import torch

    from fwflock.deploy import OnnxActor, export_onnx
    from fwflock.eval.policy import load_policy

    pol = load_policy(args.checkpoint)
    path = export_onnx(pol.actor, args.out, others=args.others)
    # Parity on random padded observations at the scale of real ones (metres, radians, m/s).
    gen = torch.Generator().manual_seed(0)
    k = 256
    s_e = torch.randn(k, 9, generator=gen) * 50
    s_o = torch.randn(k, args.others, 5, generator=gen) * 50
    mask = torch.rand(k, args.others, generator=gen) > 0.4
    with torch.no_grad():
        ref = pol.actor(s_e, s_o, mask)
    err = float((OnnxActor(path)(s_e, s_o, mask) - ref).abs().max())
    print(f"onnx: {path}\nmax |onnx - torch| over {k} observations: {err:.2e}")
    return 0 if err <= 1e-5 else 1


def _highfi_config(args: argparse.Namespace):
    from fwflock.config import HighFiConfig

    kw = {"followers": args.followers, "duration": args.duration, "wind_speed": args.wind_speed}
    if len(args.turbulence) > 1 and not args.batch:
        raise ConfigError("--turbulence takes one level for a single flight (several only with --batch)")
    kw.update(wind_from=args.wind_from, turbulence=args.turbulence[0])
    return HighFiConfig(**kw)


def _cmd_highfi(args: argparse.Namespace) -> int:
    from fwflock.config import HighFiConfig
    from fwflock.eval.policy import load_policy
    from fwflock.highfi.run import run_batch, run_flight

    cfg = _highfi_config(args)
    if args.checkpoint != "rule":
        load_policy(args.checkpoint)  # fail fast, with one line, on a bad checkpoint
    if args.batch:
        if args.workers < 1:
            raise ConfigError(f"--workers must be >= 1 (got {args.workers})")
        for level in args.turbulence:
            HighFiConfig(turbulence=level)  # one line naming the field for a bad level
        shield = _shield_config(args)
        run_batch(
            args.checkpoint,
            args.out,
            cfg,
            args.seeds,
            args.winds,
            args.onnx,
            args.workers,
            print,
            args.turbulence,
            shield,
            _link_config(args),
            progress=not args.no_progress,
        )
        print(f"batch: {Path(args.out) / 'batch.md'}")
        return 0
    summary = run_flight(args.checkpoint, args.out, cfg, args.seed, args.onnx, _shield_config(args), _link_config(args))
    print(json.dumps({k: v for k, v in summary.items() if k != "highfi"}, indent=2))
    out = Path(args.out)
    print(f"figure: {out / 'highfi.png'}\ntrajectory: {out / 'trajectory.csv'}\nsummary: {out / 'summary.json'}")
    return 0


def _cmd_highfi_check(args: argparse.Namespace) -> int:
    from fwflock.highfi.checks import step_responses, trim_table, turn_rates
    from fwflock.highfi.plots import plot_step_responses

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    trims = trim_table()
    print("| airspeed [m/s] | trimmed | alpha [deg] | elevator [-1..1] | throttle [0..1] |\n|---|---|---|---|---|")
    for r in trims:
        print(
            f"| {r['speed']:g} | {r['trimmed']} | {r['alpha_deg']:.2f} | {r['elevator_norm']:.3f} "
            f"| {r['throttle']:.3f} |"
        )
    steps = step_responses()
    print("\n| step | from | to | rise time 10-90% [s] | overshoot [%] | settling time 5% [s] | final error |")
    print("|---|---|---|---|---|---|---|")
    for name, r in steps.items():
        print(
            f"| {name} | {r['from']:g} | {r['to']:g} | {r['rise_time_s']:.2f} | {r['overshoot_pct']:.1f} "
            f"| {r['settling_time_s']:.2f} | {r['final_error']:.3g} |"
        )
    turns = turn_rates()
    print("\n| airspeed [m/s] | bank [deg] | JSBSim turn rate [deg/s] | eq. (1) -(g/v) tan(phi) [deg/s] | gap [%] |")
    print("|---|---|---|---|---|")
    for r in turns:
        print(
            f"| {r['speed']:.2f} | {r['bank_deg']:.2f} | {r['jsbsim_rate_deg_s']:.3f} | {r['eq1_rate_deg_s']:.3f} "
            f"| {r['gap_pct']:+.2f} |"
        )
    fig = plot_step_responses(steps, out / "step_responses.png")
    doc = {
        "trim": trims,
        "steps": {k: {m: v for m, v in r.items() if m not in ("t", "y")} for k, r in steps.items()},
        "turns": turns,
    }
    (out / "checks.json").write_text(json.dumps(doc, indent=2))
    print(f"\nfigure: {fig}\nchecks: {out / 'checks.json'}")
    return 0


def _cmd_highfi_fit(args: argparse.Namespace) -> int:
    from fwflock.highfi.fit import fit_dynamics, format_fit

    path = Path(args.out) / "fit.json"  # main() checked that --out can be written
    doc = fit_dynamics()
    print(f"# JSBSim X8 + autopilot at {doc['airspeed']:g} m/s, {doc['seconds']:g} s per step; least squares")
    print(format_fit(doc))
    path.write_text(json.dumps(doc, indent=2))
    print(f"\nfit: {path}")
    return 0


def _add_set(parser: argparse.ArgumentParser, configs: str) -> None:
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help=f"override any {configs} field, e.g. --set noise_xy=0 (repeatable)",
    )


def _add_source(parser: argparse.ArgumentParser) -> None:
    """--checkpoint or --controller: what flies the followers (see :func:`_policy_source`)."""
    parser.add_argument(
        "--checkpoint", help="policy file, run folder, actor.safetensors, or a shipped policy name (semp)"
    )
    parser.add_argument("--controller", choices=EVAL_CONTROLLERS, help="a non-learned controller instead")


def _cmd_robustness(args: argparse.Namespace) -> int:
    from fwflock.eval.policy import load_policy
    from fwflock.safety.robustness import robustness

    leaders = _leaders(args.leader)
    if not args.followers or min(args.followers) < 1 or max(args.followers) > MAX_FLOCK:
        raise ConfigError(f"--followers must be integers in [1, {MAX_FLOCK}] (got {args.followers})")
    for flag, val, hi in (
        ("--episodes", args.episodes, 100_000), ("--steps", args.steps, MAX_STEPS), ("--workers", args.workers, 256)
    ):  # fmt: skip
        if not 1 <= val <= hi:
            raise ConfigError(f"{flag} must be in [1, {hi}] (got {val})")
    checks.memory(_evaluation_bytes(max(args.followers), args.episodes), "one cell of this grid")
    for name in args.checkpoint:
        if name != "rule":
            load_policy(name)  # a bad one fails before any work
    shield = _shield_config(args)
    md = robustness(
        args.out, args.checkpoint, args.followers, args.delays, args.losses, leaders, args.episodes, args.steps,
        args.seed, shield, args.workers, args.ray, progress=not args.no_progress, intent=args.intent,
        commands=args.commands,
    )  # fmt: skip
    print(md.read_text())
    print(f"report: {md}\njson: {md.with_suffix('.json')}\nheatmap: {md.parent / 'collision_heatmap.png'}")
    return 0


def _gcs_token(args: argparse.Namespace, loopback: bool) -> str | None:
    """The station's token: --token, $FWFLOCK_GCS_TOKEN or a new one; None with --no-token (loopback only)."""
    import os
    import re

    from fwflock.gcs.access import new_token

    given = args.token or os.environ.get("FWFLOCK_GCS_TOKEN") or None
    if args.no_token:
        if args.token:
            raise ConfigError("--token and --no-token: give one of them")
        if not loopback:
            raise ConfigError(f"--no-token is allowed only on a loopback --host (got {args.host})")
        return None
    if given is not None and not re.fullmatch(r"[A-Za-z0-9._~-]{16,256}", given):
        source = "--token" if args.token else "FWFLOCK_GCS_TOKEN"
        raise ConfigError(f"{source} must be 16 to 256 characters of A-Z a-z 0-9 . _ ~ - (got {len(given)} characters)")
    return given or new_token()


def _gcs_record(args: argparse.Namespace) -> Path | None:
    """The folder the flights are recorded to (new or empty), or None with --no-record."""
    import time

    if args.no_record:
        if args.record:
            raise ConfigError("--record and --no-record: give one of them")
        return None
    if args.record:
        folder = Path(args.record)
    else:
        folder = Path("runs/gcs") / time.strftime("%Y%m%d-%H%M%S")
        while folder.exists():
            folder = folder.with_name(folder.name + "+")
    if folder.exists() and (not folder.is_dir() or any(folder.iterdir())):
        raise ConfigError(
            f"--record {folder} is not an empty folder: give a new one (the station never writes over a recording)"
        )
    return folder


def _cmd_gcs(args: argparse.Namespace) -> int:
    import errno
    import socket

    from fwflock.config import GcsConfig, HighFiConfig
    from fwflock.gcs.access import Access, is_loopback

    cfg = GcsConfig(
        followers=args.followers, backend=args.backend, time_factor=args.time_factor, stick_timeout=args.stick_timeout
    )
    highfi = HighFiConfig(wind_speed=args.wind_speed, wind_from=args.wind_from, turbulence=args.turbulence)
    if not 1 <= args.port <= 65535:
        raise ConfigError(f"--port must be in 1..65535 (got {args.port})")
    if cfg.backend == "jsbsim":
        from fwflock.highfi.uav import _jsbsim

        _jsbsim()  # one line when JSBSim is missing
    try:
        family, _, _, _, address = socket.getaddrinfo(args.host, args.port, type=socket.SOCK_STREAM)[0]
    except (OSError, UnicodeError):
        raise ConfigError(f"--host {args.host!r} is not an address or a name this machine can resolve") from None
    loopback = is_loopback(address[0])
    token = _gcs_token(args, loopback)
    for flag, value in (("--certfile", args.certfile), ("--keyfile", args.keyfile)):
        if value is not None and not Path(value).is_file():
            raise ConfigError(f"{flag} {value}: no such file")
    if args.keyfile and not args.certfile:
        raise ConfigError("--keyfile needs --certfile")
    secure = args.certfile is not None
    if not loopback and not secure and not args.insecure:
        raise ConfigError(
            f"--host {args.host} is reachable from the network: give --certfile/--keyfile for TLS, or --insecure "
            "to serve plain http"
        )
    for origin in args.allow_origin:
        if not origin.startswith(("http://", "https://")) or origin.rstrip("/").count("/") != 2:
            raise ConfigError(
                f"--allow-origin must be scheme://host[:port], e.g. https://gcs.example:8765 (got {origin!r})"
            )
    for name in args.allow_host:
        if not name or "/" in name or " " in name or (":" in name and not name.startswith("[")):
            raise ConfigError(f"--allow-host must be a host name or address without scheme or port (got {name!r})")
    with socket.socket(family, socket.SOCK_STREAM) as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            probe.bind(address)
        except OSError as e:
            if e.errno == errno.EADDRNOTAVAIL:
                raise ConfigError(f"--host {args.host} is not an address of this machine: {e.strerror}") from None
            raise ConfigError(f"--port {args.port} on {args.host} cannot be used: {e.strerror}") from None
    record = _gcs_record(args)
    import torch
    import uvicorn

    from fwflock.gcs.live import LiveFlight
    from fwflock.gcs.serve import uvicorn_config
    from fwflock.gcs.server import create_app

    torch.set_num_threads(1)
    flight = LiveFlight(
        args.checkpoint, cfg, highfi, seed=args.seed, shield=_shield_config(args), links=_link_config(args),
        record=record,
    )  # fmt: skip
    access = Access.for_server(args.host, args.port, token, secure, args.allow_host, args.allow_origin)
    shown = "127.0.0.1" if args.host in ("0.0.0.0", "::", "") else args.host
    shown = f"[{shown}]" if ":" in shown else shown
    base = f"{'https' if secure else 'http'}://{shown}:{args.port}/"
    url = base if token is None else f"{base}?token={token}"
    if token is None:
        print("fwflock: warning: --no-token: every local user and program can fly the leader")
    if not loopback and not secure:
        print("fwflock: warning: --insecure: the token and every command cross the network in clear text")
    if args.host in ("0.0.0.0", "::"):
        print(
            "fwflock: pages must use one of these names: "
            + ", ".join(sorted(access.hosts))
            + " (--allow-host adds one)"
        )
    print(f"ground control station: {url} (followers fly {flight.controller}; Ctrl-C stops)")
    if record is not None:
        print(f"recording: {record}/flight-NNN/trajectory.csv, one folder per flight")
    if args.open:
        import threading
        import webbrowser

        threading.Timer(1.0, webbrowser.open, (url,)).start()
    app = create_app(flight, access=access)
    uvicorn.Server(uvicorn_config(app, args.host, args.port, cfg.handshake_timeout, args.certfile, args.keyfile)).run()
    return 0


class _Parser(argparse.ArgumentParser):
    """argparse's parser, with a usage mistake on one line and exit code 2 (``--help`` has the usage)."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="fwflock", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)
    fly = sub.add_parser("fly", help="fly one simulated flock and write a trajectory plot")
    fly.add_argument("--followers", type=int, default=4, help="followers present from step 0")
    fly.add_argument("--join", type=int, default=0, help="followers that join mid-flight")
    fly.add_argument("--join-at", type=int, default=100, help="step at which the --join followers join")
    fly.add_argument("--steps", type=int, default=200, help="decision steps (seconds) to fly")
    fly.add_argument("--seed", type=checks.seed, default=0, help="random seed")
    fly.add_argument("--leader", default="random", help=LEADER_HELP)
    fly.add_argument("--controller", choices=FLY_CONTROLLERS, default="random", help="follower controller")
    fly.add_argument("--out", default="runs/fly", help="output folder")
    _add_set(fly, "SimConfig/ScenarioConfig/RewardConfig")
    fly.set_defaults(func=_cmd_fly)
    train = sub.add_parser("train", help="train PS-CACER (Algorithm 1); several seeds/embeddings train in lockstep")
    train.add_argument("--embedding", nargs="+", help="embedding(s): semp cnnmp lstm sa (default semp)")
    train.add_argument(
        "--seeds", "--seed", type=checks.seed, nargs="+", help="seed(s), default 0; each (embedding, seed) is a run"
    )
    train.add_argument(
        "--preset",
        help="robust (default, the shipped setting: scaled behind a mix of the paper's random leader and random "
        "pre-planned paths, squads of 3-20), paper (Algorithm 1 and Table I as published, literally; with the raw "
        "rewards its critic collapses here and it does not learn), scaled (paper with rewards x 0.01 inside the "
        "learner: it learns), fast (paper with batch 256 every 4 steps), scaled_fast (scaled with batch 256 every "
        "4 steps), quick, smoke",
    )
    train.add_argument("--episodes", type=int, help="override the preset's number of episodes M")
    train.add_argument("--out", help="run folder (config, checkpoint, logs, weights)")
    train.add_argument("--resume", metavar="RUN_DIR", help="continue the run in RUN_DIR from its checkpoint")
    train.add_argument("--device", type=checks.device, default="cpu", help="torch device (cpu, cuda)")
    train.add_argument("--compile", action="store_true", help="fused, compiled engine (3x faster)")
    train.add_argument("--no-progress", action="store_true", help="no progress bar")
    train.add_argument(
        "--init", metavar="RUN_DIR", help="start from the final weights of the same (embedding, seed) in RUN_DIR"
    )
    _add_links(train)  # training through imperfect radio links (an ablation; perfect by default)
    _add_set(train, "TrainConfig/NetConfig/SimConfig/ScenarioConfig/RewardConfig")
    train.set_defaults(func=_cmd_train)
    ev = sub.add_parser("evaluate", help="the paper's test protocol: reward and collision rate per squad size")
    _add_source(ev)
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
    _add_shield(ev, links=True)
    ev.add_argument("--threads", type=checks.THREADS, default=1, help="torch threads")
    ev.add_argument("--no-progress", action="store_true", help="no progress bar")
    ev.set_defaults(func=_cmd_evaluate)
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
    _add_shield(cp, links=True)
    cp.add_argument("--threads", type=checks.THREADS, default=1, help="torch threads")
    cp.add_argument("--no-progress", action="store_true", help="no progress bar")
    cp.set_defaults(func=_cmd_compare)
    sq = sub.add_parser("squad", help="the dynamic-squad test (Fig. 5): 4 followers, 4 more join at step 100")
    _add_source(sq)
    sq.add_argument("--out", default="runs/squad", help="output folder")
    sq.add_argument("--seed", type=checks.seed, default=0, help="random seed of the flight")
    sq.add_argument("--initial", type=int, default=4, help="followers from step 0")
    sq.add_argument("--join", type=int, default=4, help="followers that join")
    sq.add_argument("--join-at", type=int, default=100, help="step at which they join")
    sq.add_argument("--steps", type=int, default=200, help="steps (seconds) to fly")
    sq.add_argument("--leader", default="random", help=LEADER_HELP)
    sq.add_argument("--no-gif", action="store_true", help="skip the animated GIF")
    _add_shield(sq)
    sq.add_argument("--threads", type=checks.THREADS, default=1, help="torch threads")
    sq.set_defaults(func=_cmd_squad)
    rp = sub.add_parser("reproduce", help="train the four embeddings, evaluate them, write Table II and Figs. 4-6")
    rp.add_argument(
        "--preset",
        default="quick",
        help="paper (the full protocol), scaled (the same with rewards x 0.01: it learns), robust (the shipped "
        "setting: scaled behind mixed leaders, squads of 3-20), quick (~12 min here), micro (seconds)",
    )
    rp.add_argument("--out", default="runs/reproduce", help="output folder (training runs and report/)")
    rp.add_argument("--embedding", nargs="+", default=["lstm", "sa", "cnnmp", "semp"], help="embeddings to compare")
    rp.add_argument("--seeds", type=checks.seed, nargs="+", help="seeds (default: the preset's)")
    rp.add_argument("--episodes", type=int, help="training episodes M per run (default: the preset's)")
    rp.add_argument("--workers", type=int, default=2, help="local worker processes (one run each at a time)")
    rp.add_argument(
        "--ray",
        metavar="ADDRESS",
        type=checks.ray_address,
        help="run the jobs on a Ray cluster ('local' starts one here)",
    )
    rp.set_defaults(func=_cmd_reproduce)
    pk = sub.add_parser("package-policy", help="write a run's actor as one self-contained policy file")
    pk.add_argument("run", help="run folder (RUN_DIR/semp__seed0) or a training folder with one run")
    pk.add_argument("--out", required=True, help="policy file to write (.safetensors)")
    pk.set_defaults(func=_cmd_package)
    ex = sub.add_parser("export", help="export a policy's actor to ONNX and check it against PyTorch")
    ex.add_argument("--checkpoint", required=True, help="policy file, run folder, or a shipped policy name")
    ex.add_argument("--out", required=True, help="ONNX file to write")
    ex.add_argument(
        "--others", type=checks.integer(1, 199), default=9, help="padded neighbour rows J = N - 1 (default 9)"
    )
    ex.set_defaults(func=_cmd_export)
    hf = sub.add_parser("highfi", help="transfer test: the policy flies X8s in JSBSim, unchanged (Sec. IV-C)")
    hf.add_argument(
        "--checkpoint", required=True, help="policy file, run folder, shipped policy name, or 'rule' (the reference)"
    )
    hf.add_argument("--out", default="runs/highfi", help="output folder")
    hf.add_argument(
        "--seed", type=checks.seed, default=0, help="seed of the start positions, leader speeds, turbulence"
    )
    hf.add_argument("--followers", type=int, default=5, help="followers (1..10)")
    hf.add_argument("--duration", type=float, default=200.0, help="flight time [s]")
    hf.add_argument("--wind-speed", type=float, default=0.0, help="steady wind [m/s]")
    hf.add_argument("--wind-from", type=float, default=270.0, help="direction the wind blows from [deg]")
    hf.add_argument(
        "--turbulence", nargs="+", default=["none"], help="none, light, moderate, severe (Dryden); several with --batch"
    )
    hf.add_argument("--onnx", action="store_true", help="run the followers' policy on ONNX Runtime")
    _add_shield(hf, links=True)
    hf.add_argument("--batch", action="store_true", help="fly every --seeds x --winds and report the spread")
    hf.add_argument("--seeds", type=checks.seed, nargs="+", default=[0, 1, 2], help="seeds for --batch")
    hf.add_argument("--winds", type=float, nargs="+", default=[0.0, 3.0, 6.0], help="wind speeds for --batch")
    hf.add_argument("--workers", type=int, default=2, help="worker processes for --batch")
    hf.add_argument("--no-progress", action="store_true", help="no progress bar over the --batch flights")
    hf.set_defaults(func=_cmd_highfi)
    hc = sub.add_parser("highfi-check", help="X8 trim, autopilot step responses, turn rate against eq. (1)")
    hc.add_argument("--out", default="runs/highfi-check", help="output folder")
    hc.set_defaults(func=_cmd_highfi_check)
    hfit = sub.add_parser(
        "highfi-fit", help="fit SimConfig's roll and airspeed lags (and a turn-rate factor) to JSBSim"
    )
    hfit.add_argument("--out", default="runs/highfi-fit", help="output folder")
    hfit.set_defaults(func=_cmd_highfi_fit)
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
    _add_shield(rb, switch=False)  # the grid flies every cell with and without the shield
    _add_intent(rb)
    rb.add_argument("--workers", type=int, default=2, help="local worker processes")
    rb.add_argument(
        "--ray", metavar="ADDRESS", type=checks.ray_address, help="run the cells on Ray ('local' starts one here)"
    )
    rb.add_argument("--no-progress", action="store_true", help="no progress bar")
    rb.set_defaults(func=_cmd_robustness)
    gc = sub.add_parser("gcs", help="ground control station in the browser: you fly the leader, the squad follows")
    gc.add_argument(
        "--checkpoint", default="semp", help="followers' controller: shipped policy name, policy file, or 'rule'"
    )
    gc.add_argument("--backend", default="kinematic", help="kinematic (eq. 1, default) or jsbsim (X8s, autopilots)")
    gc.add_argument("--followers", type=int, default=6, help="followers at the start (0..20; more join from the page)")
    gc.add_argument(
        "--time-factor", type=float, default=1.0, help="simulated seconds per second at the start: 1 2 5 10"
    )
    gc.add_argument("--seed", type=checks.seed, default=0, help="seed of the spawn positions and the disturbances")
    gc.add_argument("--wind-speed", type=float, default=0.0, help="steady wind for jsbsim [m/s]")
    gc.add_argument("--wind-from", type=float, default=270.0, help="direction the wind blows from [deg]")
    gc.add_argument("--turbulence", default="none", help="jsbsim turbulence: none, light, moderate, severe")
    gc.add_argument("--host", default="127.0.0.1", help="address to serve on (default loopback only)")
    gc.add_argument("--port", type=int, default=8765, help="port (default 8765)")
    gc.add_argument("--open", action="store_true", help="open the page in the default browser")
    gc.add_argument("--token", help="the page's token (default: $FWFLOCK_GCS_TOKEN, else a new random one)")
    gc.add_argument("--no-token", action="store_true", help="no token (loopback only): any local user can fly")
    gc.add_argument(
        "--allow-host", action="append", default=[], metavar="NAME", help="another Host name pages may use (repeatable)"
    )
    gc.add_argument(
        "--allow-origin", action="append", default=[], metavar="URL",
        help="another page origin for the WebSocket, scheme://host[:port] (repeatable)",
    )  # fmt: skip
    gc.add_argument("--certfile", help="TLS certificate (PEM): serve https and wss")
    gc.add_argument("--keyfile", help="TLS private key (PEM), if not in --certfile")
    gc.add_argument("--insecure", action="store_true", help="allow plain http on a non-loopback --host")
    gc.add_argument(
        "--stick-timeout", type=float, default=3.0,
        help="seconds without a live stick holder before wings level at mid airspeed",
    )  # fmt: skip
    gc.add_argument("--record", metavar="DIR", help="record every flight here (new or empty; default runs/gcs/<time>)")
    gc.add_argument("--no-record", action="store_true", help="keep the flight in memory only")
    _add_shield(gc, links=True)
    gc.set_defaults(func=_cmd_gcs)
    nets = sub.add_parser("nets", help="list the set embeddings with the actor's and critic's parameter counts")
    nets.add_argument("--embedding", nargs="+", help="embeddings to list (default: all registered)")
    nets.set_defaults(func=_cmd_nets)
    for writer in (fly, ev, cp, sq, pk, ex, hf, hc, hfit, rb):
        writer.add_argument(
            "--force", action="store_true", help="overwrite outputs that this command did not write before"
        )
    return p


def main(argv: list[str] | None = None) -> int:
    from fwflock.outputs import Outputs, writable_folder

    parser = build_parser()
    args = parser.parse_args(argv)
    from fwflock.train.checkpoint import CheckpointError

    args.outputs = outputs = Outputs(args.command, getattr(args, "force", False))
    try:
        if getattr(args, "out", None) is not None:
            if args.command in OUT_FOLDERS:
                outputs.folder(args.out, "--out")
            elif args.command in ("train", "reproduce"):
                writable_folder(args.out, "--out")
            elif args.command in OUT_FILES:
                outputs.file(args.out, "--out", inputs=_inputs(args))
        if getattr(args, "json", None):
            outputs.file(args.json, "--json")
        code = args.func(args)
    except (ConfigError, CheckpointError) as e:
        outputs.rollback()
        print(f"fwflock: error: {e}", file=sys.stderr)
        return 2
    if code == 0:
        outputs.commit()
    return code


def _inputs(args: argparse.Namespace) -> list[Path]:
    """The files a command reads, which it must never write over."""
    from fwflock.eval.policy import resolve

    found = []
    for name in ("checkpoint", "run"):
        value = getattr(args, name, None)
        for v in value if isinstance(value, list) else [value]:
            if isinstance(v, str):
                p = resolve(v)
                found += [p, *sorted(p.rglob("*.safetensors"))] if p.is_dir() else [p]
    return found


if __name__ == "__main__":
    sys.exit(main())
