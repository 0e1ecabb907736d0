"""The shield's decision time, as the companion calls it: every flown follower's view in one batch.

Each of ``--followers`` followers decides from its own view (itself and the others, ``[B, 1+J]``),
and the shield runs once for the batch (:class:`fwflock.safety.shield.Shield`, the default config).
Two squads: one spread out (nothing to override: the shield only checks the policy's action) and
one in a close column (the shield overrides at least one follower and scores its candidates).

Side by side in one run, it times the shield as it is (its own candidates and the others rolled out
in one batch) and the same shield with the two roll-outs made one after the other, as before, and
checks that both give the same actions. Each cell: the median over ``--repeats`` blocks of
``--calls`` calls, with the spread (min-max) over the blocks.

Usage::

    python benchmarks/shield_speed.py --followers 5 --repeats 7 --calls 20
"""

from __future__ import annotations

import argparse
import statistics

import torch

from fwflock.config import ShieldConfig, SimConfig
from fwflock.mdp.observation import Observation, observe
from fwflock.safety.shield import Shield
from timing import seconds_per_call


def views(n: int, spacing: float) -> Observation:
    """``n`` followers behind the leader in a column ``spacing`` metres apart, each deciding from its own
    view (batch row k: follower k first, then the others), as the companion builds them."""
    g = torch.Generator().manual_seed(0)
    lead = torch.tensor([0.0, 0.0, 0.0, 0.0, 15.0, 0.0])
    column = torch.zeros(n, 6)
    column[:, 0] = -40.0 - spacing * torch.arange(n)
    column[:, 1] = torch.randn(n, generator=g) * 2.0
    column[:, 2] = torch.randn(n, generator=g) * 0.2
    column[:, 4] = 15.0 + torch.randn(n, generator=g)
    rows = torch.stack([torch.cat([column[k : k + 1], column[torch.arange(n) != k]]) for k in range(n)])
    active = torch.ones(n, n, dtype=torch.bool)
    obs = observe(lead.expand(n, 6), torch.tensor([0.0, 15.0]).expand(n, 2), rows, active)
    ego = torch.zeros_like(active)
    ego[:, 0] = True
    return Observation(obs.s_e, obs.s_o, obs.s_o_mask, ego)


def one_after_the_other(shield: Shield) -> Shield:
    """``shield`` with its roll-outs made one by one (the computation before they were batched)."""
    shield._roll_out_together = lambda *flights: [shield._roll_out(s.contiguous(), sp) for s, sp in flights]
    return shield


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--followers", type=int, default=5)
    p.add_argument("--repeats", type=int, default=7)
    p.add_argument("--calls", type=int, default=20)
    args = p.parse_args()
    torch.set_num_threads(1)  # as the companion and the station run
    sim, cfg = SimConfig(), ShieldConfig()
    shields = {"batched": Shield(sim, cfg), "one after the other": one_after_the_other(Shield(sim, cfg))}
    print(f"# The shield's decision for {args.followers} followers' views, one batch (torch {torch.__version__}, "
          f"1 thread)\n")  # fmt: skip
    print("| squad | overridden | batched [ms] | one after the other [ms] | ratio | same actions |")
    print("|---|---|---|---|---|---|")
    for name, spacing in (("spread out, 60 m apart", 60.0), ("close column, 8 m apart", 8.0)):
        obs = views(args.followers, spacing)
        actions = torch.zeros(args.followers, args.followers, 2)
        age = torch.zeros(args.followers, args.followers, args.followers - 1)
        ms: dict[str, list[float]] = {k: [] for k in shields}
        with torch.inference_mode():
            out = {k: s(obs, actions, age) for k, s in shields.items()}
            for _ in range(args.repeats):  # the two interleaved, block by block, so that both see the same load
                for k, s in shields.items():
                    call = lambda s=s, o=obs, a=actions, g=age: s(o, a, g)  # noqa: E731
                    ms[k] += [1000 * x for x in seconds_per_call(call, args.calls, 1, 2)]
        (a1, i1), (a2, i2) = out.values()
        same = bool(torch.equal(a1, a2) and torch.equal(i1, i2))
        cell = {k: f"{statistics.median(v):.1f} ({min(v):.1f}-{max(v):.1f})" for k, v in ms.items()}
        ratio = statistics.median(ms["one after the other"]) / statistics.median(ms["batched"])
        print(f"| {name} | {int(i1[:, 0].sum())} of {args.followers} | {cell['batched']} | "
              f"{cell['one after the other']} | {ratio:.2f} | {'yes' if same else 'NO'} |")  # fmt: skip


if __name__ == "__main__":
    main()
