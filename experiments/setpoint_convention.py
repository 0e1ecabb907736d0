"""What the MAVLink leader-setpoint convention costs: the JSBSim transfer test with the leader's setpoints
shown as trained (``coming``) and as MAVLink gives them (``flown``), on the same flights.

A policy trained with ``SimConfig.leader_setpoint_obs = "coming"`` sees in s_6^e and s_9^e (eq. 2)
the roll and airspeed setpoints the leader flies over the coming step. Over MAVLink a follower sees
the leader's NAV_CONTROLLER_OUTPUT, the setpoints its controller flies now, so a step change reaches
the followers one decision step late: the ``flown`` convention (``docs/autopilots.md``). This
script flies ``fwflock highfi``'s flights both ways, everything else equal (the same seeds,
spawn, leader program, wind and turbulence), and prints the closest pair, mean rho and reward of
each, and their ratios (flown / coming). Comparing those ratios with the MAVLink loop's against
the direct transfer (``benchmarks/mavlink_loop.py``) says how much of the loop's difference the
convention alone explains.

Usage::

    python experiments/setpoint_convention.py --checkpoint semp --seeds 100 101 102 103 104 \\
        --winds 0 6 --turbulence light --followers 5 --duration 200 \\
        --out experiments/results/mavlink/setpoint_convention
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import multiprocessing as mp
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

CONVENTIONS = ("coming", "flown")


def fly(job: dict) -> dict:
    """One flight, in a worker process: its summary."""
    import torch

    from fwflock.config import HighFiConfig
    from fwflock.eval.follower import follower_actor
    from fwflock.eval.squad import flight_summary
    from fwflock.highfi.flight import fly_highfi

    torch.set_num_threads(1)
    actor, sim, reward, _ = follower_actor(job["checkpoint"])
    sim = dataclasses.replace(sim, leader_setpoint_obs=job["convention"])
    cfg = HighFiConfig(followers=job["followers"], duration=job["duration"], wind_speed=job["wind"],
                       turbulence=job["turbulence"])  # fmt: skip
    flight = fly_highfi(actor, cfg, sim, reward, seed=job["seed"])
    return {**job, **flight_summary(flight.flight, reward)}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", default="semp")
    p.add_argument("--seeds", type=int, nargs="+", default=[100, 101, 102, 103, 104])
    p.add_argument("--winds", type=float, nargs="+", default=[0.0, 6.0])
    p.add_argument("--turbulence", default="light")
    p.add_argument("--followers", type=int, default=5)
    p.add_argument("--duration", type=float, default=200.0)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--out", default="runs/setpoint_convention")
    args = p.parse_args()
    out = Path(args.out)
    if (out / "setpoint_convention.json").exists():
        raise SystemExit(f"{out} already holds setpoint_convention.json: give a new --out")
    jobs = [{"checkpoint": args.checkpoint, "convention": c, "seed": s, "wind": w, "followers": args.followers,
             "duration": args.duration, "turbulence": args.turbulence}
            for w in args.winds for s in args.seeds for c in CONVENTIONS]  # fmt: skip
    with ProcessPoolExecutor(args.workers, mp_context=mp.get_context("spawn")) as pool:
        results = list(pool.map(fly, jobs))
    by = {(r["wind"], r["seed"], r["convention"]): r for r in results}
    lines = [
        f"# The leader's setpoints as trained (coming) and as MAVLink shows them (flown): {args.checkpoint}, "
        f"{args.followers} followers, {args.duration:g} s, {args.turbulence} turbulence (JSBSim)",
        "",
        "| wind [m/s] | seed | closest pair, coming / flown [m] | mean ρ, coming / flown [m] "
        "| reward, coming / flown |",
        "|---|---|---|---|---|",
    ]
    for w in args.winds:
        for s in args.seeds:
            a, b = by[(w, s, "coming")], by[(w, s, "flown")]
            lines.append(f"| {w:g} | {s} | {a['min_distance']:.2f} / {b['min_distance']:.2f} | "
                         f"{a['mean_rho']:.1f} / {b['mean_rho']:.1f} | "
                         f"{a['reward']:.2f} / {b['reward']:.2f} |")  # fmt: skip
    lines += ["", "| wind [m/s] | flights with a pair < 2 m, coming / flown | mean ρ, flown ÷ coming | "
              "reward, flown ÷ coming |", "|---|---|---|---|"]  # fmt: skip
    for w in args.winds:
        cell = {c: [by[(w, s, c)] for s in args.seeds] for c in CONVENTIONS}
        close = {c: sum(int(r["collisions"]) > 0 for r in rs) for c, rs in cell.items()}
        rho = {c: np.mean([r["mean_rho"] for r in rs]) for c, rs in cell.items()}
        rew = {c: np.mean([r["reward"] for r in rs]) for c, rs in cell.items()}
        lines.append(f"| {w:g} | {close['coming']} / {close['flown']} of {len(args.seeds)} | "
                     f"{rho['flown'] / rho['coming']:.3f} | {rew['flown'] / rew['coming']:.3f} |")  # fmt: skip
    text = "\n".join(lines) + "\n"
    print(text)
    out.mkdir(parents=True, exist_ok=True)
    (out / "setpoint_convention.md").write_text(text)
    (out / "setpoint_convention.json").write_text(json.dumps({"args": vars(args), "flights": results}, indent=1))


if __name__ == "__main__":
    main()
