"""What a training run is built from: presets, the resolved settings saved as config.json, names."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import torch

from fwflock.config import (
    LinkConfig,
    NetConfig,
    RewardConfig,
    ScenarioConfig,
    SimConfig,
    TrainConfig,
    scenario_config_from_json,
    sim_config_from_json,
)

FORMAT_VERSION = 1

PRESETS: dict[str, TrainConfig] = {
    # The paper's protocol, unchanged (Sec. IV-A): 30000 episodes x 60 steps, one update per step.
    "paper": TrainConfig(),
    # Fewer, larger updates: a minibatch of 256 every 4 steps (same samples seen per step as the
    # paper, a quarter of the updates). Not the paper's algorithm schedule; report it separately.
    "fast": TrainConfig(batch_size=256, update_every=4, learning_starts=256),
    # The paper's protocol with rewards x 0.01 inside the learner (ours): with the raw rewards the
    # critic collapses to a constant (README, "Reward scale"). The setting that reproduces Table II here.
    "scaled": TrainConfig(reward_scale=0.01),
    # `scaled` with `fast`'s schedule: a minibatch of 256 every 4 steps. The faster variant of the
    # setting that learns; its Table II is in the README next to `scaled`'s.
    "scaled_fast": TrainConfig(reward_scale=0.01, batch_size=256, update_every=4, learning_starts=256),
    # `scaled` trained behind a mix of leaders and bigger squads (PRESET_ENV): what the ablations in
    # docs/research.md found helps behind any leader and in squads up to 20. Ours.
    "robust": TrainConfig(reward_scale=0.01),
    # `robust` in wind: a steady wind of 0-10 m/s per episode and moderate gusts (PRESET_ENV). The
    # followers observe what the paper's do (domain randomization). Ours.
    "robust_wind": TrainConfig(reward_scale=0.01),
    # Minutes: a short run that learns visibly on a laptop (`fwflock reproduce --preset quick`, the
    # learning test). Algorithm 1 unchanged; ours are the constant exploration and a reward scale that
    # lets the critic reach the returns' scale quickly (see README, "Reward scale").
    "quick": TrainConfig(
        episodes=150,
        reward_scale=0.01,
        sigma_start=0.5,
        sigma_end=0.5,
        sigma_episodes=0,
        sigma_units="half_range",  # as when its results (README, the learning test) were measured
        lr_critic=1e-3,
        log_every=10,
        checkpoint_every=50,
    ),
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


PRESET_ENV: dict[str, dict[str, Any]] = {
    # Per episode, the paper's random leader or a random pre-planned path (each with probability
    # 1/2), and squads of 3 to 20 followers instead of 3 to 10.
    "robust": {"leader": "mixture", "leader_mixture": (("random", 0.5), ("path", 0.5)), "max_followers": 20},
    "robust_wind": {
        "leader": "mixture",
        "leader_mixture": (("random", 0.5), ("path", 0.5)),
        "max_followers": 20,
        "wind_max": 10.0,
        "gust_sigma": 1.5,
    },
}
"""Environment settings (SimConfig/ScenarioConfig/RewardConfig fields) that a preset changes; ``--set`` wins."""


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


def train_config_from_json(d: dict[str, Any]) -> TrainConfig:
    """A :class:`TrainConfig` from its JSON form; runs saved before ``sigma_units`` existed used half_range."""
    return TrainConfig(**{"sigma_units": "half_range", **d})


def net_config_from_json(d: dict[str, Any]) -> NetConfig:
    """A :class:`NetConfig` from its JSON form (lists back to tuples)."""
    return NetConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})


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
    links: LinkConfig = dataclasses.field(default_factory=LinkConfig)
    """The radio links the followers observe through while training (perfect: the paper's)."""
    init: str = ""
    """A run folder whose weights start this run's networks (fine-tuning): run (embedding, seed)
    loads ``<init>/<embedding>__seed<seed>/actor.safetensors`` and ``critic.safetensors``; empty:
    each network from its seed. Optimizer state and replay memory start empty."""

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
            "links": dataclasses.asdict(self.links),
            "init": self.init,
            "torch": torch.__version__,
        }

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> Settings:
        return cls(
            embeddings=list(d["embeddings"]),
            seeds=[int(s) for s in d["seeds"]],
            preset=d["preset"],
            train=train_config_from_json(d["train"]),
            sim=sim_config_from_json(d["sim"]),
            scenario=scenario_config_from_json(d["scenario"]),
            reward=RewardConfig(**d["reward"]),
            net=net_config_from_json(d["net"]),
            device=d.get("device", "cpu"),
            # runs saved before links existed had perfect ones; before intents, packets without them; and
            # before the station's commands, the leader's relay
            links=LinkConfig(**{"intent": False, "commands": False, **d["links"]}) if "links" in d else LinkConfig(),
            init=d.get("init", ""),
        )
