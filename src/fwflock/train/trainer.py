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
import json
import math
import signal
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from safetensors.torch import save_file

from fwflock.config import ConfigError, NetConfig, RewardConfig, ScenarioConfig, SimConfig, TrainConfig
from fwflock.mdp.env import FlockEnv
from fwflock.nets import EMBEDDINGS, Actor, Critic
from fwflock.train.cacer import Learner
from fwflock.train.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from fwflock.train.logger import RunLogger
from fwflock.train.replay import ReplayBuffer

FORMAT_VERSION = 1
CHECKPOINT = "checkpoint.safetensors"

PRESETS: dict[str, TrainConfig] = {
    # The paper's protocol, unchanged (Sec. IV-A): 30000 episodes x 60 steps, one update per step.
    "paper": TrainConfig(),
    # Fewer, larger updates: a minibatch of 256 every 4 steps (same samples seen per step as the
    # paper, a quarter of the updates). Not the paper's algorithm schedule; report it separately.
    "fast": TrainConfig(batch_size=256, update_every=4, learning_starts=256),
    # A few seconds, for tests and smoke checks.
    "smoke": TrainConfig(
        episodes=6,
        steps=10,
        buffer_size=2000,
        batch_size=32,
        learning_starts=32,
        sigma_episodes=4,
        window=3,
        log_every=1,
        checkpoint_every=2,
    ),
}


class TrainingError(RuntimeError):
    """Training stopped because a loss or weight became non-finite. The message is one line."""


def sigma_at(cfg: TrainConfig, episode: int) -> float:
    """Exploration std at ``episode``: exponential from sigma_start to sigma_end, then constant."""
    if episode >= cfg.sigma_episodes or cfg.sigma_start == cfg.sigma_end:
        return cfg.sigma_end
    if cfg.sigma_end == 0:
        return cfg.sigma_start * (1 - episode / cfg.sigma_episodes)  # exp cannot reach 0; linear then
    return cfg.sigma_start * (cfg.sigma_end / cfg.sigma_start) ** (episode / cfg.sigma_episodes)


def run_name(embedding: str, seed: int) -> str:
    return f"{embedding}__seed{seed}"


def env_seed(seeds: list[int]) -> int:
    """The shared environment seed of a group, a deterministic function of its runs' seeds."""
    out = 0
    for s in seeds:
        out = (out * 1_000_003 + s + 1) % 2**62
    return out


@dataclass
class Settings:
    """Everything a run is built from (saved as config.json)."""

    embeddings: list[str]
    seeds: list[int]
    preset: str
    train: TrainConfig
    sim: SimConfig
    scenario: ScenarioConfig
    reward: RewardConfig
    net: NetConfig
    device: str = "cpu"

    def to_json(self) -> dict[str, Any]:
        return {
            "format": FORMAT_VERSION,
            "embeddings": self.embeddings,
            "seeds": self.seeds,
            "preset": self.preset,
            "device": self.device,
            "train": dataclasses.asdict(self.train),
            "sim": dataclasses.asdict(self.sim),
            "scenario": dataclasses.asdict(self.scenario),
            "reward": dataclasses.asdict(self.reward),
            "net": dataclasses.asdict(self.net),
            "torch": torch.__version__,
        }

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> Settings:
        def tup(x: dict) -> dict:
            return {k: tuple(v) if isinstance(v, list) else v for k, v in x.items()}

        return cls(
            embeddings=list(d["embeddings"]),
            seeds=[int(s) for s in d["seeds"]],
            preset=d["preset"],
            train=TrainConfig(**d["train"]),
            sim=SimConfig(**d["sim"]),
            scenario=ScenarioConfig(**d["scenario"]),
            reward=RewardConfig(**d["reward"]),
            net=NetConfig(**tup(d["net"])),
            device=d.get("device", "cpu"),
        )


