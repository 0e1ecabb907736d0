"""PS-CACER training speed: full training steps (act, env step, store, one update of batch 64) per second.

Usage:
    python benchmarks/train_speed.py [--embeddings semp cnnmp lstm sa] [--populations 1 4] [--steps 150]
                                     [--ablation] [--fast] [--breakdown] [--concurrent K]

For each embedding and population size P it measures, in this run and side by side:

- ``eager``: the straightforward form: eager PyTorch for the environment and the losses, and
  ``torch.optim.Adam(foreach=False)`` (the per-parameter loop) in place of the masked
  ``StackedAdam``. For timing only: it steps a run's actor even on a minibatch without delta > 0;
- ``engine``: what ``fwflock train --compile`` runs: the fused engine
  (:class:`~fwflock.train.fused.FusedLearner`: minibatch gather, forward, backward, positive-TD
  mask and both Adam steps in one compiled graph over flat parameters), and acting, the
  environment step, the replay write and the episode sums as one more compiled graph, both
  compiled with ``fwflock.compiling``'s guard filter.

``--ablation`` adds two rows: ``engine, unfused step``, the engine with acting, the environment
step and the replay write compiled as separate calls (as before they were fused into one), and
``engine, all guards``, the engine with every Dynamo guard kept. ``--fast`` adds ``engine, fast
schedule``: the engine on the ``fast`` and ``scaled_fast`` presets' schedule, one update of batch
256 every 4 steps (a quarter of the updates, each on 4 times the samples).
The variants are timed in turn within each repeat, so that a change in the machine's load affects
them alike. ``--breakdown`` times each part of the engine's step at P = 1: the update, the
fused acting-and-environment call and the minibatch indices.

A step is one decision step of every run plus one update of every run, so updates/s per run is
also steps/s (on the fast schedule, an update every 4 steps, the columns count steps: its
projection is the time of a run of 1.8 M steps, with 450,000 updates). The projection multiplies
the time per run-update by the paper's 1.8 M updates; the last lines project 4 embeddings x 3
seeds from the fastest engine row of each embedding, on one core and split over the machine's
cores (independent processes, as ``fwflock reproduce --workers`` runs them; that assumes the
processes do not slow each other down, which ``--concurrent`` checks).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import multiprocessing
import os
import statistics
import sys
import time

import torch

from fwflock import compiling
from fwflock.config import NetConfig, RewardConfig, ScenarioConfig, SimConfig
from fwflock.train.cacer import Learner
from fwflock.train.trainer import PRESETS, Group, Settings

PAPER_UPDATES = 30000 * 60


VARIANTS = {
    "eager": "eager PyTorch, per-parameter Adam",
    "engine": "what `fwflock train --compile` runs",
    "engine, all guards": "the engine with every Dynamo guard (no fwflock.compiling filter)",
    "engine, unfused step": "the engine with acting, the environment step and the replay write as separate calls",
    "engine, fast schedule": "the engine with one update of batch 256 every 4 steps (presets fast, scaled_fast)",
}
# (batch size, update every k steps) of each variant: the paper's, except where listed.
PAPER_SCHEDULE = (PRESETS["paper"].train.batch_size, PRESETS["paper"].train.update_every)
SCHEDULES = {"engine, fast schedule": (256, 4)}  # a minibatch of 256 every 4 steps: the same samples per step


def _group(embedding: str, runs: int, variant: str) -> Group:
    engine = variant != "eager"
    cfg = dataclasses.replace(PRESETS["paper"].train, compile=engine)
    st = Settings(
        [embedding], list(range(runs)), "paper", cfg, SimConfig(), ScenarioConfig(), RewardConfig(), NetConfig()
    )
    compiling.FILTER_GUARDS = variant != "engine, all guards"
    try:
        g = Group(embedding, list(range(runs)), st)
    finally:
        compiling.FILTER_GUARDS = True
    if not engine:
        g.learner = _naive(g.learner)
    if variant == "engine, unfused step":
        g._fused_step = None  # Group.step falls back to its separately compiled parts
    return g


class _NaiveLearner(Learner):
    """The baseline's optimizer: one ``torch.optim.Adam(foreach=False)`` per network, every step."""

    def _step_optimizers(self, actor_active: torch.Tensor) -> None:
        self.actor_opt.step()
        self.critic_opt.step()


def _naive(learner: Learner) -> Learner:
    cfg = PRESETS["paper"].train
    learner.__class__ = _NaiveLearner
    learner.actor_opt = torch.optim.Adam(learner.actor.parameters(), lr=cfg.lr_actor, foreach=False)
    learner.critic_opt = torch.optim.Adam(learner.critic.parameters(), lr=cfg.lr_critic, foreach=False)
    return learner


def _steps(g: Group, steps: int, schedule: tuple[int, int] = PAPER_SCHEDULE) -> None:
    """``steps`` decision steps in episodes of 60, as the trainer runs them, updating on ``schedule``."""
    batch, every = schedule
    for k in range(steps):
        if k % 60 == 0:
            g.begin_episode()
        g.step(0.1, k % every == 0, batch)


