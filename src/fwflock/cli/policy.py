"""``fwflock package-policy`` and ``fwflock export``: policy files and ONNX."""

from __future__ import annotations

import argparse
import json

from fwflock import checks
from fwflock.cli.common import (
    add_force,
)
from fwflock.config import ConfigError


def _cmd_package(args: argparse.Namespace) -> int:
    from fwflock.eval.package import package_run, write_model_card
    from fwflock.eval.policy import load_policy, run_folder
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
    from fwflock.deploy import export_onnx, parity
    from fwflock.eval.policy import load_policy

    pol = load_policy(args.checkpoint)
    path = export_onnx(pol.actor, args.out, others=args.others)
    k = 256
    err = parity(pol.actor, path, args.others, samples=k)
    print(f"onnx: {path}\nmax |onnx - torch| over {k} observations: {err:.2e}")
    return 0 if err <= 1e-5 else 1


def add_package_policy(sub: argparse._SubParsersAction) -> None:
    pk = sub.add_parser("package-policy", help="write a run's actor as one self-contained policy file")
    pk.add_argument("run", help="run folder (RUN_DIR/semp__seed0) or a training folder with one run")
    pk.add_argument("--out", required=True, help="policy file to write (.safetensors)")
    pk.set_defaults(func=_cmd_package)
    add_force(pk)


def add_export(sub: argparse._SubParsersAction) -> None:
    ex = sub.add_parser("export", help="export a policy's actor to ONNX and check it against PyTorch")
    ex.add_argument("--checkpoint", required=True, help="policy file, run folder, or a shipped policy name")
    ex.add_argument("--out", required=True, help="ONNX file to write")
    ex.add_argument(
        "--others", type=checks.integer(1, 199), default=9, help="padded neighbour rows J = N - 1 (default 9)"
    )
    ex.set_defaults(func=_cmd_export)
    add_force(ex)
