"""Forward + backward time of the actor and critic for each set embedding, batch 64, 9 other followers.

Usage:
    python benchmarks/nets_speed.py [--batch 64] [--others 9] [--population 4] [--repeats 7] [--threads 1]

For each embedding the table gives trainable parameters and the median time [min-max over repeats]
of one forward + backward pass (sum of squared outputs) of the critic, of the actor, and of a
population of P stacked critics (``fwflock.nets.Population``, vmap over ``functional_call``), the
last as time per member so that it compares with the single critic.
"""

from __future__ import annotations

import argparse
import statistics
import sys

import torch

from fwflock.config import NetConfig
from fwflock.nets import EMBEDDINGS, Actor, Critic, Population, parameter_count
from timing import seconds_per_call

PAPER_ORDER = ["semp", "cnnmp", "lstm", "sa"]  # Table II, ours first


def _inputs(lead: tuple[int, ...], batch: int, others: int, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    s_e = torch.randn(*lead, batch, 9, generator=g) * 30
    s_o = torch.randn(*lead, batch, others, 5, generator=g) * 30
    mask = torch.rand(*lead, batch, others, generator=g) < 0.7
    return s_e, s_o, mask


def _fwd_bwd(net, inputs):
    def run():
        net.zero_grad(set_to_none=True)
        net(*inputs).pow(2).sum().backward()

    return run


def _fmt(ts: list[float]) -> str:
    return f"{statistics.median(ts) * 1e3:.3f} [{min(ts) * 1e3:.3f}-{max(ts) * 1e3:.3f}]"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--batch", type=int, default=64, help="samples per pass (N_b = 64 in the paper)")
    p.add_argument("--others", type=int, default=9, help="padded other followers J per sample")
    p.add_argument("--population", type=int, default=4, help="P stacked critics for the population column")
    p.add_argument("--repeats", type=int, default=7, help="timed repeats")
    p.add_argument("--iters", type=int, default=30, help="passes per repeat")
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    args = p.parse_args(argv)
    if min(args.batch, args.others, args.population, args.repeats, args.iters, args.threads) < 1:
        print("nets_speed: every option must be >= 1", file=sys.stderr)
        return 2
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    print(
        f"# forward+backward, batch {args.batch}, {args.others} other followers, {args.threads} thread(s), "
        f"torch {torch.__version__}; ms, median [min-max] of {args.repeats} repeats\n"
    )
    print(
        f"| embedding | embedding params | actor params | critic params | critic ms | actor ms "
        f"| population P={args.population}, ms per critic | population speed-up |"
    )
    print("|---|---|---|---|---|---|---|---|")
    single = _inputs((), args.batch, args.others)
    stacked = _inputs((args.population,), args.batch, args.others)
    for name in sorted(EMBEDDINGS, key=lambda n: (PAPER_ORDER.index(n) if n in PAPER_ORDER else 99, n)):
        cfg = NetConfig(embedding=name)
        actor, critic = Actor(cfg), Critic(cfg)
        pop = Population([Critic(cfg) for _ in range(args.population)])
        t_c = seconds_per_call(_fwd_bwd(critic, single), args.iters, args.repeats, warmup=3)
        t_a = seconds_per_call(_fwd_bwd(actor, single), args.iters, args.repeats, warmup=3)
        t_p = [
            t / args.population for t in seconds_per_call(_fwd_bwd(pop, stacked), args.iters, args.repeats, warmup=3)
        ]
        speedup = statistics.median(t_c) / statistics.median(t_p)
        print(
            f"| {name} | {parameter_count(critic.embedding)} | {parameter_count(actor)} | {parameter_count(critic)} "
            f"| {_fmt(t_c)} | {_fmt(t_a)} | {_fmt(t_p)} | {speedup:.2f}x |",
            flush=True,
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