def _warm_up(g: Group, schedule: tuple[int, int] = PAPER_SCHEDULE) -> None:
    """Fill the replay past learning_starts, then run every path of a step once (compiling it)."""
    while int(g.replay.size.min()) < schedule[0] + 8:
        _steps(g, 60, schedule)
    _steps(g, 65, schedule)


def measure_many(
    embedding: str, runs: int, variants: list[str], steps: int, repeats: int
) -> dict[str, tuple[list[float], float]]:
    """Per variant: seconds per step of each repeat, and the warm-up time (compilation included).

    The variants' groups are built and warmed up first, then timed in turn within each repeat, so
    that a change in the machine's load affects them alike.
    """
    groups, warm = {}, {}
    for v in variants:
        t0 = time.perf_counter()
        groups[v] = _group(embedding, runs, v)
        _warm_up(groups[v], SCHEDULES.get(v, PAPER_SCHEDULE))
        warm[v] = time.perf_counter() - t0
    out: dict[str, list[float]] = {v: [] for v in variants}
    for _ in range(repeats):
        for v, g in groups.items():
            t = time.perf_counter()
            _steps(g, steps, SCHEDULES.get(v, PAPER_SCHEDULE))
            out[v].append((time.perf_counter() - t) / steps)
    return {v: (out[v], warm[v]) for v in variants}


def measure(embedding: str, runs: int, engine: bool, steps: int, repeats: int) -> tuple[list[float], float]:
    """Seconds per step for each repeat, and the warm-up time (compilation included)."""
    v = "engine" if engine else "eager"
    return measure_many(embedding, runs, [v], steps, repeats)[v]


def breakdown(embedding: str, steps: int, repeats: int) -> dict[str, float]:
    """Median ms per step spent in each part of the engine's step at P = 1 (the rest is bookkeeping)."""
    g = _group(embedding, 1, "engine")
    parts = {
        "update (gather, losses, backward, both Adams)": (g.learner, "update_from"),
        "acting, environment step (eqs. 1, 4-8), replay write, episode sums": (g, "_act_and_store"),
        "minibatch indices": (g.replay, "sample_indices"),
    }
    spent = dict.fromkeys(parts, 0.0)

    def timed(name: str, fn):
        def call(*args, **kw):
            t0 = time.perf_counter()
            out = fn(*args, **kw)
            spent[name] += time.perf_counter() - t0
            return out

        return call

    _warm_up(g)
    for name, (obj, attr) in parts.items():
        setattr(obj, attr, timed(name, getattr(obj, attr)))
    per: dict[str, list[float]] = {k: [] for k in [*parts, "total"]}
    for _ in range(repeats):
        for k in spent:
            spent[k] = 0.0
        t0 = time.perf_counter()
        _steps(g, steps)
        per["total"].append((time.perf_counter() - t0) / steps * 1e3)
        for k, v in spent.items():
            per[k].append(v / steps * 1e3)
    out = {k: statistics.median(v) for k, v in per.items()}
    out["the rest (exploration noise, loss sums, calls)"] = out["total"] - sum(out[k] for k in parts)
    return out


def _measure_in_process(emb: str, runs: int, engine: bool, steps: int, repeats: int, threads: int) -> list[float]:
    torch.set_num_threads(threads)
    return measure(emb, runs, engine, steps, repeats)[0]


def gemm_peak(repeats: int = 2000) -> float:
    """fp32 GFLOP/s of a (64x128)(128x256) matmul, the size of SEMP's first trunk layer."""
    a, w = torch.randn(64, 128), torch.randn(128, 256)
    for _ in range(50):
        a @ w
    t0 = time.perf_counter()
    for _ in range(repeats):
        a @ w
    return 2 * 64 * 128 * 256 * repeats / (time.perf_counter() - t0) / 1e9


