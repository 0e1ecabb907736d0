"""What JSBSim's Dryden turbulence does to each X8's drift, against the kinematic model's gusts.

Each X8 flies straight and level at 15 m/s (its autopilot holding the trim), in a steady wind and
light or moderate turbulence, and reports its drift once a second: its ground velocity less its true
airspeed along its heading (``X8.drift``, what the shield's ground tracks take). Per level this
prints the drift's standard deviation per axis about the steady wind, its one-second and five-second
autocorrelation, the correlation time that an Ornstein-Uhlenbeck process with that one-second
autocorrelation has, and the s.d. of the difference between two UAVs' drifts (what separates a
pair). ``ScenarioConfig.gust_sigma`` and ``gust_tau`` are the kinematic model's counterparts.

Usage::

    python experiments/turbulence_stats.py --uavs 8 --duration 300 --wind 8
"""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np

from fwflock.highfi.uav import X8, LocalFrame


def drifts(level: str, uavs: int, duration: float, wind: float, seed: int) -> np.ndarray:
    """``[T, U, 2]`` each X8's drift [m/s], once a second, after 20 s to settle."""
    frame = LocalFrame()
    fleet = [
        X8(frame, 0.0, 300.0 * i, 0.0, 15.0, 100.0, wind_speed=wind, wind_from=270.0, turbulence=level,
           seed=seed * 101 + i, wind_ramp=10.0)
        for i in range(uavs)
    ]  # fmt: skip
    rows = []
    for t in range(int(duration) + 20):
        for u in fleet:
            u.run(1.0)
        if t >= 20:
            rows.append([u.drift() for u in fleet])
    return np.array(rows)


def autocorrelation(x: np.ndarray, lag: int) -> float:
    """Mean over UAVs and axes of the lag-``lag`` autocorrelation of ``x [T, U, 2]`` about its mean."""
    x = x - x.mean(0)
    return float(((x[lag:] * x[:-lag]).mean(0) / x.var(0)).mean())


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--uavs", type=int, default=8)
    p.add_argument("--duration", type=float, default=300.0, help="seconds recorded per UAV")
    p.add_argument("--wind", type=float, default=8.0, help="steady wind [m/s], from the west")
    p.add_argument("--levels", nargs="+", default=["light", "moderate"])
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    if args.uavs < 2 or args.duration < 10:
        print("turbulence_stats: error: --uavs must be >= 2 and --duration >= 10 s", file=sys.stderr)
        return 2
    print(f"# X8 drift in JSBSim: {args.uavs} UAVs x {args.duration:g} s, wind {args.wind:g} m/s, seed {args.seed}\n")
    print("| turbulence | drift s.d. per axis [m/s] | autocorrelation at 1 s | at 5 s | OU correlation time [s] "
          "| s.d. of a pair's difference per axis [m/s] |")  # fmt: skip
    print("|---|---|---|---|---|---|")
    for level in args.levels:
        d = drifts(level, args.uavs, args.duration, args.wind, args.seed)
        sd = float(d.std(0).mean())
        r1, r5 = autocorrelation(d, 1), autocorrelation(d, 5)
        tau = -1.0 / math.log(r1) if 0 < r1 < 1 else math.inf
        pair = float((d[:, 1:] - d[:, :1]).std(0).mean())
        print(f"| {level} | {sd:.2f} | {r1:.2f} | {r5:.2f} | {tau:.1f} | {pair:.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
