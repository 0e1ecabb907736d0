"""The MAVLink loop against the direct JSBSim transfer, on the same flights (issue 34's targets).

For each (wind, seed): ``fwflock sitl`` flies the X8s as MAVLink vehicles and ``fwflock follow
--swarm`` flies every follower through GUIDED, two processes on loopback, at ``--speedup``. The same
flights are then flown by ``fwflock highfi --batch`` (the policy inside the simulator's loop, no
MAVLink). Both are scored alike: the states once per decision step, eqs. (6)-(8)
(:func:`fwflock.highfi.flight.score_flight`).

It prints, and writes to ``OUT/mavlink_loop.md`` (and ``.json``):

- per flight: the closest follower pair (at each decision step, and every 0.1 s for the loop), the
  mean rho and the reward, loop and direct side by side, and the loop's achieved speedup;
- per follower: the companion's latency from reading the leader's telemetry to sending the roll
  command (``decisions.csv``, ``latency_ms``), median and p99;
- the step budget: the wall time per decision step at ``--speedup`` (dt / speedup) against the
  companion's time for all its followers (the largest latency of each step), median and p99.

Usage::

    python benchmarks/mavlink_loop.py --seeds 100 101 102 103 104 --winds 0 6 --turbulence light \\
        --followers 5 --duration 200 --speedup 10 --shield --out runs/bench_mavlink
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from fwflock.config import HighFiConfig, ShieldConfig, SimConfig
from fwflock.highfi.run import run_batch
from fwflock.mavlink.sitl import free_ports


def fly_loop(args, seed: int, wind: float, out: Path) -> dict:
    """One ``sitl`` + ``follow`` flight; the sitl summary plus the companion's decisions. A folder that
    holds a finished flight of the same duration is read, not flown again (a rerun resumes)."""
    summary_path, decisions_path = out / "sitl" / "summary.json", out / "follow" / "decisions.csv"
    if summary_path.exists() and decisions_path.exists():
        summary = json.loads(summary_path.read_text())
        if abs(summary["duration"] - args.duration) < 1e-6 and not summary["interrupted"]:
            return _with_decisions(summary, decisions_path)
    if out.exists():
        raise SystemExit(f"{out} holds an unfinished flight: remove it, then run again")
    fw = [sys.executable, "-m", "fwflock.cli"]
    base = free_ports("127.0.0.1", 2 * (args.followers + 1))
    sitl = subprocess.Popen(
        [*fw, "sitl", "--followers", str(args.followers), "--duration", str(args.duration),
         "--speedup", str(args.speedup), "--seed", str(seed), "--wind-speed", str(wind),
         "--turbulence", args.turbulence, "--base-port", str(base), "--out", str(out / "sitl")],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    for line in sitl.stdout:  # its vehicles are bound, and it waits for the companion
        if line.startswith("waiting for a companion"):
            break
    else:
        raise SystemExit(f"fwflock sitl failed: {sitl.stderr.read()}")
    follow = subprocess.run(
        [*fw, "follow", "--swarm", str(out / "sitl" / "swarm.toml"), "--checkpoint", args.checkpoint,
         "--end-timeout", "5", "--out", str(out / "follow"), *(["--shield"] if args.shield else []),
         *(["--no-shield-ground"] if args.shield_air else [])],
        capture_output=True, text=True,
    )  # fmt: skip
    _, err = sitl.communicate()
    if sitl.returncode or follow.returncode:
        raise SystemExit(f"the loop failed: sitl {sitl.returncode} {err}\nfollow {follow.returncode} {follow.stderr}")
    return _with_decisions(json.loads(summary_path.read_text()), decisions_path)


def _with_decisions(summary: dict, path: Path) -> dict:
    with open(path, newline="") as fh:
        summary["decisions"] = [r for r in csv.DictReader(fh) if r["latency_ms"]]
    return summary


def percentiles(xs) -> tuple[float, float]:
    xs = np.asarray(xs, dtype=float)
    return (float(np.median(xs)), float(np.percentile(xs, 99))) if xs.size else (math.nan, math.nan)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--checkpoint", default="semp")
    p.add_argument("--seeds", type=int, nargs="+", default=[100, 101, 102, 103, 104])
    p.add_argument("--winds", type=float, nargs="+", default=[0.0, 6.0])
    p.add_argument("--turbulence", default="light")
    p.add_argument("--followers", type=int, default=5)
    p.add_argument("--duration", type=float, default=200.0)
    p.add_argument("--speedup", type=float, default=10.0)
    p.add_argument("--shield", action="store_true", help="the separation shield on, in both")
    p.add_argument("--shield-air", action="store_true", help="with --shield: on air tracks (--no-shield-ground)")
    p.add_argument("--out", default="runs/bench_mavlink")
    args = p.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    sim = SimConfig()

    loops = {}
    for w in args.winds:
        for s in args.seeds:
            t = time.perf_counter()
            loops[(w, s)] = fly_loop(args, s, w, out / f"loop-wind{w:g}-seed{s}")
            print(f"loop wind {w:g} seed {s}: {time.perf_counter() - t:.0f} s wall", file=sys.stderr, flush=True)
    hf = HighFiConfig(followers=args.followers, duration=args.duration, turbulence=args.turbulence)
    run_batch(args.checkpoint, out / "highfi", hf, args.seeds, args.winds, workers=2, log=lambda *a: None,
              shield=ShieldConfig(ground=not args.shield_air) if args.shield else None)  # fmt: skip
    direct = {
        (float(f["highfi"]["wind_speed"]), int(f["seed"])): f
        for f in json.loads((out / "highfi" / "batch.json").read_text())["flights"]
    }

    name = args.checkpoint + (" + shield" if args.shield else "")
    if args.shield and args.shield_air:
        name += " on air tracks"
    lines = [
        f"# MAVLink loop vs direct JSBSim transfer: {name}, {args.followers} followers, {args.duration:g} s, "
        f"{args.turbulence} turbulence, --speedup {args.speedup:g}",
        "",
        "| wind [m/s] | seed | closest pair, loop [m] (every 0.1 s) | closest pair, direct [m] | mean ρ, loop [m] "
        "| mean ρ, direct [m] | reward, loop | reward, direct | loop speedup |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    rows = []
    for (w, s), lp in loops.items():
        sc, d = lp["score"], direct[(w, s)]
        row = {"wind": w, "seed": s, "loop": sc, "loop_min_10hz": lp["min_follower_distance"], "direct": d,
               "speedup": lp["speedup_achieved"]}  # fmt: skip
        rows.append(row)
        lines.append(
            f"| {w:g} | {s} | {sc['min_distance']:.2f} ({lp['min_follower_distance']:.2f}) | {d['min_distance']:.2f} "
            f"| {sc['mean_rho']:.1f} | {d['mean_rho']:.1f} | {sc['reward']:.2f} | {d['reward']:.2f} "
            f"| {lp['speedup_achieved']:.2f} |"
        )
    lines += [
        "",
        "| wind [m/s] | flights with a pair < 2 m, loop | direct | mean ρ, loop / direct | reward, loop / direct |",
        "|---|---|---|---|---|",
    ]
    for w in args.winds:
        rs = [r for r in rows if r["wind"] == w]
        close_l = sum(r["loop"]["collisions"] > 0 or r["loop_min_10hz"] < 2.0 for r in rs)
        close_d = sum(int(r["direct"]["collisions"]) > 0 for r in rs)
        rho = np.mean([r["loop"]["mean_rho"] for r in rs]) / np.mean([r["direct"]["mean_rho"] for r in rs])
        rew = np.mean([r["loop"]["reward"] for r in rs]) / np.mean([r["direct"]["reward"] for r in rs])
        lines.append(f"| {w:g} | {close_l} of {len(rs)} | {close_d} of {len(rs)} | {rho:.3f} | {rew:.3f} |")

    decisions = [d for lp in loops.values() for d in lp["decisions"]]
    lines += ["", "| follower (sysid) | commands | latency median [ms] | p99 [ms] |", "|---|---|---|---|"]
    for sysid in sorted({d["sysid"] for d in decisions}, key=int):
        ms = [float(d["latency_ms"]) for d in decisions if d["sysid"] == sysid]
        med, p99 = percentiles(ms)
        lines.append(f"| {sysid} | {len(ms)} | {med:.1f} | {p99:.1f} |")
    per_step: dict[tuple, float] = {}
    for (w, s), lp in loops.items():
        for d in lp["decisions"]:
            key = (w, s, d["step"])
            per_step[key] = max(per_step.get(key, 0.0), float(d["latency_ms"]))
    med, p99 = percentiles(list(per_step.values()))
    budget = 1000 * sim.dt / args.speedup
    speedups = [lp["speedup_achieved"] for lp in loops.values()]
    lines += [
        "",
        f"Step budget at --speedup {args.speedup:g}: {budget:.0f} ms of wall time per decision step. The companion "
        f"needed {med:.1f} ms (median) and {p99:.1f} ms (p99) for all {args.followers} followers of a step, "
        f"{100 * med / budget:.0f} % and {100 * p99 / budget:.0f} % of it; the vehicles' loop ran at "
        f"{min(speedups):.2f}-{max(speedups):.2f}x.",
    ]
    text = "\n".join(lines) + "\n"
    (out / "mavlink_loop.md").write_text(text)
    for r in rows:
        r["direct"] = {k: r["direct"][k] for k in ("reward", "mean_rho", "min_distance", "collisions")}
    (out / "mavlink_loop.json").write_text(json.dumps({"args": vars(args), "rows": rows}, indent=2) + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