def update_flops(embedding: str) -> float:
    """FLOPs of one update of batch 64 as the engine computes it (counted by torch's FlopCounterMode)."""
    from torch.utils.flop_counter import FlopCounterMode

    from fwflock.nets import Actor, Critic
    from fwflock.train.fused import FusedLearner
    from fwflock.train.replay import Batch

    net = NetConfig(embedding=embedding)
    learner = FusedLearner([Actor(net)], [Critic(net)], 1e-3, 1e-4, 0.95, compile=False)
    g = torch.Generator().manual_seed(0)
    j = ScenarioConfig().max_followers - 1
    batch = Batch(
        s_e=torch.randn(1, 64, 9, generator=g),
        s_o=torch.randn(1, 64, j, 5, generator=g),
        mask=torch.rand(1, 64, j, generator=g) < 0.7,
        action=torch.zeros(1, 64, 2),
        reward=torch.randn(1, 64, generator=g),
        s2_e=torch.randn(1, 64, 9, generator=g),
        s2_o=torch.randn(1, 64, j, 5, generator=g),
        mask2=torch.rand(1, 64, j, generator=g) < 0.7,
    )
    with FlopCounterMode(display=False) as counter:
        learner.update(batch)
    return float(counter.get_total_flops())


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--embeddings", nargs="+", default=["semp", "cnnmp", "lstm", "sa"])
    p.add_argument("--populations", type=int, nargs="+", default=[1, 4], help="runs per population P")
    p.add_argument("--steps", type=int, default=60, help="timed steps per repeat (one episode = 60)")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument(
        "--ablation",
        action="store_true",
        help="also time the engine with all of Dynamo's guards (no fwflock.compiling filter)",
    )
    p.add_argument(
        "--fast", action="store_true", help="also time the engine on the fast presets' schedule (256 every 4 steps)"
    )
    p.add_argument(
        "--breakdown", action="store_true", help="also time each part of the engine's step at P = 1, per embedding"
    )
    p.add_argument(
        "--concurrent",
        type=int,
        default=0,
        metavar="K",
        help="also time the first embedding's engine at P = 1 in K processes at once against one alone",
    )
    args = p.parse_args(argv)
    if min(args.populations) < 1 or args.steps < 1 or args.repeats < 1 or args.threads < 1 or args.concurrent < 0:
        print(
            "train_speed: --populations, --steps, --repeats, --threads must be >= 1, --concurrent >= 0", file=sys.stderr
        )
        return 2
    torch.set_num_threads(args.threads)
    print(
        f"# PS-CACER step = act + env step + store + update (batch 64), n = 3..10 followers, {args.threads} thread(s)"
    )
    print(f"# torch {torch.__version__}; ms per step, median [min-max] of {args.repeats} x {args.steps} steps")
    peak = gemm_peak()
    print(f"# fp32 GEMM here: {peak:.0f} GFLOP/s ((64x128)(128x256), {args.threads} thread(s))")
    for emb in args.embeddings:
        f = update_flops(emb)
        floor = f / (peak * 1e9)
        print(
            f"# {emb}: {f / 1e6:.0f} MFLOP per update; at that rate the arithmetic alone takes {floor * 1e3:.2f} ms,"
            f" {PAPER_UPDATES * floor / 3600:.2f} h per paper run"
        )
    variants = ["eager", "engine"] + (["engine, unfused step", "engine, all guards"] if args.ablation else [])
    variants += ["engine, fast schedule"] if args.fast else []
    print("\n".join(f"# {v}: {VARIANTS[v]}" for v in variants) + "\n")
    cols = ["embedding", "P", "engine", "ms/step", "ms per run-update", "updates/s per run", "vs eager"]
    cols += ["paper run (1.8 M)", "warm-up s"]
    print("| " + " | ".join(cols) + " |")
    print("|---|---|---|---|---|---|---|---|---|")
    best: dict[str, float] = {}
    for emb in args.embeddings:
        for runs in args.populations:
            res = measure_many(emb, runs, variants, args.steps, args.repeats)
            base = statistics.median(res["eager"][0]) / runs
            for v, (ts, warm) in res.items():
                med = statistics.median(ts)
                per_run = med / runs
                if v == "engine":
                    best[emb] = min(best.get(emb, math.inf), per_run)
                hours = PAPER_UPDATES * per_run / 3600
                print(
                    f"| {emb} | {runs} | {v} | {med * 1e3:.2f} "
                    f"[{min(ts) * 1e3:.2f}-{max(ts) * 1e3:.2f}] | {per_run * 1e3:.2f} | {1 / per_run:.0f} "
                    f"| {base / per_run:.2f}x | {hours:.2f} h | {warm:.0f} |",
                    flush=True,
                )
    if args.breakdown:
        for emb in args.embeddings:
            parts = breakdown(emb, args.steps, args.repeats)
            total = parts.pop("total")
            print(f"\n# {emb} engine, P = 1: {total:.2f} ms per step, median of {args.repeats} x {args.steps} steps")
            print("| part | ms/step | share |\n|---|---|---|")
            for k, v in parts.items():
                print(f"| {k} | {v:.2f} | {100 * v / total:.0f}% |")
    if args.concurrent > 1:
        emb = args.embeddings[0]
        alone = statistics.median(measure(emb, 1, True, args.steps, args.repeats)[0])
        with multiprocessing.get_context("spawn").Pool(args.concurrent) as pool:
            jobs = [(emb, 1, True, args.steps, args.repeats, args.threads)] * args.concurrent
            each = [statistics.median(ts) for ts in pool.starmap(_measure_in_process, jobs)]
        shown = ", ".join(f"{t * 1e3:.2f}" for t in each)
        print(f"\n# {emb} engine, P = 1: alone {alone * 1e3:.2f} ms/step; {args.concurrent} processes at once: {shown}")
        print(f"# slowdown from sharing the machine: {statistics.mean(each) / alone:.2f}x")
    if best:
        one_core = sum(3 * PAPER_UPDATES * t for t in best.values()) / 3600
        cores = os.cpu_count() or 1
        names = ", ".join(f"{e} {t * 1e3:.2f} ms" for e, t in best.items())
        print(f"\n# {len(best)} embeddings x 3 seeds, fastest engine row each ({names}):")
        print(f"# {one_core:.1f} h on one core; {one_core / cores:.1f} h over {cores} cores as independent processes")
    return 0


if __name__ == "__main__":
    sys.exit(main())
