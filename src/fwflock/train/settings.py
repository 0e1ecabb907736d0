"""What a training run is built from: presets, the resolved settings saved as config.json, names."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import torch

from fwflock.config import (
    ENV_CONFIGS,
    ConfigError,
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


@dataclass(frozen=True)
class Preset:
    """A named protocol: what ``fwflock train --preset NAME`` trains, and what ``fwflock reproduce
    --preset NAME`` trains (per embedding and seed) and how it evaluates. ``--set`` wins over it."""

    train: TrainConfig
    """The learner's settings."""
    env: tuple[tuple[str, Any], ...] = ()
    """Environment settings (SimConfig/ScenarioConfig/RewardConfig fields) it changes."""
    seeds: tuple[int, ...] = (0, 1, 2)
    """``reproduce``'s training seeds."""
    eval_episodes: int = 200
    """``reproduce``'s held-out flocks per squad size (the paper's 200)."""
    eval_steps: int = 180
    """``reproduce``'s steps per test episode (the paper's 180)."""
    followers: tuple[int, ...] = (4, 6, 8, 10)
    """``reproduce``'s squad sizes n (Table II's)."""
    squad_steps: int = 200
    """``reproduce``'s dynamic-squad flight (Fig. 5), steps."""
    compile: bool = False
    """``reproduce`` trains on the fused, compiled engine (``fwflock train --compile``): worth its
    one-off compile time of about a minute per job only for long runs."""

    def env_overrides(self) -> dict[str, Any]:
        return dict(self.env)


_MIXED_LEADERS = (("leader", "mixture"), ("leader_mixture", (("random", 0.5), ("path", 0.5))), ("max_followers", 20))

PRESETS: dict[str, Preset] = {
    # The paper's protocol, unchanged (Sec. IV-A): Algorithm 1 as published, 30000 episodes x 60
    # steps, one update per step; 3 seeds, 200 test episodes of 180 steps.
    "paper": Preset(TrainConfig(), compile=True),
    # The paper's protocol with rewards x 0.01 inside the learner (ours): with the raw rewards the
    # critic collapses to a constant (docs/research/). The setting that learns Table II here.
    "scaled": Preset(TrainConfig(reward_scale=0.01), compile=True),
    # The shipped setting: `scaled` behind a mix of leaders (per episode the paper's random leader or
    # a random pre-planned path, each with probability 1/2) and squads of 3 to 20 followers. Ours.
    "robust": Preset(TrainConfig(reward_scale=0.01), _MIXED_LEADERS, compile=True),
    # `robust` in wind: a steady wind of 0-10 m/s per episode and moderate gusts. The followers
    # observe what the paper's do (domain randomization). Ours.
    "robust_wind": Preset(
        TrainConfig(reward_scale=0.01), (*_MIXED_LEADERS, ("wind_max", 10.0), ("gust_sigma", 1.5)), compile=True
    ),
    # Minutes: a short run on a laptop (`fwflock reproduce --preset quick`). Algorithm 1 unchanged;
    # ours are the short exploration schedule (sigma 0.5 -> 0.05 in rad and m/s over 100 episodes,
    # as `scaled` over 2000), a reward scale that lets the critic reach the returns' scale quickly,
    # and the critic at lr 1e-3 so that it keeps up.
    "quick": Preset(
        TrainConfig(
            episodes=150,
            reward_scale=0.01,
            sigma_episodes=100,
            lr_critic=1e-3,
            log_every=10,
            checkpoint_every=50,
        ),
        seeds=(0, 1),
        eval_episodes=50,
    ),
    # Seconds, for tests and smoke checks: a few tiny episodes, a handful of short test flights.
    "smoke": Preset(
        TrainConfig(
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
        seeds=(0,),
        eval_episodes=3,
        eval_steps=10,
        squad_steps=30,
    ),
}
"""Every preset, by name: one registry for ``train`` and ``reproduce``."""

RETIRED_PRESETS: dict[str, TrainConfig] = {
    "fast": TrainConfig(batch_size=256, update_every=4, learning_starts=256),
    "scaled_fast": TrainConfig(reward_scale=0.01, batch_size=256, update_every=4, learning_starts=256),
}
"""Presets that runs saved earlier may name (``config.json``'s ``preset``), kept so that their model
cards still say what they changed; not accepted by ``--preset`` (give ``--set batch_size=256
update_every=4 learning_starts=256`` instead)."""


def preset(name: str, flag: str = "--preset") -> Preset:
    """The preset ``name``, or a one-line ConfigError that lists them."""
    if name not in PRESETS:
        raise ConfigError(f"{flag} must be one of {', '.join(PRESETS)} (got {name!r})")
    return PRESETS[name]


def preset_train(name: str) -> TrainConfig | None:
    """The learner settings of preset ``name``, retired ones included (None: unknown)."""
    return PRESETS[name].train if name in PRESETS else RETIRED_PRESETS.get(name)


def split_settings(overrides: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any], dict[str, Any]]:
    """``--set`` overrides split into (TrainConfig's, NetConfig's, the environment's), or a one-line
    ConfigError naming an unknown key."""
    train_fields = {f.name for f in dataclasses.fields(TrainConfig)}
    net_fields = {f.name for f in dataclasses.fields(NetConfig)}
    env_fields = {f.name for c in ENV_CONFIGS for f in dataclasses.fields(c)}
    for key in overrides:
        if key not in train_fields | net_fields | env_fields:
            raise ConfigError(
                f"--set {key}: unknown setting; known: TrainConfig {', '.join(sorted(train_fields))}; "
                f"NetConfig {', '.join(sorted(net_fields))}; and the environment's "
                f"(SimConfig, ScenarioConfig, RewardConfig: see the settings reference)"
            )
    train = {k: v for k, v in overrides.items() if k in train_fields}
    net = {k: tuple(v) if isinstance(v, list) else v for k, v in overrides.items() if k in net_fields}
    env = {k: v for k, v in overrides.items() if k not in train_fields and k not in net_fields}
    return train, net, env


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
