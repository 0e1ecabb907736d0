"""``fwflock robustness``: policies and the rule controller over squad sizes, link delays and losses,
leaders, with and without the shield, on the same flocks; tables, heatmaps and a JSON file.

Each cell is :func:`~fwflock.eval.evaluate.evaluate_policy` on ``episodes`` flocks of ``steps``
steps (the seed is shared, so every policy, link setting and shield setting meets the same flocks,
leaders and packet losses). Cells run on a local process pool or on Ray, with a progress bar.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

from fwflock.config import ConfigError, LinkConfig, ShieldConfig


def _cell(spec: dict[str, Any]) -> dict[str, Any]:
    import torch

    from fwflock.config import RewardConfig, SimConfig
    from fwflock.eval.evaluate import as_controller, evaluate_policy, summarize
    from fwflock.eval.policy import load_policy
    from fwflock.eval.rule import rule_controller

    torch.set_num_threads(1)
    if spec["policy"] == "rule":
        ctrl, sim, reward = rule_controller(SimConfig(), RewardConfig()), SimConfig(), RewardConfig()
    else:
        pol = load_policy(spec["policy"])
        ctrl, sim, reward = as_controller(pol.actor), pol.sim, pol.reward
    links = LinkConfig(delay=spec["delay"], loss=spec["loss"], intent=spec["intent"], commands=spec["commands"])
    shield = ShieldConfig(**spec["shield"]) if spec["shield"] else None
    res = evaluate_policy(
        ctrl, spec["followers"], episodes=spec["episodes"], steps=spec["steps"], seed=spec["seed"], sim=sim,
        reward=reward, leader=spec["leader"], shield=shield, links=links,
    )  # fmt: skip
    keys = ("policy", "leader", "followers", "delay", "loss")
    return {**{k: spec[k] for k in keys}, "shielded": shield is not None, **summarize(res)}


def _run(specs: list[dict[str, Any]], workers: int, ray_address: str | None, progress: bool) -> list[dict]:
    from tqdm import tqdm

    bar = tqdm(total=len(specs), desc="robustness", unit="cell", disable=not progress)
    out: list[dict | None] = [None] * len(specs)  # in the order of the specs
    if ray_address is not None:
        try:
            import ray
        except ImportError as e:
            raise ConfigError("--ray needs Ray: pip install 'fwflock[ray]'") from e
        from fwflock.checks import ray_reachable

        ray_reachable(ray_address)
        ray.init(address=None if ray_address == "local" else ray_address, ignore_reinit_error=True,
                 include_dashboard=False)  # fmt: skip
        remote = ray.remote(num_cpus=1)(_cell)
        index = {remote.remote(s): k for k, s in enumerate(specs)}
        pending = list(index)
        while pending:
            done, pending = ray.wait(pending)
            for ref in done:
                out[index[ref]] = ray.get(ref)
            bar.update(len(done))
    elif workers == 1:
        for k, s in enumerate(specs):
            out[k] = _cell(s)
            bar.update()
    else:
        import multiprocessing as mp

        with ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn")) as pool:
            index = {pool.submit(_cell, s): k for k, s in enumerate(specs)}
            for f in as_completed(index):
                out[index[f]] = f.result()
                bar.update()
    bar.close()
    return out


def _table(rows: list[dict], metric: str, digits: int) -> str:
    """Rows (policy, shield, leader, n), columns (delay, loss)."""
    links = sorted({(r["delay"], r["loss"]) for r in rows})
    head = "| policy | shield | leader | n | " + " | ".join(f"delay {d}, loss {loss:g}" for d, loss in links) + " |"
    lines = [head, "|---|---|---|---|" + "---|" * len(links)]
    groups: dict[tuple, dict] = {}
    for r in rows:
        groups.setdefault((r["policy"], r["shielded"], r["leader"], r["followers"]), {})[(r["delay"], r["loss"])] = r
    for (pol, sh, leader, n), cells in groups.items():
        vals = [f"{cells[k][f'{metric}_mean']:.{digits}f}" if k in cells else "-" for k in links]
        lines.append(f"| {pol} | {'on' if sh else 'off'} | {leader} | {n} | " + " | ".join(vals) + " |")
    return "\n".join(lines)


def _heatmaps(rows: list[dict], path: Path) -> None:
    """Collision rate per (n, delay x loss), one panel per (policy, shield), the leaders pooled."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    panels = sorted({(r["policy"], r["shielded"]) for r in rows})
    ns = sorted({r["followers"] for r in rows})
    links = sorted({(r["delay"], r["loss"]) for r in rows})
    fig, axes = plt.subplots(
        1, len(panels), figsize=(3.2 * len(panels) + 1, 3.2), squeeze=False, constrained_layout=True
    )
    vmax = max([r["collision_rate_mean"] for r in rows] + [1e-3])
    for ax, (pol, sh) in zip(axes[0], panels):
        grid = np.full((len(ns), len(links)), np.nan)
        for i, n in enumerate(ns):
            for j, lk in enumerate(links):
                here = (pol, sh, n, *lk)
                xs = [r["collision_rate_mean"] for r in rows if (r["policy"], r["shielded"], r["followers"],
                      r["delay"], r["loss"]) == here]  # fmt: skip
                grid[i, j] = np.mean(xs) if xs else np.nan
        im = ax.imshow(grid, cmap="magma_r", vmin=0, vmax=vmax, aspect="auto", origin="lower")
        ax.set_xticks(range(len(links)), [f"{d} s\n{loss:.0%}" for d, loss in links], fontsize=7)
        ax.set_yticks(range(len(ns)), [str(n) for n in ns])
        ax.set_xlabel("link delay / loss")
        ax.set_ylabel("followers n")
        ax.set_title(f"{pol}, shield {'on' if sh else 'off'}", fontsize=9)
        for i, j in itertools.product(range(len(ns)), range(len(links))):
            if math.isfinite(grid[i, j]):
                ax.text(j, i, f"{grid[i, j]:.3f}", ha="center", va="center", fontsize=6,
                        color="white" if grid[i, j] > vmax / 2 else "black")  # fmt: skip
    fig.colorbar(im, ax=axes[0].tolist(), label="collision rate [%]")
    fig.savefig(path, dpi=120)
    plt.close(fig)


