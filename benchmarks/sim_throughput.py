"""Simulator throughput: decision steps of the batched flock, observation (eqs. 2-3) and reward (eqs. 6-8)
included, in UAV-steps per second, on one CPU thread by default.

Usage:
    python benchmarks/sim_throughput.py [--batches 1 64 1024 8192] [--followers 10] [--repeats 5]

Each row is measured in this run: fwflock eager, fwflock with ``compile=True``, and, when the ``vmas``
package is importable, VMAS's ``flocking`` scenario with the same number of agents (1 + n). A UAV-step
is one UAV (leader or follower) advanced one decision step; the follower-step rate is also shown.
The table reports the median over repeats and the min-max spread; ratios use medians.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import warnings

import torch

from fwflock import FlockEnv, ScenarioConfig
from timing import seconds_per_call


def _steps_for(batch: int) -> int:
    return max(3, min(200, 40_000 // max(batch, 1)))


def bench_fwflock(batch: int, n: int, compile: bool, repeats: int, seed: int = 0) -> list[float]:
    sc = ScenarioConfig(min_followers=n, max_followers=n, max_steps=10**9)
    env = FlockEnv(batch, scenario=sc, seed=seed, compile=compile)
    env.reset()
    g = torch.Generator().manual_seed(seed)
    high = env.flock.action_high
    actions = [(torch.rand(batch, n, 2, generator=g) * 2 - 1) * high for _ in range(8)]
    k = [0]

    def step():
        env.step(actions[k[0] % 8])
        k[0] += 1

    return seconds_per_call(step, _steps_for(batch), repeats, warmup=2)


def bench_vmas(batch: int, n_agents: int, repeats: int, seed: int = 0) -> list[float] | None:
    try:
        import vmas
    except ImportError:
        return None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        env = vmas.make_env(
            "flocking", num_envs=batch, device="cpu", continuous_actions=True, n_agents=n_agents, seed=seed
        )
    env.reset()
    g = torch.Generator().manual_seed(seed)
    actions = [[torch.rand(batch, 2, generator=g) * 2 - 1 for _ in env.agents] for _ in range(4)]
    k = [0]

    def step():
        env.step(actions[k[0] % 4])
        k[0] += 1

    return seconds_per_call(step, max(2, _steps_for(batch) // 10), max(2, repeats // 2), warmup=2)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--batches", type=int, nargs="+", default=[1, 64, 1024, 8192], help="flocks per batch B")
    p.add_argument("--followers", type=int, default=10, help="followers n per flock")
    p.add_argument("--repeats", type=int, default=5, help="timed repeats per cell")
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    p.add_argument("--no-compile", action="store_true", help="skip the torch.compile column")
    p.add_argument("--no-vmas", action="store_true", help="skip VMAS even if installed")
    args = p.parse_args(argv)
    if args.followers < 1 or min(args.batches) < 1 or args.repeats < 1 or args.threads < 1:
        print("sim_throughput: --followers, --batches, --repeats and --threads must be >= 1", file=sys.stderr)
        return 2
    torch.set_num_threads(args.threads)
    n, uavs = args.followers, args.followers + 1
    print(f"# fwflock simulator throughput: n = {n} followers (+1 leader), {args.threads} CPU thread(s)")
    print(f"# torch {torch.__version__}; median of {args.repeats} repeats [min-max]; M = 10^6 per second\n")
    header = "| B | engine | ms/step | M UAV-steps/s | M follower-steps/s | vs eager | vs VMAS |"
    print(header)
    print("|---" * (header.count("|") - 1) + "|")
    for b in args.batches:
        rows = [("fwflock eager", bench_fwflock(b, n, False, args.repeats))]
        if not args.no_compile:
            rows.append(("fwflock compiled", bench_fwflock(b, n, True, args.repeats)))
        vm = None if args.no_vmas else bench_vmas(b, uavs, args.repeats)
        if vm is not None:
            rows.append((f"VMAS flocking ({uavs} agents)", vm))
        eager = statistics.median(rows[0][1])
        vmed = statistics.median(vm) if vm is not None else None
        for name, ts in rows:
            med = statistics.median(ts)
            rate = [b * uavs / t / 1e6 for t in ts]
            frate = b * n / med / 1e6
            vs_e = f"{eager / med:.2f}x"
            vs_v = f"{vmed / med:.1f}x" if vmed is not None and not name.startswith("VMAS") else "-"
            print(
                f"| {b} | {name} | {med * 1e3:.3f} | {b * uavs / med / 1e6:.3f} [{min(rate):.3f}-{max(rate):.3f}] "
                f"| {frate:.3f} | {vs_e} | {vs_v} |",
                flush=True,
            )
    if not args.no_vmas and vm is None:
        print("\n(VMAS not measured: it is not installed; `pip install vmas` adds it to this table.)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
