"""What a training run's critic and actor do on its own replay memory (the research notes' diagnostics).

For the newest K transitions in a run's checkpoint it prints:

- V(s): mean and s.d. over states (a collapsed critic has s.d. ~0: the same value everywhere);
- delta = r * reward_scale + gamma V(s') - V(s): s.d., the share > 0 (Algorithm 1's D'), and the
  s.d. of its critic part gamma V(s') - V(s);
- Act(s): the mean and s.d. over states of each action (an actor that learned only a bias has a
  roll action of near-zero s.d.);
- corr(delta, a - Act(s)) per action: how much the positive-TD set says about which way to move
  the action (near 0: the actor regresses on noise).

Usage::

    fwflock train --embedding semp --preset paper --episodes 1500 --compile --out runs/semp_paper_1500
    python experiments/policy_diagnostics.py runs/semp_paper_1500 --transitions 20000
"""

from __future__ import annotations

import argparse
import sys

import torch

from fwflock.config import ConfigError
from fwflock.train.checkpoint import CheckpointError
from fwflock.train.replay import gather
from fwflock.train.trainer import Trainer


def diagnose(run_dir: str, transitions: int = 20000) -> dict[str, float]:
    """The diagnostics above for the first run of the training folder ``run_dir``."""
    tr = Trainer.resume(run_dir, progress=False)
    g, cfg = tr.groups[0], tr.st.train
    rb = g.replay
    size, pos, cap = int(rb.size[0]), int(rb.pos[0]), rb.capacity
    k = min(transitions, size)
    if k == 0:
        raise ConfigError(f"{run_dir} has an empty replay memory (train it first)")
    idx = (torch.arange(pos - k, pos) % cap)[None]  # the newest k slots of run 0's ring
    b = gather(rb._store, idx, rb._sizes, rb.others)
    actor = g.learner.actor.member(0, g.templates[0])
    critic = g.learner.critic.member(0, g.templates[1])
    with torch.no_grad():
        v = critic(b.s_e[0], b.s_o[0], b.mask[0]).squeeze(-1)
        v2 = critic(b.s2_e[0], b.s2_o[0], b.mask2[0]).squeeze(-1)
        act = actor(b.s_e[0], b.s_o[0], b.mask[0])
    crit = cfg.gamma * v2 - v
    delta = b.reward[0].squeeze(-1) * cfg.reward_scale + crit
    dev = b.action[0] - act
    out = {
        "episode": float(tr.episode),
        "transitions": float(k),
        "V mean": float(v.mean()),
        "V s.d.": float(v.std()),
        "delta s.d.": float(delta.std()),
        "delta > 0 share": float((delta > 0).double().mean()),
        "gamma V(s') - V(s) s.d.": float(crit.std()),
    }
    for i, name in enumerate(("a_r [rad]", "a_v [m/s]")):
        out[f"Act(s) {name} mean"] = float(act[:, i].mean())
        out[f"Act(s) {name} s.d."] = float(act[:, i].std())
        out[f"corr(delta, a - Act(s)) {name}"] = float(torch.corrcoef(torch.stack((delta, dev[:, i])))[0, 1])
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run", help="a training output folder (with config.json and checkpoint.safetensors)")
    ap.add_argument("--transitions", type=int, default=20000, help="newest replay transitions to use")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    try:
        if args.transitions < 2:
            raise ConfigError(f"--transitions must be >= 2 (got {args.transitions})")
        rows = diagnose(args.run, args.transitions)
    except (ConfigError, CheckpointError) as e:
        print(f"policy_diagnostics: error: {e}", file=sys.stderr)
        return 2
    print(f"| {args.run} | value |\n|---|---|")
    for key, val in rows.items():
        print(f"| {key} | {val:.4g} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