def robustness(
    out: str | Path,
    policies: list[str],
    followers: list[int],
    delays: list[int],
    losses: list[float],
    leaders: tuple[str, ...],
    *,
    episodes: int = 50,
    steps: int = 180,
    seed: int = 60000,
    shield: ShieldConfig | None = None,
    workers: int = 2,
    ray_address: str | None = None,
    progress: bool = True,
    intent: bool = True,
    commands: bool = True,
) -> Path:
    """Fly the grid and write ``robustness.md``, ``robustness.json`` and ``collision_heatmap.png``;
    ``intent``: packets carry the followers' chosen setpoints, ``commands``: the station sends the
    leader's commands to the followers (:class:`~fwflock.config.LinkConfig`)."""
    for d, loss in itertools.product(delays, losses):
        LinkConfig(delay=d, loss=loss)  # one line naming the field for a bad value, before any work
    shield = shield or ShieldConfig()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    specs = [
        {
            "policy": p,
            "leader": leader,
            "followers": n,
            "delay": d,
            "loss": loss,
            "episodes": episodes,
            "steps": steps,
            "seed": seed,
            "intent": intent,
            "commands": commands,
            "shield": dataclasses.asdict(shield) if sh else None,
        }
        for p, sh, leader, n, d, loss in itertools.product(policies, (False, True), leaders, followers, delays, losses)
    ]
    rows = _run(specs, workers, ray_address, progress)
    md = [
        f"# Robustness: {episodes} flocks x {steps} steps per cell, seed {seed}; shield margin {shield.margin:g} m, "
        f"horizon {shield.horizon:g} s; dead reckoning on received states"
        + (" and sent intents" if intent else "")
        + ("; the station's commands sent to every follower" if commands else ""),
        "",
    ]
    for title, metric, digits in (
        ("collision rate [%]", "collision_rate", 4),
        ("reward per follower-step, eq. (9)", "reward", 2),
        ("share of follower-steps the shield overrode", "shield_rate", 4),
        ("mean rho [m]", "mean_rho", 1),
    ):
        md += [f"## {title}", "", _table(rows, metric, digits), ""]
    (out / "robustness.md").write_text("\n".join(md))
    doc = {
        "episodes": episodes, "steps": steps, "seed": seed, "intent": intent, "commands": commands,
        "shield": dataclasses.asdict(shield),
        "rows": rows,
    }  # fmt: skip
    (out / "robustness.json").write_text(json.dumps(doc, indent=2))
    _heatmaps(rows, out / "collision_heatmap.png")
    return out / "robustness.md"


__all__ = ["robustness"]
