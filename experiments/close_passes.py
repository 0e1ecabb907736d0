"""Where a batch of flights fails: each flight's closest pair, and how the two came together.

For every flight folder under ``BATCH`` (one ``fwflock highfi --batch`` or ``fwflock sitl`` output,
each flight with its ``trajectory.csv``) whose closest pair of followers came within ``--under``
metres, this prints the pair, the decision step, and the steps before and after it: their distance,
closing speed, headings, rolls and airspeeds; and each follower's mean distance to the leader (ρ)
over the flight, so that a follower far behind shows.

Usage::

    python experiments/close_passes.py runs/wind/semp_shield --under 2
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np


def read(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """``trajectory.csv`` as ``states [T, U, 5]`` (x, y, psi, phi, v; UAV 0 the leader) and
    ``active [T, U]``."""
    rows: dict[int, dict[int, dict]] = defaultdict(dict)
    with open(path, newline="") as fh:
        for r in csv.DictReader(fh):
            rows[int(r["step"])][int(r["uav"])] = r
    steps, uavs = max(rows) + 1, max(max(u) for u in rows.values()) + 1
    states, active = np.zeros((steps, uavs, 5)), np.zeros((steps, uavs), dtype=bool)
    for t, by in rows.items():
        for u, r in by.items():
            states[t, u] = [float(r[k]) for k in ("x", "y", "psi", "phi", "v")]
            active[t, u] = r["active"] == "1"
    return states, active


def closest_pair(states: np.ndarray, active: np.ndarray) -> tuple[float, int, int, int]:
    """(distance, step, i, j) of the closest pair of active followers at any decision step."""
    pos = states[:, 1:, :2]
    d = np.linalg.norm(pos[:, :, None] - pos[:, None], axis=-1)
    both = active[:, 1:, None] & active[:, None, 1:]
    d = np.where(both & ~np.eye(d.shape[1], dtype=bool), d, np.inf)
    t, i, j = np.unravel_index(np.argmin(d), d.shape)
    return float(d[t, i, j]), int(t), int(i) + 1, int(j) + 1


def report(flight: Path, under: float, around: int = 6) -> list[str]:
    states, active = read(flight / "trajectory.csv")
    gap, t0, i, j = closest_pair(states, active)
    if gap >= under:
        return []
    lines = [f"## {flight.name}: UAVs {i} and {j}, {gap:.2f} m at step {t0}", ""]
    lines += ["| step | distance [m] | closing [m/s] | psi i, j [deg] | phi i, j [deg] | v i, j [m/s] |"]
    lines += ["|---|---|---|---|---|---|"]
    prev = None
    for t in range(max(0, t0 - around), min(len(states), t0 + 3)):
        a, b = states[t, i], states[t, j]
        d = math.hypot(a[0] - b[0], a[1] - b[1])
        closing = "" if prev is None else f"{prev - d:.1f}"
        prev = d
        lines.append(
            f"| {t} | {d:.2f} | {closing} | {math.degrees(a[2]):.0f}, {math.degrees(b[2]):.0f} | "
            f"{math.degrees(a[3]):.0f}, {math.degrees(b[3]):.0f} | {a[4]:.1f}, {b[4]:.1f} |"
        )
    rho = np.linalg.norm(states[:, 1:, :2] - states[:, :1, :2], axis=-1)
    mean = np.where(active[:, 1:], rho, np.nan)
    per = np.nanmean(mean, axis=0)
    lines += ["", "mean rho per follower [m]: " + ", ".join(f"{k + 1}: {r:.0f}" for k, r in enumerate(per)), ""]
    return lines


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("batch", help="a folder of flights, each with its trajectory.csv")
    p.add_argument("--under", type=float, default=2.0, help="report flights whose closest pair is under this [m]")
    args = p.parse_args(argv)
    flights = sorted(f.parent for f in Path(args.batch).glob("*/trajectory.csv"))
    if not flights:
        print(f"close_passes: error: no */trajectory.csv under {args.batch}", file=sys.stderr)
        return 2
    out = [f"# Closest pairs under {args.under:g} m in {args.batch} ({len(flights)} flights)", ""]
    for f in flights:
        out += report(f, args.under)
    print("\n".join(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
