"""``fwflock highfi``, ``highfi-check`` and ``highfi-fit``: the transfer to JSBSim."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from fwflock import checks
from fwflock.cli.common import (
    add_force,
    add_shield,
    link_config,
    shield_config,
)
from fwflock.config import ConfigError


def _highfi_config(args: argparse.Namespace):
    from fwflock.config import HighFiConfig

    kw = {"followers": args.followers, "duration": args.duration, "wind_speed": args.wind_speed}
    if len(args.turbulence) > 1 and not args.batch:
        raise ConfigError("--turbulence takes one level for a single flight (several only with --batch)")
    kw.update(wind_from=args.wind_from, turbulence=args.turbulence[0], wind_ramp=args.wind_ramp)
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
        shield = shield_config(args)
        run_batch(
            args.checkpoint,
            args.out,
            cfg,
            seeds=args.seeds,
            winds=args.winds,
            onnx=args.onnx,
            workers=args.workers,
            log=print,
            turbulences=args.turbulence,
            shield=shield,
            links=link_config(args),
            progress=not args.no_progress,
        )
        print(f"batch: {Path(args.out) / 'batch.md'}")
        return 0
    summary = run_flight(
        args.checkpoint,
        args.out,
        cfg,
        seed=args.seed,
        onnx=args.onnx,
        shield=shield_config(args),
        links=link_config(args),
    )
    print(json.dumps({k: v for k, v in summary.items() if k != "highfi"}, indent=2))
    out = Path(args.out)
    print(f"figure: {out / 'highfi.png'}\ntrajectory: {out / 'trajectory.csv'}\nsummary: {out / 'summary.json'}")
    return 0


def _cmd_highfi_check(args: argparse.Namespace) -> int:
    from fwflock.highfi.checks import format_checks, step_responses, trim_table, turn_rates
    from fwflock.highfi.plots import plot_step_responses

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    trims, steps, turns = trim_table(), step_responses(), turn_rates()
    print(format_checks(trims, steps, turns))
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


def add_highfi(sub: argparse._SubParsersAction) -> None:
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
        "--wind-ramp", type=float, default=0.0,
        help="seconds over which the wind rises from 0 after the still-air trim (0: at once; HighFiConfig.wind_ramp)",
    )  # fmt: skip
    hf.add_argument(
        "--turbulence", nargs="+", default=["none"], help="none, light, moderate, severe (Dryden); several with --batch"
    )
    hf.add_argument("--onnx", action="store_true", help="run the followers' policy on ONNX Runtime")
    add_shield(hf, links=True)
    hf.add_argument("--batch", action="store_true", help="fly every --seeds x --winds and report the spread")
    hf.add_argument("--seeds", type=checks.seed, nargs="+", default=[0, 1, 2], help="seeds for --batch")
    hf.add_argument("--winds", type=float, nargs="+", default=[0.0, 3.0, 6.0], help="wind speeds for --batch")
    hf.add_argument("--workers", type=int, default=2, help="worker processes for --batch")
    hf.add_argument("--no-progress", action="store_true", help="no progress bar over the --batch flights")
    hf.set_defaults(func=_cmd_highfi)
    add_force(hf)


def add_highfi_check(sub: argparse._SubParsersAction) -> None:
    hc = sub.add_parser("highfi-check", help="X8 trim, autopilot step responses, turn rate against eq. (1)")
    hc.add_argument("--out", default="runs/highfi-check", help="output folder")
    hc.set_defaults(func=_cmd_highfi_check)
    add_force(hc)


def add_highfi_fit(sub: argparse._SubParsersAction) -> None:
    hfit = sub.add_parser(
        "highfi-fit", help="fit SimConfig's roll and airspeed lags (and a turn-rate factor) to JSBSim"
    )
    hfit.add_argument("--out", default="runs/highfi-fit", help="output folder")
    hfit.set_defaults(func=_cmd_highfi_fit)
    add_force(hfit)