class Group:
    """The runs of one embedding: stacked networks, a batched env (one flock per run), replay."""

    def __init__(self, embedding: str, seeds: list[int], st: Settings) -> None:
        self.embedding, self.seeds, self.size = embedding, seeds, len(seeds)
        dev = torch.device(st.device)
        cfg = st.train
        scenario = dataclasses.replace(st.scenario, max_steps=cfg.steps)
        self.env = FlockEnv(
            self.size, st.sim, scenario, st.reward, device=dev, seed=env_seed(seeds), compile=cfg.compile
        )
        net_cfg = dataclasses.replace(st.net, embedding=embedding)
        actors, critics = [], []
        for s in seeds:  # one network pair per run, each initialised from its own seed
            with torch.random.fork_rng(devices=[]):
                torch.manual_seed(s)
                actors.append(Actor(net_cfg, st.sim, st.reward).to(dev))
                critics.append(Critic(net_cfg, st.sim, st.reward).to(dev))
        self.templates = (actors[0], critics[0])
        self.learner = Learner(
            actors, critics, cfg.lr_actor, cfg.lr_critic, cfg.gamma, reward_scale=cfg.reward_scale, compile=cfg.compile
        )
        self.replay = ReplayBuffer(self.size, cfg.buffer_size, self.env.n_slots - 1, device=dev)
        self.gens = [torch.Generator(device=dev).manual_seed(s + 7_777_777) for s in seeds]
        self.high = self.env.flock.action_high
        self.learning_starts = cfg.learning_starts
        self.obs = None
        self.device = dev
        w = cfg.window
        self.win_reward = torch.zeros(self.size, w, dtype=torch.float64, device=dev)  # per-episode sums, ring
        self.win_steps = torch.zeros(self.size, w, dtype=torch.float64, device=dev)
        self.win_coll = torch.zeros(self.size, w, dtype=torch.float64, device=dev)
        self.reset_episode_stats()
        self.reset_log_stats()

    def reset_episode_stats(self) -> None:
        p, dev = self.size, self.device
        self.ep_reward = torch.zeros(p, dtype=torch.float64, device=dev)
        self.ep_steps = torch.zeros(p, dtype=torch.float64, device=dev)
        self.ep_coll = torch.zeros(p, dtype=torch.float64, device=dev)

    def reset_log_stats(self) -> None:
        p, dev = self.size, self.device
        self.log_closs = torch.zeros(p, dtype=torch.float64, device=dev)
        self.log_aloss = torch.zeros(p, dtype=torch.float64, device=dev)
        self.log_pos = torch.zeros(p, dtype=torch.float64, device=dev)
        self.log_updates = 0

    def begin_episode(self) -> None:
        self.obs = self.env.reset()  # n drawn from [min_followers, max_followers] per flock
        self.reset_episode_stats()

    def step(self, sigma: float, update: bool, batch_size: int, where: str) -> bool:
        """One decision step for every run of the group; returns True if an update ran."""
        obs = self.obs
        a = self.learner.act(obs.s_e, obs.s_o, obs.s_o_mask)  # [P, N, 2]
        n = a.shape[1]
        noise = torch.stack([torch.randn(n, 2, generator=g, device=a.device) for g in self.gens])
        a = torch.maximum(torch.minimum(a + sigma * self.high * noise, self.high), -self.high)  # executed actions
        res = self.env.step(a)
        nxt = res.next_obs
        self.replay.add(
            res.acted, obs.s_e, obs.s_o, obs.s_o_mask, a, res.reward.total, nxt.s_e, nxt.s_o, nxt.s_o_mask
        )  # Algorithm 1, line 14: every follower's tuple goes into the shared memory
        acted = res.acted.to(torch.float64)
        self.ep_reward += (res.reward.total.to(torch.float64) * acted).sum(1)
        self.ep_steps += acted.sum(1)
        self.ep_coll += (res.reward.collided.to(torch.float64) * acted).sum(1)
        self.obs = res.obs
        if not update or int(self.replay.size.min()) < self.learning_starts:
            return False
        stats = self.learner.update(self.replay.sample(batch_size, self.gens))
        cl, al = stats.critic_loss.to(torch.float64), stats.actor_loss.to(torch.float64)
        if not bool(torch.isfinite(cl).all() & torch.isfinite(al).all()):
            bad = int((~(torch.isfinite(cl) & torch.isfinite(al))).nonzero()[0])
            raise TrainingError(f"non-finite loss in run {run_name(self.embedding, self.seeds[bad])} at {where}")
        self.log_closs += cl
        self.log_aloss += al
        self.log_pos += stats.positive_fraction.to(torch.float64)
        self.log_updates += 1
        return True

    def end_episode(self, episode: int) -> None:
        k = episode % self.win_reward.shape[1]
        self.win_reward[:, k] = self.ep_reward
        self.win_steps[:, k] = self.ep_steps
        self.win_coll[:, k] = self.ep_coll

    def window_metrics(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Per run: G_Avg (eq. 9, reward per follower-step) and collision rate [%] over the window."""
        steps = self.win_steps.sum(1).clamp(min=1)
        return self.win_reward.sum(1) / steps, 100 * self.win_coll.sum(1) / steps

    def state_dict(self) -> dict[str, Any]:
        return {
            "learner": self.learner.state_dict(),
            "replay": self.replay.state_dict(),
            "env_generator": self.env.flock.generator.get_state(),
            "run_generators": {str(i): g.get_state() for i, g in enumerate(self.gens)},
            "window": {"reward": self.win_reward, "steps": self.win_steps, "coll": self.win_coll},
        }

    def load_state_dict(self, st: dict[str, Any]) -> None:
        lr = st["learner"]
        self.learner.actor.load_state_dict(lr["actor"])
        self.learner.critic.load_state_dict(lr["critic"])
        self.learner.actor_opt.load_state_dict(_opt_state(lr["actor_opt"]))
        self.learner.critic_opt.load_state_dict(_opt_state(lr["critic_opt"]))
        self.replay.load_state_dict(st["replay"])
        self.env.flock.generator.set_state(st["env_generator"])
        for i, g in enumerate(self.gens):
            g.set_state(st["run_generators"][i])
        for k, attr in (("reward", "win_reward"), ("steps", "win_steps"), ("coll", "win_coll")):
            getattr(self, attr).copy_(st["window"][k])

    def member_weights(self, i: int) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor]]:
        actor = self.learner.actor.member(i, self.templates[0])
        critic = self.learner.critic.member(i, self.templates[1])
        return _plain(actor.state_dict()), _plain(critic.state_dict())


def _plain(sd: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    return {k: v.detach().cpu().contiguous().clone() for k, v in sd.items()}


def _opt_state(d: dict) -> dict:
    """Optimizer state as torch expects it after a round trip through the checkpoint format."""
    return {"state": d.get("state", {}), "param_groups": d["param_groups"]}


class Trainer:
    """Builds the runs from :class:`Settings` and trains them, resuming from ``out`` if asked."""

    def __init__(self, settings: Settings, out: str | Path, progress: bool = True) -> None:
        self.st = settings
        self.out = Path(out)
        self.progress = progress
        for e in settings.embeddings:
            if e not in EMBEDDINGS:
                raise ConfigError(f"--embedding must be one of {sorted(EMBEDDINGS)} (got {e!r})")
        if not settings.seeds or len(set(settings.seeds)) != len(settings.seeds):
            raise ConfigError(f"--seeds must be distinct integers (got {settings.seeds})")
        torch.set_num_threads(settings.train.threads)
        self.groups = [Group(e, list(settings.seeds), settings) for e in settings.embeddings]
        self.episode = 0
        self.global_step = 0
        self.wall = 0.0
        self._stop = False

    # --- construction ----------------------------------------------------------------------------
    @classmethod
    def create(cls, settings: Settings, out: str | Path, progress: bool = True) -> Trainer:
        out = Path(out)
        if (out / CHECKPOINT).exists() or (out / "config.json").exists():
            raise ConfigError(f"--out {out} already holds a run; resume it with --resume {out} or pick another folder")
        trainer = cls(settings, out, progress)
        out.mkdir(parents=True, exist_ok=True)
        (out / "config.json").write_text(json.dumps(settings.to_json(), indent=2))
        return trainer

    @classmethod
    def resume(cls, out: str | Path, progress: bool = True, episodes: int | None = None) -> Trainer:
        """Rebuild the run in ``out`` and load its checkpoint; ``episodes`` extends (or shortens) it."""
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
            cfg_path.write_text(json.dumps(settings.to_json(), indent=2))
        trainer = cls(settings, out, progress)
        if (out / CHECKPOINT).exists():
            trainer.load(out / CHECKPOINT)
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
        return path

    def load(self, path: Path) -> None:
        ck = load_checkpoint(path)
        meta = ck.get("meta", {})
        runs = [[g.embedding, g.seeds] for g in self.groups]
        if meta.get("format") != FORMAT_VERSION:
            raise CheckpointError(f"checkpoint {path} has format {meta.get('format')}, expected {FORMAT_VERSION}")
        if meta.get("runs") != runs:
            raise CheckpointError(f"checkpoint {path} holds runs {meta.get('runs')}, but config.json describes {runs}")
        try:
            for i, g in enumerate(self.groups):
                g.load_state_dict(ck["groups"][i])
        except (KeyError, RuntimeError, ValueError) as e:
            msg = str(e).splitlines()[0] if str(e) else type(e).__name__
            raise CheckpointError(f"checkpoint {path} does not match this run ({msg})") from e
        self.episode = int(meta["episode"])
        self.global_step = int(meta["global_step"])
        self.wall = float(meta.get("wall_s", 0.0))

    # --- the loop ------------------------------------------------------------------------------
    def _on_signal(self, signum, frame) -> None:
        self._stop = True

    def train(self) -> str:
        """Train to ``episodes``; returns 'done' or 'interrupted' (a checkpoint is saved either way)."""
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
                    where = f"episode {self.episode}, step {t} (global step {self.global_step})"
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
                if self.episode % cfg.checkpoint_every == 0 or self.episode == cfg.episodes:
                    self.save()
                if self._stop:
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


def _atomic_save(tensors: dict[str, torch.Tensor], path: Path, meta: dict[str, str]) -> None:
    tmp = path.with_name(path.name + ".tmp")
    save_file(tensors, str(tmp), metadata=meta)
    tmp.replace(path)
