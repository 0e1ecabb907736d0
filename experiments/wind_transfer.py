"""The JSBSim transfer test in strong wind: a policy, the same policy behind the shield, and the rule
controller, on the same flights (seeds x winds x turbulence levels), side by side.

Each controller flies one ``fwflock highfi --batch`` (its ``batch.md`` and ``batch.json`` under
``--out``); this script writes one table of them per (turbulence, wind) cell: flights with a pair
closer than 2 m, the closest pair, the mean rho and the reward, each over the cell's flights.

Usage::

    python experiments/wind_transfer.py --checkpoint semp --seeds 100 101 102 103 104 \\
        --winds 0 5 8 10 --turbulence light moderate --followers 10 --wind-ramp 10 \\
        --out experiments/results/wind/semp_ramp10
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from fwflock.config import ConfigError, HighFiConfig, ShieldConfig
from fwflock.highfi.run import run_batch

CONTROLLERS = ("policy", "shield", "air", "rule")


def controllers(checkpoint: str, which=CONTROLLERS) -> list[tuple[str, str, str, ShieldConfig | None]]:
    """(name, folder, checkpoint, shield) of each controller compared, of ``which``: the policy alone
    (``policy``), behind the default shield (``shield``: ground tracks from each follower's drift),
    behind the shield on air tracks (``air``: eq. 1 alone, ``ground=False``), and the rule controller."""
    name = Path(checkpoint).name
    every = {
        "policy": (checkpoint, name, checkpoint, None),
        "shield": (f"{checkpoint} + shield", f"{name}_shield", checkpoint, ShieldConfig()),
        "air": (f"{checkpoint} + air-track shield", f"{name}_shield_air", checkpoint, ShieldConfig(ground=False)),
        "rule": ("rule", "rule", "rule", None),
    }
    return [every[w] for w in CONTROLLERS if w in which]


def cell_rows(batch: dict) -> dict[tuple[str, float], dict]:
    """Per (turbulence, wind): flights, flights with a pair under the collision distance, the closest
    pair, and the mean rho and reward over the cell's flights."""
    cells: dict[tuple[str, float], list[dict]] = {}
    for f in batch["flights"]:
        cfg = f["highfi"]
        cells.setdefault((cfg["turbulence"], float(cfg["wind_speed"])), []).append(f)
    out = {}
    for key, fs in cells.items():
        out[key] = {
            "flights": len(fs),
            "close": sum(int(f["collisions"]) > 0 for f in fs),
            "closest": min(float(f["min_distance"]) for f in fs),
            "mean_rho": sum(float(f["mean_rho"]) for f in fs) / len(fs),
            "reward": sum(float(f["reward"]) for f in fs) / len(fs),
        }
    return out


def table(results: dict[str, dict[tuple[str, float], dict]], head: str) -> str:
    names = list(results)
    keys = sorted(next(iter(results.values())))
    lines = [head, "", "| turbulence | wind [m/s] | " + " | ".join(names) + " |", "|---|---|" + "---|" * len(names)]
    for key in keys:
        cells = []
        for n in names:
            r = results[n][key]
            cells.append(
                f"{r['close']}/{r['flights']} < 2 m, closest {r['closest']:.2f} m, rho {r['mean_rho']:.1f} m, "
                f"reward {r['reward']:.1f}"
            )
        lines.append(f"| {key[0]} | {key[1]:g} | " + " | ".join(cells) + " |")
    lines += ["", "| controller | flights with a pair < 2 m | closest pair [m] | mean rho [m] | reward |"]
    lines.append("|---|---|---|---|---|")
    for n in names:
        rs = list(results[n].values())
        flights = sum(r["flights"] for r in rs)
        close = sum(r["close"] for r in rs)
        rho = sum(r["mean_rho"] * r["flights"] for r in rs) / flights
        reward = sum(r["reward"] * r["flights"] for r in rs) / flights
        closest = min(r["closest"] for r in rs)
        lines.append(f"| {n} | {close} of {flights} | {closest:.2f} | {rho:.1f} | {reward:.1f} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", default="semp", help="the policy (a shipped name or a policy file)")
    p.add_argument("--seeds", type=int, nargs="+", default=[100, 101, 102, 103, 104])
    p.add_argument("--winds", type=float, nargs="+", default=[0.0, 5.0, 8.0, 10.0])
    p.add_argument("--turbulence", nargs="+", default=["light", "moderate"])
    p.add_argument("--followers", type=int, default=10)
    p.add_argument("--wind-ramp", type=float, default=0.0, help="HighFiConfig.wind_ramp [s]")
    p.add_argument("--duration", type=float, default=200.0, help="seconds per flight")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--controllers", nargs="+", choices=CONTROLLERS, default=list(CONTROLLERS))
    p.add_argument("--out", required=True, help="a new folder: one batch per controller, and wind.md")
    args = p.parse_args(argv)
    out = Path(args.out)
    try:
        if out.exists() and any(out.iterdir()):
            raise ConfigError(f"--out {out} is not empty; give a new folder")
        cfg = HighFiConfig(followers=args.followers, wind_ramp=args.wind_ramp, duration=args.duration)
        for level in args.turbulence:
            HighFiConfig(turbulence=level)
        results = {}
        for name, folder, checkpoint, shield in controllers(args.checkpoint, args.controllers):
            folder = out / folder
            run_batch(
                checkpoint, folder, cfg, seeds=args.seeds, winds=args.winds, workers=args.workers,
                log=lambda *_: None, turbulences=args.turbulence, shield=shield, progress=True,
            )  # fmt: skip
            results[name] = cell_rows(json.loads((folder / "batch.json").read_text()))
    except ConfigError as e:
        print(f"wind_transfer: error: {e}", file=sys.stderr)
        return 2
    head = (
        f"# JSBSim, {args.followers} followers, seeds {' '.join(map(str, args.seeds))}, winds "
        f"{' '.join(f'{w:g}' for w in args.winds)} m/s, turbulence {' '.join(args.turbulence)}, "
        f"wind ramp {args.wind_ramp:g} s, {args.duration:g} s per flight"
    )
    text = table(results, head)
    (out / "wind.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
