"""The ``fwflock`` command line. User mistakes print one line and exit with code 2."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import NoReturn

from fwflock.cli import evaluate, fly, follow, gcs, highfi, policy, reproduce, sitl, train
from fwflock.config import ConfigError

OUT_FOLDERS = ("fly", "squad", "highfi", "highfi-check", "highfi-fit", "robustness", "follow", "sitl")


OUT_FILES = ("export",)


class _Parser(argparse.ArgumentParser):
    """argparse's parser, with a usage mistake on one line and exit code 2 (``--help`` has the usage)."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="fwflock", description=__doc__)
    p.add_argument(
        "--import", dest="imports", action="append", default=[], metavar="MODULE",
        help="import a module (a name on the Python path, or a .py file) before the command, e.g. one that "
        "registers your own leader or embedding (docs/extend.md); repeatable",
    )  # fmt: skip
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
    sitl.add_sitl(sub)
    gcs.add_gcs(sub)
    follow.add_follow(sub)
    train.add_nets(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    from fwflock.outputs import Outputs, writable_folder

    parser = build_parser()
    args = parser.parse_args(argv)
    from fwflock.train.checkpoint import CheckpointError

    args.outputs = outputs = Outputs(args.command, getattr(args, "force", False))
    try:
        for name in args.imports:
            _import(name)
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


def _import(name: str) -> None:
    """Import ``name``, a module on the Python path or a ``.py`` file (``--import``), for what it registers."""
    import importlib
    import importlib.util

    try:
        if name.endswith(".py"):
            path = Path(name)
            if not path.is_file():
                raise ConfigError(f"--import {name}: no such file")
            spec = importlib.util.spec_from_file_location(path.stem, path)
            module = importlib.util.module_from_spec(spec)
            sys.modules[path.stem] = module
            spec.loader.exec_module(module)
        else:
            importlib.import_module(name)
    except ConfigError:
        raise
    except Exception as e:  # a user's module: whatever it raises is one line
        raise ConfigError(f"--import {name}: {type(e).__name__}: {e}") from None
