"""The ``fwflock`` command line. User mistakes print one line and exit with code 2."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import NoReturn

from fwflock.cli import evaluate, fly, gcs, highfi, policy, reproduce, train
from fwflock.config import ConfigError

OUT_FOLDERS = ("fly", "squad", "highfi", "highfi-check", "highfi-fit", "robustness")


OUT_FILES = ("export",)


class _Parser(argparse.ArgumentParser):
    """argparse's parser, with a usage mistake on one line and exit code 2 (``--help`` has the usage)."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="fwflock", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)
    fly.add_fly(sub)
    train.add_train(sub)
    evaluate.add_evaluate(sub)
    evaluate.add_compare(sub)
    fly.add_squad(sub)
    reproduce.add_reproduce(sub)
    policy.add_package_policy(sub)
    policy.add_export(sub)
    highfi.add_highfi(sub)
    highfi.add_highfi_check(sub)
    highfi.add_highfi_fit(sub)
    evaluate.add_robustness(sub)
    gcs.add_gcs(sub)
    train.add_nets(sub)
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
