"""Learning curves on held-out flocks: every snapshot of some training runs, behind each leader.

Training logs G_Avg on the training leader only. This flies every kept actor snapshot of each run
(``TrainConfig.snapshot_every``: ``RUN/snapshots/actor_ep<E>.safetensors``) and the rule controller on
the same held-out flocks, behind the paper's random leader and the leader suite, and writes

- ``curves.csv``: one row per (label, run, episode, leader, n) with every metric of ``fwflock evaluate``;
- ``summary.md``: per label and snapshot episode, the mean over its runs (± s.d. over runs) of the
  reward under the random leader, the worst reward over the suite's paths relative to the rule
  controller's, and the collision rates; plus the rule controller's row;
- ``curves.png``: reward against episodes, one panel per leader, with the rule controller's level.

Usage::

    python experiments/learning_curves.py --run coming=RUN/semp__seed1 --run coming=RUN/semp__seed2 \\
        --run flown=RUN2/semp__seed1 --followers 6 --episodes 30 --out experiments/results/preview

With ``--reuse``, the rows of an earlier ``OUT/curves.csv`` flown on the same flocks are kept, so a
run that trained on is brought up to date by flying its new snapshots only.
"""

from __future__ import annotations

import argparse
import csv
import math
import re
import statistics
import sys
from collections import defaultdict
from pathlib import Path

import torch
from tqdm import tqdm

from fwflock.config import ConfigError, RewardConfig, ScenarioConfig, SimConfig
from fwflock.eval.evaluate import METRICS, as_controller, evaluate_table
from fwflock.eval.policy import load_policy
from fwflock.eval.rule import rule_controller
from fwflock.sim.leaders import LEADER_SUITE, LEADERS

SNAPSHOT = re.compile(r"actor_ep(\d+)\.safetensors$")


