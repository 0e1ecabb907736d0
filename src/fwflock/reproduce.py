"""Reproduce the paper's comparison (Table II, Figs. 4-6) in one command.

Every (embedding, seed) is one job: train it (or resume it: a reproduction that was stopped picks up
where each run left off), then evaluate its actor with the paper's test protocol on the same held-out
flocks as every other method. Jobs run on a local process pool, or on a Ray cluster with
``ray_address``. The rule-based reference controller is evaluated alongside. The report folder then
holds Table II (markdown and CSV, with the paper's numbers next to ours), the learning curves (Fig. 4),
box plots of reward and collision rate (Fig. 6), and the dynamic-squad figure (Fig. 5).

A reproduction on the process pool stops as a whole: on Ctrl-C, on SIGTERM or when a job fails, the
queued jobs do not start and the running ones checkpoint at the end of their episode; then
:class:`StoppedError` is raised, and the same call resumes.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import signal
import statistics
import threading
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import TYPE_CHECKING, Any

from fwflock.config import ConfigError, NetConfig, RewardConfig, SimConfig, TrainConfig, split_overrides

if TYPE_CHECKING:
    from fwflock.train.settings import Preset

EMBEDDING_ORDER = ("lstm", "sa", "cnnmp", "semp")  # the paper's row order


class StoppedError(Exception):
    """A reproduction stopped before every run finished; finished runs are kept, the others resume."""


# Table II of the paper: (reward mean, reward var, collision-rate mean %, collision-rate var) per n.
PAPER_TABLE2: dict[str, dict[int, tuple[float, float, float, float]]] = {
    "lstm": {4: (-70.99, 330.43, 0.179, 0.019), 6: (-76.07, 292.45, 0.300, 0.058),
             8: (-81.89, 97.87, 0.325, 0.026), 10: (-92.70, 152.85, 0.429, 0.029)},
    "sa": {4: (-49.25, 97.86, 0.282, 0.120), 6: (-59.01, 104.62, 0.272, 0.016),
           8: (-67.20, 101.59, 0.375, 0.025), 10: (-79.72, 155.76, 0.554, 0.038)},
    "cnnmp": {4: (-48.88, 127.72, 0.215, 0.048), 6: (-57.51, 133.02, 0.282, 0.026),
              8: (-63.39, 112.21, 0.294, 0.025), 10: (-72.98, 122.63, 0.404, 0.036)},
    "semp": {4: (-36.95, 58.32, 0.140, 0.011), 6: (-45.65, 79.99, 0.192, 0.016),
             8: (-51.91, 60.34, 0.285, 0.021), 10: (-60.54, 49.67, 0.317, 0.021)},
}  # fmt: skip


def _job(spec: dict[str, Any]) -> dict[str, Any]:
    """Train (or resume) one run, then evaluate it. Runs in a worker process; returns plain data."""
    import torch

    from fwflock.eval.package import package_run
    from fwflock.eval.policy import load_policy
    from fwflock.train.settings import Settings, run_name
    from fwflock.train.trainer import CHECKPOINT, Trainer

    out = Path(spec["out"])
    stop = Path(spec["stop"]) if "stop" in spec else None

    def stopped() -> bool:
        return stop is not None and stop.exists()

    if stopped():  # the reproduction stopped while this job was queued
        raise StoppedError(f"{out.name} not started")
    torch.set_num_threads(1)
    torch.use_deterministic_algorithms(True, warn_only=True)
    st = Settings.from_json(spec["settings"])
    t0 = time.perf_counter()
    if (out / CHECKPOINT).exists():
        trainer = Trainer.resume(out, progress=False, episodes=st.train.episodes)
    else:
        if out.exists() and (out / "config.json").exists():  # created but killed before a checkpoint
            (out / "config.json").unlink()
        trainer = Trainer.create(st, out, progress=False)
    if trainer.episode < st.train.episodes and trainer.train(stopped) != "done":
        raise StoppedError(f"{out.name} stopped at episode {trainer.episode}")
    emb, seed = st.embeddings[0], st.seeds[0]
    pol = load_policy(out / run_name(emb, seed))
    evals = _episode_metrics(
        pol.actor, spec["followers"], episodes=spec["eval_episodes"], steps=spec["eval_steps"], seed=spec["eval_seed"],
        sim=st.sim, reward=st.reward,
    )  # fmt: skip
    # The run folder stays where the job ran (on a Ray cluster: a worker's disk); the report needs
    # only the learning curve and the policy, so they travel back with the result.
    run_dir = out / run_name(emb, seed)
    with open(run_dir / "metrics.csv", newline="") as fh:
        curve = [(int(r["episode"]), float(r["charts/avg_reward"])) for r in csv.DictReader(fh)]
    policy = package_run(run_dir, out / "policy.safetensors").read_bytes()
    return {
        "embedding": emb,
        "seed": seed,
        "run": str(run_dir),
        "episodes": trainer.episode,
        "train_wall_s": trainer.wall,
        "job_wall_s": time.perf_counter() - t0,
        "eval": evals,
        "curve": curve,
        "policy": policy,
    }


def _run_jobs(specs: list[dict[str, Any]], workers: int, ray_address: str | None, log) -> list[dict[str, Any]]:
    if ray_address is not None:
        try:
            import ray
        except ImportError as e:
            raise ConfigError("--ray needs Ray: pip install 'fwflock[ray]'") from e
        from fwflock.checks import ray_reachable

        ray_reachable(ray_address)
        if ray_address == "local":  # a one-machine instance started here
            ray.init(include_dashboard=False, ignore_reinit_error=True)
        else:
            ray.init(address=ray_address, ignore_reinit_error=True)
        remote = ray.remote(num_cpus=1)(_job)
        refs = [remote.remote(s) for s in specs]
        out = []
        for s, r in zip(specs, refs):
            out.append(ray.get(r))
            log(f"done: {Path(s['out']).name}")
        return out
    if workers == 1:
        out = []
        for s in specs:
            out.append(_job(s))
            log(f"done: {Path(s['out']).name}")
        return out
    return _run_pool(specs, workers, log)


def _ignore_signals() -> None:
    """Pool initializer: a worker leaves Ctrl-C and SIGTERM to the parent, which stops it through the stop file.

    The trainer catches both while it trains; a worker killed by one would break the pool, which
    then kills the others.
    """
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, signal.SIG_IGN)


def _raise_stopped(signum, frame) -> None:
    raise StoppedError(f"received {signal.Signals(signum).name}")


def _run_pool(specs: list[dict[str, Any]], workers: int, log) -> list[dict[str, Any]]:
    """The jobs on ``workers`` local processes; on a signal or a failed job, all of them stop.

    ``ProcessPoolExecutor`` alone would run every queued job before it passed the error on. Here
    the parent writes a stop file and cancels the queued jobs: those already handed to a worker see
    the file and return at once, and the running ones see it at the end of their episode, save a
    checkpoint and return. The parent waits for them, then raises.
    """
    import multiprocessing as mp

    stop = Path(specs[0]["out"]).parent / ".stop"
    stop.parent.mkdir(parents=True, exist_ok=True)
    stop.unlink(missing_ok=True)
    main = threading.current_thread() is threading.main_thread()  # only there can signals be caught
    old = {s: signal.signal(s, _raise_stopped) for s in (signal.SIGINT, signal.SIGTERM)} if main else {}
    try:
        with ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn"), initializer=_ignore_signals) as pool:
            futures = [pool.submit(_job, {**s, "stop": str(stop)}) for s in specs]
            out = []
            try:
                for s, f in zip(specs, futures):
                    out.append(f.result())
                    log(f"done: {Path(s['out']).name}")
            except BaseException:
                for s in old:  # a second signal must not cut the wait for the checkpoints short
                    signal.signal(s, signal.SIG_IGN)
                stop.touch()
                for f in futures:  # those still in the executor's queue; the ones already handed on see `stop`
                    f.cancel()
                raise  # leaving the `with` waits for the running jobs' checkpoints
        return out
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        stop.unlink(missing_ok=True)


def reproduce(
    out: str | Path,
    preset: str = "quick",
    embeddings: tuple[str, ...] = EMBEDDING_ORDER,
    seeds: tuple[int, ...] | None = None,
    *,
    workers: int = 2,
    ray_address: str | None = None,
    eval_seed: int = 10_000,
    log=print,
    episodes: int | None = None,
) -> dict[str, Path]:
    """Train, evaluate and report; returns the report's files by name.

    ``episodes`` overrides the preset's training episodes M (None keeps them).
    """
    from fwflock.nets import EMBEDDINGS
    from fwflock.train.settings import Settings
    from fwflock.train.settings import preset as find_preset

    rp = find_preset(preset)
    if workers < 1:
        raise ConfigError(f"--workers must be >= 1 (got {workers})")
    if episodes is not None and episodes < 1:
        raise ConfigError(f"--episodes must be >= 1 (got {episodes})")
    for e in embeddings:
        EMBEDDINGS.lookup(e, "--embedding")
    seeds = tuple(seeds) if seeds is not None else rp.seeds
    if not seeds or len(set(seeds)) != len(seeds):
        raise ConfigError(f"--seeds must be distinct integers (got {list(seeds)})")
    if len(set(embeddings)) != len(embeddings):
        raise ConfigError(f"--embedding must name each embedding once (got {list(embeddings)})")
    train = rp.train
    if episodes is not None:
        train = dataclasses.replace(train, episodes=episodes)
    train = dataclasses.replace(train, threads=1, compile=rp.compile)
    out = Path(out)
    specs = []
    for e in embeddings:
        for s in seeds:
            sim, scenario, reward = split_overrides(rp.env_overrides())
            st = Settings(
                embeddings=[e], seeds=[s], preset=preset, train=train, sim=sim, scenario=scenario, reward=reward,
                net=NetConfig(),
            )  # fmt: skip
            specs.append(
                {
                    "settings": st.to_json(),
                    "out": str(out / "train" / f"{e}-seed{s}"),
                    "followers": list(rp.followers),
                    "eval_episodes": rp.eval_episodes,
                    "eval_steps": rp.eval_steps,
                    "eval_seed": eval_seed,
                }
            )
    log(f"reproduce ({preset}): {len(specs)} runs of {train.episodes} episodes, {rp.eval_episodes} test flocks per n")
    t0 = time.perf_counter()
    results = _run_jobs(specs, workers, ray_address, log)
    report = out / "report"
    (report / "policies").mkdir(parents=True, exist_ok=True)
    for r in results:  # each run's trained actor, as a policy file in the report
        path = report / "policies" / f"{r['embedding']}-seed{r['seed']}.safetensors"
        path.write_bytes(r.pop("policy"))
        r["policy"] = str(path)
    results.append(_rule_result(rp, eval_seed))
    wall = time.perf_counter() - t0
    doc = {"preset": preset, "train": dataclasses.asdict(train), "eval_seed": eval_seed, "wall_s": wall}
    (report / "results.json").write_text(json.dumps({**doc, "runs": results}))
    files = {"results": report / "results.json"}
    files.update(write_table2(results, rp, report, preset, train))
    files["learning_curves"] = plot_learning_curves(results, report / "fig4_learning_curves.png")
    files["boxplots"] = plot_boxplots(results, rp.followers, report / "fig6_boxplots.png")
    files["squad"] = _squad_figure(results, rp, report)
    log(f"wall time {wall / 60:.1f} min")
    return files


def _episode_metrics(policy, followers, *, episodes: int, steps: int, seed: int, sim=None, reward=None) -> dict:
    """``{str(n): {metric: [per-episode values]}}`` on the test protocol, for each n."""
    from fwflock.eval.evaluate import evaluate_policy

    out = {}
    for n in followers:
        res = evaluate_policy(policy, n, episodes=episodes, steps=steps, seed=seed, sim=sim, reward=reward)
        out[str(n)] = {k: v.tolist() for k, v in res._asdict().items()}
    return out


def _rule_result(rp: Preset, eval_seed: int) -> dict[str, Any]:
    from fwflock.eval.rule import rule_controller

    evals = _episode_metrics(
        rule_controller(), rp.followers, episodes=rp.eval_episodes, steps=rp.eval_steps, seed=eval_seed
    )
    return {"embedding": "rule", "seed": None, "run": None, "policy": None, "episodes": 0, "eval": evals}


def _stats(xs: list[float]) -> tuple[float, float]:
    """Mean and unbiased variance (0 for a single value)."""
    return statistics.fmean(xs), statistics.variance(xs) if len(xs) > 1 else 0.0


def table2_rows(results: list[dict[str, Any]], followers: tuple[int, ...]) -> list[dict[str, Any]]:
    """Per method and n: mean and variance over all test episodes (pooled over seeds), as the paper
    reports them, and the spread of the per-seed means (s.d. over seeds)."""
    methods = [m for m in (*EMBEDDING_ORDER, "rule") if any(r["embedding"] == m for r in results)]
    methods += sorted({r["embedding"] for r in results} - set(methods))
    rows = []
    for m in methods:
        runs = [r for r in results if r["embedding"] == m]
        for n in followers:
            row: dict[str, Any] = {"method": m, "followers": n, "seeds": len(runs)}
            for k in ("reward", "collision_rate"):
                pooled = [x for r in runs for x in r["eval"][str(n)][k]]
                row[f"{k}_mean"], row[f"{k}_var"] = _stats(pooled)
                per_seed = [_stats(r["eval"][str(n)][k])[0] for r in runs]
                row[f"{k}_seed_sd"] = math.sqrt(_stats(per_seed)[1])
            paper = PAPER_TABLE2.get(m, {}).get(n)
            row.update(
                dict(
                    zip(("paper_reward_mean", "paper_reward_var", "paper_collision_mean", "paper_collision_var"), paper)
                )
                if paper
                else {}
            )
            rows.append(row)
    return rows


def write_table2(
    results: list[dict[str, Any]], rp: Preset, report: Path, preset: str, train: TrainConfig
) -> dict[str, Path]:
    rows = table2_rows(results, rp.followers)
    csv_path = report / "table2.csv"
    fields = [
        "method", "followers", "seeds", "reward_mean", "reward_var", "reward_seed_sd", "collision_rate_mean",
        "collision_rate_var", "collision_rate_seed_sd", "paper_reward_mean", "paper_reward_var",
        "paper_collision_mean", "paper_collision_var",
    ]  # fmt: skip
    with open(csv_path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=fields, restval="")
        w.writeheader()
        w.writerows(rows)
    lines = [
        f"# Table II, reproduced (`fwflock reproduce --preset {preset}`)",
        "",
        f"Training: preset `{preset}`, {train.episodes} episodes per run; evaluation: {rp.eval_episodes} held-out"
        f" flocks per n and seed, {rp.eval_steps} steps, deterministic actions. Cells: mean / variance over"
        " test episodes (pooled over seeds, as the paper reports them) and, in brackets, the s.d. of the"
        " per-seed means. Paper: Table II of the paper (30000 episodes).",
        "",
    ]
    for key, label, d in (("reward", "Average reward (eq. 9)", 2), ("collision_rate", "Collision rate [%]", 3)):
        lines += [f"## {label}", "", "| method | " + " | ".join(f"n = {n}" for n in rp.followers) + " |"]
        lines.append("|---" * (len(rp.followers) + 1) + "|")
        for m in dict.fromkeys(r["method"] for r in rows):
            cells, paper = [], []
            for n in rp.followers:
                r = next(x for x in rows if x["method"] == m and x["followers"] == n)
                cells.append(f"{r[f'{key}_mean']:.{d}f} / {r[f'{key}_var']:.{d}f} [±{r[f'{key}_seed_sd']:.{d}f}]")
                pk = "paper_reward" if key == "reward" else "paper_collision"
                if f"{pk}_mean" in r:
                    paper.append(f"{r[f'{pk}_mean']:.{d}f} / {r[f'{pk}_var']:.{d}f}")
            seeds = next(x["seeds"] for x in rows if x["method"] == m)
            name = f"{m} (ours, {seeds} seed{'s' if seeds > 1 else ''})" if m != "rule" else "rule (non-learned)"
            lines.append(f"| {name} | " + " | ".join(cells) + " |")
            if paper:
                lines.append(f"| {m} (paper) | " + " | ".join(paper) + " |")
        lines.append("")
    md_path = report / "table2.md"
    md_path.write_text("\n".join(lines))
    return {"table2_md": md_path, "table2_csv": csv_path}


def plot_learning_curves(results: list[dict[str, Any]], path: Path) -> Path:
    """Fig. 4: G_Avg (eq. 9, 100-episode window) against episodes, mean and min-max band over seeds."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, ax = plt.subplots(figsize=(6, 4), constrained_layout=True)
    for m in EMBEDDING_ORDER:
        curves = [r["curve"] for r in results if r["embedding"] == m and r.get("curve")]
        if not curves:
            continue
        k = min(len(c) for c in curves)
        ep = np.array([e for e, _ in curves[0][:k]])
        y = np.array([[v for _, v in c[:k]] for c in curves])
        ax.plot(ep, y.mean(0), label=f"{m} ({len(curves)} seed{'s' if len(curves) > 1 else ''})")
        ax.fill_between(ep, y.min(0), y.max(0), alpha=0.2)
    ax.set_xlabel("episode")
    ax.set_ylabel("average reward G_Avg (last 100 episodes)")
    ax.legend(fontsize=8)
    ax.set_title("learning curves (mean, band = min-max over seeds)")
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_boxplots(results: list[dict[str, Any]], followers: tuple[int, ...], path: Path) -> Path:
    """Fig. 6: per-episode average reward (left) and collision rate (right) for each method and n."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    methods = [m for m in (*EMBEDDING_ORDER, "rule") if any(r["embedding"] == m for r in results)]
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5), constrained_layout=True)
    width = 0.8 / len(methods)
    cmap = plt.get_cmap("tab10")
    for ax, key, label in ((axes[0], "reward", "average reward"), (axes[1], "collision_rate", "collision rate [%]")):
        for j, m in enumerate(methods):
            data = [[x for r in results if r["embedding"] == m for x in r["eval"][str(n)][key]] for n in followers]
            pos = [i + (j - (len(methods) - 1) / 2) * width for i in range(len(followers))]
            bp = ax.boxplot(data, positions=pos, widths=width * 0.9, patch_artist=True, showfliers=False)
            for b in bp["boxes"]:
                b.set_facecolor(cmap(j))
                b.set_alpha(0.6)
            ax.plot([], [], "s", color=cmap(j), label=m)
        ax.set_xticks(range(len(followers)), [f"n = {n}" for n in followers])
        ax.set_ylabel(label)
        ax.legend(fontsize=8)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def _squad_figure(results: list[dict[str, Any]], rp: Preset, report: Path) -> Path:
    """Fig. 5 with the first seed's SEMP policy (or the first trained method if SEMP was not run)."""
    from fwflock.eval.evaluate import as_controller
    from fwflock.eval.plots import plot_flight
    from fwflock.eval.policy import load_policy
    from fwflock.eval.squad import flight_summary, fly_squad

    trained = [r for r in results if r["run"]]
    pick = next((r for r in trained if r["embedding"] == "semp"), trained[0] if trained else None)
    if pick is None:
        from fwflock.eval.rule import rule_controller

        ctrl, sim, reward, name = rule_controller(), SimConfig(), RewardConfig(), "rule"
    else:
        pol = load_policy(pick["policy"])
        ctrl, sim, reward, name = (
            as_controller(pol.actor),
            pol.sim,
            pol.reward,
            f"{pick['embedding']} seed {pick['seed']}",
        )
    join_at = min(100, rp.squad_steps // 2)
    flight = fly_squad(ctrl, sim, reward, seed=0, join_at=join_at, steps=rp.squad_steps)
    (report / "squad_summary.json").write_text(json.dumps({"policy": name, **flight_summary(flight, reward)}, indent=2))
    return plot_flight(
        flight, report / "fig5_squad.png", reward, title=f"{name}: 4 followers, 4 join at step {join_at}"
    )


__all__ = ["PAPER_TABLE2", "reproduce", "table2_rows"]
