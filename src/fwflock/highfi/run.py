"""``fwflock highfi``: one JSBSim flight with its figures and summary, or a batch over seeds x winds."""

from __future__ import annotations

import dataclasses
import json
import math
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

import numpy as np

from fwflock.config import HighFiConfig, LinkConfig, ShieldConfig


def run_flight(
    checkpoint: str, out: str | Path, cfg: HighFiConfig, seed: int = 0, onnx: bool = False, shield=None, links=None
) -> dict:
    """Fly once; write the figure, ``trajectory.csv`` and ``summary.json`` into ``out``; return the summary."""
    import torch

    from fwflock.eval.follower import follower_actor
    from fwflock.eval.plots import plot_flight
    from fwflock.eval.squad import flight_summary
    from fwflock.highfi.flight import fly_highfi

    torch.set_num_threads(1)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    actor, sim, reward, name = follower_actor(checkpoint, onnx_path=out / "actor.onnx" if onnx else None)
    hf = fly_highfi(actor, cfg, sim, reward, seed=seed, shield=shield, links=links)
    title = (
        f"JSBSim X8 x {cfg.followers + 1}, {name}; "
        f"wind {cfg.wind_speed:g} m/s from {cfg.wind_from:g} deg, turbulence {cfg.turbulence}"
    )
    plot_flight(hf.flight, out / "highfi.png", reward, title=title)
    hf.flight.write_csv(out / "trajectory.csv")
    summary = {
        "checkpoint": str(checkpoint),
        "followers_run": name,
        "runtime": "onnxruntime" if onnx else "pytorch",
        "seed": seed,
        "highfi": dataclasses.asdict(cfg),
        **flight_summary(hf.flight, reward),
        "altitude_min": float(hf.altitude.min()),
        "altitude_max": float(hf.altitude.max()),
        "wall_s": hf.wall_s,
        "real_time_factor": hf.real_time_factor,
        "shield": dataclasses.asdict(shield) if shield is not None else None,
        "links": dataclasses.asdict(links) if links is not None else None,
        "shield_rate": float(hf.flight.shielded.mean()) if hf.flight.shielded is not None else 0.0,
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary


def _batch_job(spec: dict[str, Any]) -> dict:
    cfg = HighFiConfig(**{**spec["cfg"], "leader_roll_schedule": tuple(spec["cfg"]["leader_roll_schedule"])})
    shield = ShieldConfig(**spec["shield"]) if spec.get("shield") else None
    links = LinkConfig(**spec["links"]) if spec.get("links") else None
    return run_flight(
        spec["checkpoint"], spec["out"], cfg, seed=spec["seed"], onnx=spec["onnx"], shield=shield, links=links
    )


def run_batch(
    checkpoint: str,
    out: str | Path,
    cfg: HighFiConfig,
    seeds: list[int],
    winds: list[float],
    *,
    onnx: bool = False,
    workers: int = 2,
    log=print,
    turbulences: list[str] | None = None,
    shield: ShieldConfig | None = None,
    links: LinkConfig | None = None,
    progress: bool = False,
) -> Path:
    """Every (turbulence, wind speed, seed) flight, then the summary's mean and spread per
    (turbulence, wind speed). ``turbulences`` defaults to ``[cfg.turbulence]``; ``progress``
    shows a bar over the flights."""
    import multiprocessing as mp

    from tqdm import tqdm

    out = Path(out)
    turbulences = turbulences or [cfg.turbulence]
    specs = [
        {
            "checkpoint": checkpoint,
            "out": str(out / f"{tb}-wind{w:g}-seed{s}"),
            "cfg": dataclasses.asdict(dataclasses.replace(cfg, wind_speed=w, turbulence=tb)),
            "seed": s,
            "onnx": onnx,
            "shield": dataclasses.asdict(shield) if shield is not None else None,
            "links": dataclasses.asdict(links) if links is not None else None,
        }
        for tb in turbulences
        for w in winds
        for s in seeds
    ]
    with (
        ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn")) as pool,
        tqdm(total=len(specs), desc="flights", unit="flight", disable=not progress) as bar,
    ):
        futures = [pool.submit(_batch_job, sp) for sp in specs]
        for _ in as_completed(futures):
            bar.update()
        results = [f.result() for f in futures]  # in the order of the specs
    keys = ("reward", "mean_rho", "fraction_in_annulus", "min_distance", "collisions", "real_time_factor")
    if shield is not None:
        keys = (*keys, "shield_rate")
    lines = [
        f"# JSBSim transfer batch: {len(seeds)} seeds x wind speeds {winds} x turbulence {turbulences}",
        "",
        "| turbulence | wind [m/s] | flights | " + " | ".join(keys) + " |",
        "|---" * (len(keys) + 3) + "|",
    ]
    rows = []
    for tb, w in ((tb, w) for tb in turbulences for w in winds):
        rs = [r for r, sp in zip(results, specs) if sp["cfg"]["wind_speed"] == w and sp["cfg"]["turbulence"] == tb]
        cells = []
        row: dict[str, Any] = {"turbulence": tb, "wind_speed": w, "flights": len(rs)}
        for k in keys:
            xs = np.array([float(r[k]) for r in rs])
            xs = xs[np.isfinite(xs)]  # min_distance is NaN with a single follower
            if xs.size == 0:
                cells.append("-")
                continue
            m, sd = float(xs.mean()), float(xs.std(ddof=1)) if xs.size > 1 else 0.0
            lo, hi = float(xs.min()), float(xs.max())
            row[f"{k}_mean"], row[f"{k}_sd"], row[f"{k}_min"], row[f"{k}_max"] = m, sd, lo, hi
            cells.append(f"{m:.3g} ± {sd:.2g} [{lo:.3g}, {hi:.3g}]")
        rows.append(row)
        lines.append(f"| {tb} | {w:g} | {len(rs)} | " + " | ".join(cells) + " |")
    gaps = [float(r["min_distance"]) for r in results if math.isfinite(float(r["min_distance"]))]
    lines += [
        "",
        f"All {len(results)} flights: closest pair {min(gaps, default=math.nan):.3g} m; flights with a pair "
        f"closer than {results[0]['collision_distance']:g} m: {sum(int(r['collisions']) > 0 for r in results)}; "
        f"mean reward {float(np.mean([r['reward'] for r in results])):.2f}; "
        f"mean rho {float(np.mean([r['mean_rho'] for r in results])):.1f} m.",
    ]
    (out / "batch.json").write_text(json.dumps({"rows": rows, "flights": results}, indent=2))
    (out / "batch.md").write_text("\n".join(lines) + "\n")
    log("\n".join(lines))
    return out / "batch.md"


__all__ = ["run_batch", "run_flight"]