def snapshots(run: Path, every: int = 1) -> list[tuple[int, Path]]:
    """``[(episode, file)]`` of a run's kept actors, every ``every``-th one (and always the last)."""
    found = sorted(
        (int(m.group(1)), p) for p in (run / "snapshots").glob("*.safetensors") if (m := SNAPSHOT.search(p.name))
    )
    if not found:
        raise ConfigError(f"--run {run} has no snapshots/actor_ep*.safetensors (train with --set snapshot_every=K)")
    keep = found[::every]
    return keep if keep[-1] == found[-1] else [*keep, found[-1]]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "--run", action="append", required=True, metavar="LABEL=RUN_DIR", help="a run folder with snapshots"
    )
    ap.add_argument("--leader", nargs="+", default=["suite"], help="leaders ('suite' = the leader suite)")
    ap.add_argument("--followers", type=int, nargs="+", default=[6], help="squad sizes n")
    ap.add_argument("--episodes", type=int, default=30, help="held-out flocks per (leader, n)")
    ap.add_argument("--steps", type=int, default=180, help="steps per flock")
    ap.add_argument("--seed", type=int, default=20000, help="seed of the held-out flocks")
    ap.add_argument("--every", type=int, default=1, help="evaluate every k-th snapshot")
    ap.add_argument("--wind", type=float, default=0.0, help="the held-out flocks' wind, up to [m/s] (wind_max)")
    ap.add_argument("--gusts", type=float, default=0.0, help="their gusts, s.d. [m/s] (gust_sigma)")
    ap.add_argument("--out", required=True, help="output folder")
    ap.add_argument(
        "--reuse", action="store_true",
        help="keep the rows of OUT/curves.csv flown on the same flocks (seed, episodes, steps, leaders, n) "
        "and fly only the snapshots they lack",
    )  # fmt: skip
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    try:
        leaders: list[str] = []
        for name in args.leader:
            for n in LEADER_SUITE if name == "suite" else (name,):
                LEADERS.lookup(n, "--leader")
                leaders.append(n)
        runs = []
        for item in args.run:
            label, sep, path = item.partition("=")
            if not sep:
                raise ConfigError(f"--run expects LABEL=RUN_DIR (got {item!r})")
            runs.append((label, Path(path).expanduser(), snapshots(Path(path).expanduser(), args.every)))
        scenario = ScenarioConfig(wind_max=args.wind, gust_sigma=args.gusts)
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
    except (ConfigError, OSError) as e:
        print(f"learning_curves: error: {e}", file=sys.stderr)
        return 2
    ev = (args.followers, args.episodes, args.steps, args.seed)
    cells = {(ld, n) for ld in leaders for n in args.followers}
    kept = _reusable(out / "curves.csv", args, cells) if args.reuse else {}
    rows: list[dict] = []

    def fly(label: str, run: str, ep: int, make) -> None:
        if (label, run, ep) in kept:
            rows.extend(kept[(label, run, ep)])
            return
        air = {"wind": args.wind, "gusts": args.gusts}
        rows.extend({"label": label, "run": run, "episode": ep, "seed": args.seed, **air, **r} for r in make())

    rule = rule_controller()
    fly(
        "rule",
        "rule",
        0,
        lambda: evaluate_table(rule, *ev, SimConfig(), RewardConfig(), tuple(leaders), scenario=scenario),
    )
    jobs = [(label, str(run), ep, path) for label, run, snaps in runs for ep, path in snaps]
    todo = [j for j in jobs if j[:3] not in kept]
    if args.reuse:
        print(f"reusing {len(jobs) - len(todo)} of {len(jobs)} snapshots from {out / 'curves.csv'}")
    for label, run, ep, path in tqdm(jobs, desc="snapshots", unit="snap"):

        def make(path=path):
            pol = load_policy(path)
            return evaluate_table(as_controller(pol.actor), *ev, pol.sim, pol.reward, tuple(leaders), scenario=scenario)

        fly(label, run, ep, make)
    keys = ["label", "run", "episode", "seed", "wind", "gusts", "leader", "followers", "episodes", "steps"]
    keys += [f"{m}_{s}" for m in METRICS for s in ("mean", "var")]
    with open(out / "curves.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)
    (out / "summary.md").write_text(summary(rows, leaders, args))
    plot(rows, leaders, out / "curves.png")
    print((out / "summary.md").read_text())
    print(f"curves: {out / 'curves.csv'}\nfigure: {out / 'curves.png'}")
    return 0


def _reusable(path: Path, args: argparse.Namespace, cells: set) -> dict:
    """``{(label, run, episode): rows}`` of an earlier ``curves.csv`` flown on the flocks asked for
    now, for the snapshots that have a row for every (leader, n); rows without a seed are not reused."""
    if not path.exists():
        return {}
    found: dict = defaultdict(list)
    with open(path, newline="") as fh:
        for r in csv.DictReader(fh):
            if r.get("seed") != str(args.seed) or int(r["episodes"]) != args.episodes or int(r["steps"]) != args.steps:
                continue
            if float(r.get("wind") or 0) != args.wind or float(r.get("gusts") or 0) != args.gusts:
                continue  # rows written before the wind existed flew calm air
            r = {k: (v if k in ("label", "run", "leader") else _number(v)) for k, v in r.items()}
            if (r["leader"], r["followers"]) in cells:
                found[(r["label"], r["run"], r["episode"])].append(r)
    return {k: v for k, v in found.items() if {(r["leader"], r["followers"]) for r in v} == cells}


def _number(v: str) -> int | float:
    f = float(v)
    return int(f) if f.is_integer() and "." not in v and "e" not in v else f


def _per_snapshot(rows: list[dict]) -> dict:
    """{(label, episode): {run: {(leader, n): row}}}."""
    out: dict = defaultdict(lambda: defaultdict(dict))
    for r in rows:
        out[(r["label"], r["episode"])][r["run"]][(r["leader"], r["followers"])] = r
    return out


def _ms(xs: list[float], d: int) -> str:
    if len(xs) == 1:
        return f"{xs[0]:.{d}f}"
    return f"{statistics.mean(xs):.{d}f} ± {statistics.stdev(xs):.{d}f}"


def summary(rows: list[dict], leaders: list[str], args: argparse.Namespace) -> str:
    """The markdown table described in the module docstring."""
    snaps = _per_snapshot(rows)
    rule = next(iter(snaps[("rule", 0)].values()))
    paths = [ld for ld in leaders if ld != "random"]
    lines = [
        f"Held-out flocks: {args.episodes} per (leader, n), n = {' '.join(map(str, args.followers))}, "
        f"{args.steps} steps, seed {args.seed}"
        + (f", wind up to {args.wind:g} m/s, gusts {args.gusts:g} m/s" if args.wind or args.gusts else "")
        + ". Cells: mean over the label's runs (± s.d. over runs).",
        "",
        "- *random*: reward per follower-step (eq. 9) behind the paper's random leader, mean over n;",
        "- *paths, worst vs rule*: over the suite's paths and n, the smallest (policy − rule controller) reward;",
        "  positive means the policy beats the rule controller behind every path;",
        "- *paths, reward*: mean reward over the paths and n; collision rates are means over every leader and n.",
        "",
        "| label | episodes | runs | random | paths, reward | paths, worst vs rule | collision rate [%] "
        "| mean rho [m] |",
        "|---|---|---|---|---|---|---|---|",
    ]

    def cells(per_run: dict) -> list[list[float]]:
        cols: list[list[float]] = [[], [], [], [], []]
        for res in per_run.values():
            rnd = [r["reward_mean"] for (ld, _), r in res.items() if ld == "random"]
            pth = [r["reward_mean"] for (ld, _), r in res.items() if ld in paths]
            gap = [r["reward_mean"] - rule[k]["reward_mean"] for k, r in res.items() if k[0] in paths]
            cols[0].append(statistics.mean(rnd) if rnd else math.nan)
            cols[1].append(statistics.mean(pth) if pth else math.nan)
            cols[2].append(min(gap) if gap else math.nan)
            cols[3].append(statistics.mean(r["collision_rate_mean"] for r in res.values()))
            cols[4].append(statistics.mean(r["mean_rho_mean"] for r in res.values()))
        return cols

    for (label, ep), per_run in sorted(snaps.items(), key=lambda kv: (kv[0][0] == "rule", kv[0][0], kv[0][1])):
        c = cells(per_run)
        lines.append(
            f"| {label} | {ep if label != 'rule' else '-'} | {len(per_run)} | {_ms(c[0], 2)} | {_ms(c[1], 2)} "
            f"| {_ms(c[2], 2)} | {_ms(c[3], 4)} | {_ms(c[4], 1)} |"
        )
    return "\n".join(lines) + "\n"


def plot(rows: list[dict], leaders: list[str], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = min(4, len(leaders))
    nrows = math.ceil(len(leaders) / cols)
    fig, axes = plt.subplots(nrows, cols, figsize=(4 * cols, 3 * nrows), squeeze=False)
    for ax, ld in zip(axes.flat, leaders):
        sel = [r for r in rows if r["leader"] == ld]
        rule = statistics.mean(r["reward_mean"] for r in sel if r["label"] == "rule")
        ax.axhline(rule, color="k", ls="--", lw=1, label="rule controller")
        for label in sorted({r["label"] for r in sel} - {"rule"}):
            by_ep: dict = defaultdict(list)
            for r in sel:
                if r["label"] == label:
                    by_ep[r["episode"]].append(r["reward_mean"])
            eps = sorted(by_ep)
            ax.plot(eps, [statistics.mean(by_ep[e]) for e in eps], marker=".", label=label)
        ax.set_title(ld)
        ax.set_xlabel("training episodes")
        ax.set_ylabel("reward per follower-step")
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(leaders) :]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
