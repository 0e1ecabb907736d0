"""The PS-CACER training loop (Algorithm 1) for one or many runs, with logs and checkpoints.

Runs are (embedding, seed) pairs. Runs with the same embedding form a *group*: their networks are
stacked (population mode), their flocks share one batched environment (one flock per run), and
each keeps its own replay ring, exploration/sampling generator and optimizer state. All groups
advance in lockstep, episode by episode. With one run this is exactly Algorithm 1.

Output folder::

    OUT/config.json                 resolved configs and runs (what --resume rebuilds from)
    OUT/checkpoint.safetensors      everything needed to resume (weights, Adam, replay, RNG, counters)
    OUT/<embedding>__seed<s>/       per run: metrics.csv, TensorBoard events, actor/critic.safetensors
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import signal
import sys
import time
from collections.abc import Callable
from pathlib import Path

import torch
from safetensors.torch import save_file

from fwflock.config import ConfigError
from fwflock.nets import EMBEDDINGS
from fwflock.outputs import write_text
from fwflock.train.checkpoint import CheckpointError, load_checkpoint, previous, save_checkpoint
from fwflock.train.group import Group
from fwflock.train.logger import CSV_NAME, RunLogger
from fwflock.train.settings import FORMAT_VERSION, PRESETS, Preset, Settings, TrainingError, run_name, sigma_at

__all__ = ["CHECKPOINT", "PRESETS", "Group", "Preset", "Settings", "Trainer", "TrainingError", "sigma_at"]

CHECKPOINT = "checkpoint.safetensors"


class Trainer:
    """Builds the runs from :class:`Settings` and trains them, resuming from ``out`` if asked."""

    def __init__(
        self, settings: Settings, out: str | Path, progress: bool = True, warm: bool = True, origin: str = "--embedding"
    ) -> None:
        self.st = settings
        self.out = Path(out)
        self.progress = progress
        for e in settings.embeddings:
            EMBEDDINGS.lookup(e, origin)  # origin: where the name came from, for the error
        if not settings.seeds or len(set(settings.seeds)) != len(settings.seeds):
            raise ConfigError(f"--seeds must be distinct integers (got {settings.seeds})")
        torch.set_num_threads(settings.train.threads)
        torch.set_flush_denormal(settings.train.flush_denormal)
        self.groups = [Group(e, list(settings.seeds), settings, warm) for e in settings.embeddings]
        self.episode = 0
        self.global_step = 0
        self.wall = 0.0
        self._stop = False

    # --- construction ----------------------------------------------------------------------------
    @classmethod
    def create(cls, settings: Settings, out: str | Path, progress: bool = True) -> Trainer:
        out = Path(out)
        if (out / CHECKPOINT).exists() or (out / "config.json").exists() or previous(out / CHECKPOINT).exists():
            raise ConfigError(f"--out {out} already holds a run; resume it with --resume {out} or pick another folder")
        trainer = cls(settings, out, progress)
        write_text(out / "config.json", json.dumps(settings.to_json(), indent=2), "train")
        return trainer

    @classmethod
    def resume(
        cls, out: str | Path, progress: bool = True, episodes: int | None = None, snapshot_every: int | None = None
    ) -> Trainer:
        """Rebuild the run in ``out`` and load its checkpoint; ``episodes`` extends it, and
        ``snapshot_every`` changes which actors it keeps from now on (neither changes what it learns).

        A resume continues the run, never starts it over: a run with progress on disk (weights or
        logged episodes) but no readable checkpoint is refused, unless the previous checkpoint
        (:func:`~fwflock.train.checkpoint.previous`) is readable, which it then resumes from and says
        so. Nothing in ``out`` is written until every check has passed.
        """
        out = Path(out)
        cfg_path = out / "config.json"
        if not cfg_path.is_file():
            raise CheckpointError(f"no run to resume in {out} (config.json is missing)")
        try:
            settings = Settings.from_json(json.loads(cfg_path.read_text()))
        except (ValueError, KeyError, TypeError) as e:
            raise CheckpointError(f"{cfg_path} is not a valid fwflock run config: {e}") from e
        if episodes is not None:
            settings.train = dataclasses.replace(settings.train, episodes=episodes)
        if snapshot_every is not None:
            settings.train = dataclasses.replace(settings.train, snapshot_every=snapshot_every)
        ck = out / CHECKPOINT
        state, source, damaged = None, None, None
        for path in (ck, previous(ck)):
            if not path.exists():
                continue
            try:
                state, source = load_checkpoint(path), path
                break
            except CheckpointError as e:
                if damaged is not None:  # the one before is no better: one line about the newest
                    raise damaged from None
                damaged = e
        if damaged is not None and state is None:
            raise damaged
        if state is None:
            done = _progress_on_disk(out)
            if done:
                raise CheckpointError(
                    f"{ck} is missing, but the run has progress on disk ({done}): refusing to start it over; "
                    f"put the checkpoint back to resume"
                )
        elif source != ck:
            why = f"{ck.name} is missing" if damaged is None else str(damaged)
            print(f"fwflock: warning: {why}; resuming from {source.name}, the checkpoint before it", file=sys.stderr)
        # a checkpoint replaces the --init weights
        trainer = cls(settings, out, progress, warm=state is None, origin=f"{cfg_path}: embeddings")
        if state is not None:
            trainer.load(source, state)
        if trainer.episode > settings.train.episodes:
            raise ConfigError(
                f"--episodes {settings.train.episodes} is below the {trainer.episode} episodes this run has done "
                "(a resume only extends a run)"
            )
        write_text(cfg_path, json.dumps(settings.to_json(), indent=2), "train")
        return trainer

    # --- checkpoints -------------------------------------------------------------------------------
    def save(self) -> Path:
        for g in self.groups:
            for p in (*g.learner.actor.parameters(), *g.learner.critic.parameters()):
                if not bool(torch.isfinite(p).all()):
                    raise TrainingError(f"non-finite weights in group {g.embedding} at episode {self.episode}")
        state = {
            "meta": {
                "format": FORMAT_VERSION,
                "episode": self.episode,
                "global_step": self.global_step,
                "wall_s": self.wall,
                "runs": [[g.embedding, g.seeds] for g in self.groups],
                "settings": _resumable(self.st),
                "metrics": {
                    run_name(g.embedding, sd): metrics_digest(self.out / run_name(g.embedding, sd), self.episode)
                    for g in self.groups
                    for sd in g.seeds
                },
            },
            "groups": {str(i): g.state_dict() for i, g in enumerate(self.groups)},
        }
        path = self.out / CHECKPOINT
        save_checkpoint(path, state)
        for g in self.groups:
            for i, s in enumerate(g.seeds):
                actor, critic = g.member_weights(i)
                d = self.out / run_name(g.embedding, s)
                d.mkdir(parents=True, exist_ok=True)
                meta = {"embedding": g.embedding, "seed": str(s), "episode": str(self.episode)}
                _atomic_save(actor, d / "actor.safetensors", meta)
                _atomic_save(critic, d / "critic.safetensors", meta)
                every = self.st.train.snapshot_every
                if every and self.episode % every == 0:
                    (d / "snapshots").mkdir(exist_ok=True)
                    _atomic_save(actor, d / "snapshots" / f"actor_ep{self.episode:06d}.safetensors", meta)
        return path

    def load(self, path: Path, ck: dict | None = None) -> None:
        """Load the checkpoint at ``path`` (already read: ``ck``) into the runs."""
        ck = load_checkpoint(path) if ck is None else ck
        meta = ck.get("meta", {})
        runs = [[g.embedding, g.seeds] for g in self.groups]
        if meta.get("format") != FORMAT_VERSION:
            raise CheckpointError(f"checkpoint {path} has format {meta.get('format')}, expected {FORMAT_VERSION}")
        if meta.get("runs") != runs:
            raise CheckpointError(f"checkpoint {path} holds runs {meta.get('runs')}, but config.json describes {runs}")
        if "settings" in meta and _comparable(meta["settings"]) != _resumable(self.st):
            key = _first_difference(_comparable(meta["settings"]), _resumable(self.st))
            raise CheckpointError(
                f"config.json differs from the run's checkpoint {path.name} in {key}: refusing to resume"
            )
        try:
            for i, g in enumerate(self.groups):
                g.load_state_dict(ck["groups"][i])
        except (KeyError, RuntimeError, ValueError) as e:
            msg = str(e).splitlines()[0] if str(e) else type(e).__name__
            raise CheckpointError(f"checkpoint {path} does not match this run ({msg})") from e
        for run, want in (meta.get("metrics") or {}).items():
            if metrics_digest(self.out / run, int(meta["episode"])) != want:
                raise CheckpointError(
                    f"{run}/metrics.csv does not hold what the checkpoint {path.name} recorded of it (damaged or "
                    "edited): refusing to resume"
                )
        self.episode = int(meta["episode"])
        self.global_step = int(meta["global_step"])
        self.wall = float(meta.get("wall_s", 0.0))

    # --- the loop ------------------------------------------------------------------------------
    def _on_signal(self, signum, frame) -> None:
        self._stop = True

    def train(self, stop: Callable[[], bool] | None = None) -> str:
        """Train to ``episodes``; returns 'done' or 'interrupted' (a checkpoint is saved either way).

        Ctrl-C and SIGTERM interrupt at the end of the episode, and so does ``stop()`` returning True
        there (how ``fwflock reproduce`` stops its workers).
        """
        cfg = self.st.train
        loggers = {
            (g.embedding, s): RunLogger(self.out / run_name(g.embedding, s), self.episode, self.st.to_json())
            for g in self.groups
            for s in g.seeds
        }
        old = {s: signal.signal(s, self._on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
        bar = None
        if self.progress:
            from tqdm import tqdm

            bar = tqdm(total=cfg.episodes, initial=self.episode, unit="ep", dynamic_ncols=True)
        status = "done"
        t_log, ep_log = time.perf_counter(), self.episode
        try:
            while self.episode < cfg.episodes:
                t0 = time.perf_counter()
                sigma = sigma_at(cfg, self.episode)
                for g in self.groups:
                    g.begin_episode()
                for t in range(cfg.steps):
                    self.global_step += 1
                    update = self.global_step % cfg.update_every == 0
                    where = functools.partial(_where, self.episode, t, self.global_step)
                    for g in self.groups:
                        g.step(sigma, update, cfg.batch_size, where)
                for g in self.groups:
                    g.end_episode(self.episode)
                self.episode += 1
                self.wall += time.perf_counter() - t0
                if bar is not None:
                    g0, c0 = self.groups[0].window_metrics()
                    bar.update(1)
                    bar.set_postfix(G_avg=f"{float(g0[0]):.1f}", coll=f"{float(c0[0]):.2f}%", sigma=f"{sigma:.3f}")
                if self.episode % cfg.log_every == 0 or self.episode == cfg.episodes:
                    now = time.perf_counter()
                    eps = (self.episode - ep_log) / max(now - t_log, 1e-9)
                    t_log, ep_log = now, self.episode
                    self._log(loggers, sigma, eps)
                snap = cfg.snapshot_every and self.episode % cfg.snapshot_every == 0
                if self.episode % cfg.checkpoint_every == 0 or self.episode == cfg.episodes or snap:
                    self.save()
                if self._stop or (stop is not None and stop()):
                    self.save()
                    status = "interrupted"
                    break
        finally:
            for s, h in old.items():
                signal.signal(s, h)
            if bar is not None:
                bar.close()
            for lg in loggers.values():
                lg.close()
        return status

    def _log(self, loggers: dict, sigma: float, eps: float) -> None:
        for g in self.groups:
            avg, coll = g.window_metrics()
            n = max(g.log_updates, 1)
            for i, s in enumerate(g.seeds):
                loggers[(g.embedding, s)].log(
                    self.episode,
                    {
                        "global_step": self.global_step,
                        "charts/avg_reward": float(avg[i]),
                        "charts/collision_rate": float(coll[i]),
                        "losses/critic": float(g.log_closs[i]) / n if g.log_updates else math.nan,
                        "losses/actor": float(g.log_aloss[i]) / n if g.log_updates else math.nan,
                        "charts/positive_td_fraction": float(g.log_pos[i]) / n if g.log_updates else math.nan,
                        "charts/sigma": sigma,
                        "charts/episodes_per_s": eps,
                        "charts/wall_s": self.wall,
                    },
                )
            g.reset_log_stats()


def metrics_digest(folder: Path, episode: int) -> str:
    """A digest of ``folder/metrics.csv`` up to ``episode`` (its header and the rows logged by then)."""
    import hashlib

    path = folder / CSV_NAME
    if not path.exists():
        return ""
    lines = path.read_bytes().splitlines(keepends=True)
    if lines and not lines[-1].endswith(b"\n"):  # torn by a kill mid-write, after the checkpoint
        lines.pop()

    def logged_by(line: bytes) -> bool:
        first = line.split(b",", 1)[0].strip()
        return first.isdigit() and int(first) <= episode

    kept = lines[:1] + [ln for ln in lines[1:] if logged_by(ln)]
    return hashlib.blake2b(b"".join(kept), digest_size=16).hexdigest()


RESUME_MAY_CHANGE = ("episodes", "snapshot_every")
"""The TrainConfig fields a resume may change: how long the run goes on and which actors it keeps."""


def _resumable(st: Settings) -> dict:
    """The settings a resume must find unchanged (as JSON): :func:`_comparable` of ``st``."""
    return _comparable(st.to_json())


def _comparable(doc: dict) -> dict:
    """A run's settings as JSON without :data:`RESUME_MAY_CHANGE` and the torch version."""
    doc = json.loads(json.dumps(doc))
    for key in RESUME_MAY_CHANGE:
        doc.get("train", {}).pop(key, None)
    doc.pop("torch", None)  # a newer torch may resume a run
    return doc


def _first_difference(a, b, where: str = "") -> str:
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b), key=str):
            if a.get(k) != b.get(k):
                return _first_difference(a.get(k), b.get(k), f"{where}.{k}" if where else str(k))
    return where or "its settings"


def _progress_on_disk(out: Path) -> str:
    """The saved weights in a run folder, in words ('' for none). Weights are written only after a
    checkpoint, so a run killed before its first one has none, and starting it over loses nothing."""
    found = [f"{d.name}/actor.safetensors" for d in sorted(out.iterdir()) if (d / "actor.safetensors").exists()]
    return ", ".join(found[:3]) + (", ..." if len(found) > 3 else "")


def _where(episode: int, step: int, global_step: int) -> str:
    return f"episode {episode}, step {step} (global step {global_step})"


def _atomic_save(tensors: dict[str, torch.Tensor], path: Path, meta: dict[str, str]) -> None:
    tmp = path.with_name(path.name + ".tmp")
    save_file(tensors, str(tmp), metadata=meta)
    tmp.replace(path)
