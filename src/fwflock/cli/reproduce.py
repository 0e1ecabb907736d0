"""``fwflock reproduce``: train and evaluate every (embedding, seed), Table II and Figs. 4-6."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from fwflock import checks


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from fwflock.reproduce import StoppedError, reproduce

    try:
        files = reproduce(
            args.out,
            preset=args.preset,
            embeddings=tuple(args.embedding),
            seeds=tuple(args.seeds) if args.seeds is not None else None,
            workers=args.workers,
            ray_address=args.ray,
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


def add_reproduce(sub: argparse._SubParsersAction) -> None:
    rp = sub.add_parser("reproduce", help="train the four embeddings, evaluate them, write Table II and Figs. 4-6")
    rp.add_argument(
        "--preset",
        default="quick",
        help="paper (the full protocol), scaled (the same with rewards x 0.01: it learns), robust (the shipped "
        "setting: scaled behind mixed leaders, squads of 3-20), robust_wind (robust in wind), quick (minutes), "
        "smoke (seconds); the presets of fwflock train",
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
