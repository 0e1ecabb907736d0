"""Training steps from a real run's checkpoint, with and without flushing subnormal floats to zero.

Usage:
    python benchmarks/denormals.py RUN_DIR [--steps 120] [--repeats 4]

Over a long run, Adam's moments of weights whose gradient stays at zero decay into the subnormal
range (below 1.2e-38), where x86 arithmetic is many times slower. A freshly initialised network (as
in ``train_speed.py``) has none, so only a checkpoint shows the effect. This resumes ``RUN_DIR``'s
checkpoint in memory (nothing is written), counts the subnormal Adam moments, then times training
steps with ``torch.set_flush_denormal(False)``, then with ``(True)``, in the same process (not
alternately: the first step with flushing on turns every subnormal moment into zero for good).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import torch

from fwflock.train.trainer import Trainer

TINY = torch.finfo(torch.float32).tiny


def _subnormal_share(state: dict) -> float:
    n = tot = 0
    for opt in ("actor_opt", "critic_opt"):
        for s in state[opt]["state"].values():
            for k in ("exp_avg", "exp_avg_sq"):
                v = s[k]
                n += int(((v != 0) & (v.abs() < TINY)).sum())
                tot += v.numel()
    return n / max(tot, 1)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run", help="a training run folder with checkpoint.safetensors")
    p.add_argument("--steps", type=int, default=120)
    p.add_argument("--repeats", type=int, default=4)
    args = p.parse_args(argv)
    if args.steps < 1 or args.repeats < 1:
        print("denormals: --steps and --repeats must be >= 1", file=sys.stderr)
        return 2
    trainer = Trainer.resume(args.run, progress=False)  # loading copies bits: subnormals survive it
    torch.set_flush_denormal(False)  # with it on, comparisons read subnormals as zero too
    g = trainer.groups[0]
    batch = trainer.st.train.batch_size
    print(
        f"# {args.run}: episode {trainer.episode}, {g.embedding} x {g.size} run(s), compile={trainer.st.train.compile}"
    )
    print(f"# subnormal Adam moments: {100 * _subnormal_share(g.learner.state_dict()):.1f}%")
    g.begin_episode()
    for _ in range(20):  # warm-up (compilation)
        g.step(0.05, True, batch)
    times: dict[bool, list[float]] = {False: [], True: []}
    for flush in (False, True):
        torch.set_flush_denormal(flush)
        for _ in range(args.repeats):
            g.begin_episode()
            t0 = time.perf_counter()
            for _ in range(args.steps):
                g.step(0.05, True, batch)
            times[flush].append((time.perf_counter() - t0) / args.steps / g.size)
        if not flush:
            print(f"# after the unflushed steps: {100 * _subnormal_share(g.learner.state_dict()):.1f}% subnormal")
    print("\n| flush_denormal | ms per run-step, median [min-max] |")
    print("|---|---|")
    for flush, ts in times.items():
        print(f"| {flush} | {1e3 * statistics.median(ts):.2f} [{1e3 * min(ts):.2f}-{1e3 * max(ts):.2f}] |")
    ratio = statistics.median(times[False]) / statistics.median(times[True])
    print(f"\n# flushing is {ratio:.2f}x faster on this checkpoint")
    return 0


if __name__ == "__main__":
    sys.exit(main())
