"""``fwflock train`` (PS-CACER, Algorithm 1) and ``fwflock nets``."""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

from fwflock import checks
from fwflock.cli.common import (
    add_links,
    add_set,
    link_config,
    parse_set,
)
from fwflock.config import ConfigError, split_overrides


def _cmd_train(args: argparse.Namespace) -> int:
    import torch

    from fwflock.config import NetConfig
    from fwflock.train.checkpoint import CheckpointError
    from fwflock.train.settings import Settings, TrainingError, preset, split_settings
    from fwflock.train.trainer import Trainer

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
                    ("--delay/--loss/--position-noise", None if link_config(args).perfect else True),
                    ("--init", args.init),
                )
                if val is not None
            ]
            if given:
                raise ConfigError(
                    f"--resume rebuilds the run from its config.json; drop {', '.join(given)} "
                    "(only --episodes, to extend it, and --snapshot-every may change)"
                )
            trainer = Trainer.resume(
                args.resume, progress=not args.no_progress, episodes=args.episodes, snapshot_every=args.snapshot_every
            )
            out = Path(args.resume)
        else:
            if args.out is None:
                raise ConfigError("--out is required (or --resume RUN_DIR)")
            args.embedding = args.embedding or ["semp"]
            args.seeds = args.seeds if args.seeds is not None else [0]
            args.preset = args.preset or "robust"
            chosen = preset(args.preset)
            t_over, n_over, e_over = split_settings(parse_set(args.set))
            if args.episodes is not None:
                t_over["episodes"] = args.episodes
            if args.snapshot_every is not None:
                t_over["snapshot_every"] = args.snapshot_every
            if args.compile:
                t_over["compile"] = True
            train = dataclasses.replace(chosen.train, **t_over)
            sim, scenario, reward = split_overrides({**chosen.env_overrides(), **e_over})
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
                links=link_config(args),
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


def add_train(sub: argparse._SubParsersAction) -> None:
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
        "learner: it learns), robust_wind (robust in 0-10 m/s of wind and gusts), quick (minutes), smoke (seconds)",
    )
    train.add_argument("--episodes", type=int, help="override the preset's number of episodes M")
    train.add_argument("--out", help="run folder (config, checkpoint, logs, weights)")
    train.add_argument("--resume", metavar="RUN_DIR", help="continue the run in RUN_DIR from its checkpoint")
    train.add_argument(
        "--snapshot-every", type=int, metavar="K",
        help="keep the actor every K episodes in RUN/snapshots/ (TrainConfig.snapshot_every); with --resume, "
        "from now on",
    )  # fmt: skip
    train.add_argument("--device", type=checks.device, default="cpu", help="torch device (cpu, cuda)")
    train.add_argument("--compile", action="store_true", help="fused, compiled engine (3x faster)")
    train.add_argument("--no-progress", action="store_true", help="no progress bar")
    train.add_argument(
        "--init", metavar="RUN_DIR", help="start from the final weights of the same (embedding, seed) in RUN_DIR"
    )
    add_links(train)  # training through imperfect radio links (an ablation; perfect by default)
    add_set(train, "TrainConfig/NetConfig/SimConfig/ScenarioConfig/RewardConfig")
    train.set_defaults(func=_cmd_train)


def add_nets(sub: argparse._SubParsersAction) -> None:
    nets = sub.add_parser("nets", help="list the set embeddings with the actor's and critic's parameter counts")
    nets.add_argument("--embedding", nargs="+", help="embeddings to list (default: all registered)")
    nets.set_defaults(func=_cmd_nets)
