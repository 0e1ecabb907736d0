"""``fwflock sitl``: JSBSim X8s that speak MAVLink (a leader and N followers), for ``fwflock follow``."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from fwflock import checks
from fwflock.cli.common import add_force
from fwflock.config import ConfigError


def _cmd_sitl(args: argparse.Namespace) -> int:
    from fwflock.config import HighFiConfig
    from fwflock.mavlink.signing import load_signing_key
    from fwflock.mavlink.sitl import SitlConfig, run_sitl
    from fwflock.mavlink.vehicle import require_pymavlink

    cfg = SitlConfig(
        followers=args.followers, speedup=args.speedup, duration=args.duration,
        base_port=args.base_port, seed=args.seed, wait=args.wait, leader=args.leader, hub=args.hub,
    )  # fmt: skip
    if not 0 <= args.wind_speed <= 15:
        raise ConfigError(f"--wind-speed must be in [0, 15] m/s (got {args.wind_speed})")
    if not math.isfinite(args.wind_from):
        raise ConfigError(f"--wind-from must be a finite direction [deg] (got {args.wind_from})")
    hf = HighFiConfig(
        followers=args.followers, duration=args.duration, wind_speed=args.wind_speed,
        wind_from=args.wind_from, turbulence=args.turbulence,
    )  # fmt: skip
    key = load_signing_key(args.signing_key) if args.signing_key is not None else None
    require_pymavlink()
    key_path = str(Path(args.signing_key).resolve()) if args.signing_key is not None else None
    summary = run_sitl(cfg, hf, args.out, key, key_path)
    out = Path(args.out)
    closest = "n/a" if summary["min_distance"] is None else f"{summary['min_distance']:.1f} m"
    ended = " (interrupted)" if summary["interrupted"] else ""
    print(
        f"flew {summary['duration']:g} s in {summary['wall_s']:.1f} s"
        f"{ended}; min distance {closest}\n"
        f"vehicles: {out / 'vehicles.json'}\nswarm: {out / 'swarm.toml'}\n"
        f"trajectory: {out / 'trajectory.csv'}\nsummary: {out / 'summary.json'}"
    )
    return 0


def add_sitl(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sitl", help="JSBSim X8s that speak MAVLink like ArduPlane: a leader and N followers")
    p.add_argument("--followers", type=int, default=2, help="followers, system ids 2..N+1 (1..10)")
    p.add_argument("--speedup", type=float, default=1.0, help="simulated seconds per real second")
    p.add_argument("--duration", type=float, default=600.0, help="simulated flight time [s]")
    p.add_argument("--seed", type=checks.seed, default=0, help="seed of the spawn, the leader's speeds, turbulence")
    p.add_argument("--wind-speed", type=float, default=0.0, help="steady wind [m/s]")
    p.add_argument("--wind-from", type=float, default=270.0, help="direction the wind blows from [deg]")
    p.add_argument("--turbulence", default="none", help="none, light, moderate, severe (Dryden)")
    p.add_argument(
        "--signing-key", default=None, metavar="FILE",
        help="MAVLink 2 signing key (32 bytes, or 64 hex digits): sign everything, refuse unsigned commands",
    )  # fmt: skip
    p.add_argument(
        "--base-port", type=int, default=14560,
        help="UDP port of vehicle 1's companion endpoint; vehicle s listens on base + 2(s-1) and the next port",
    )  # fmt: skip
    p.add_argument(
        "--wait", action=argparse.BooleanOptionalAction, default=True,
        help="hold the clock at 0 until every vehicle's companion endpoint has heard from a client, as "
        "ArduPilot's SITL waits for its first connection (default: on; --no-wait flies at once)",
    )  # fmt: skip
    p.add_argument(
        "--leader", default="program",
        help="who flies the leader: program (AUTO, the highfi program; default) or guided (GUIDED, flown from a "
        "ground station such as fwflock gcs --backend mavlink)",
    )  # fmt: skip
    p.add_argument(
        "--hub", action="store_true",
        help="also one endpoint that carries every vehicle, as a router does (the port after the vehicles')",
    )  # fmt: skip
    p.add_argument("--out", default="runs/sitl", help="output folder (vehicles.json, swarm.toml, trajectory)")
    p.set_defaults(func=_cmd_sitl)
    add_force(p)
