"""The policy file: write one, load one (or a training run's actor), find a shipped one by name.

A *policy file* is one safetensors file: the actor's weights plus, in the file's metadata, the
configs it was built with (``net``, ``sim``, ``reward`` as JSON) and free-form ``info`` (how it
was trained). It needs nothing else to run. :func:`load_policy` also accepts a training run: a run
folder (``RUN_DIR/semp__seed0``), its ``actor.safetensors``, or a training output folder holding
exactly one run; the configs then come from the run's ``config.json``. Packaging a run as a policy
file and writing the model card are in :mod:`fwflock.eval.package`.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError, safe_open
from safetensors.torch import save_file

from fwflock.config import ConfigError, NetConfig, RewardConfig, SimConfig, sim_config_from_json
from fwflock.nets import Actor
from fwflock.train.checkpoint import CheckpointError
from fwflock.train.settings import Settings, net_config_from_json

POLICY_FORMAT = "fwflock-policy-1"


@dataclasses.dataclass
class Policy:
    """A loaded actor with the configs it expects and what is known of its training."""

    actor: Actor
    net: NetConfig
    sim: SimConfig
    reward: RewardConfig
    info: dict[str, Any]
    source: Path

    @property
    def name(self) -> str:
        """A short name for titles and tables: ``semp (shipped)``, a run's name, or the file's stem."""
        src = self.source.resolve()
        if src.parent == SHIPPED.resolve():
            return f"{src.stem} (shipped)"
        if src.name == "actor.safetensors":
            return src.parent.name  # semp__seed0
        if src.parent.name == SNAPSHOTS:
            return f"{run_folder(src).name} {src.stem.removeprefix('actor_')}"
        return src.stem


SNAPSHOTS = "snapshots"
"""The folder of a run's kept actors, ``RUN/snapshots/actor_ep<E>.safetensors`` (``TrainConfig.snapshot_every``)."""


def run_folder(weights: Path) -> Path:
    """The run folder an actor file belongs to: its own folder, or the run above ``snapshots/``."""
    return weights.parent.parent if weights.parent.name == SNAPSHOTS else weights.parent


def save_policy(
    path: str | Path,
    weights: dict[str, torch.Tensor],
    net: NetConfig,
    sim: SimConfig,
    reward: RewardConfig,
    info: dict[str, Any],
) -> Path:
    """Write a self-contained policy file (atomically) and return its path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    meta = {
        "format": POLICY_FORMAT,
        "net": json.dumps(dataclasses.asdict(net)),
        "sim": json.dumps(dataclasses.asdict(sim)),
        "reward": json.dumps(dataclasses.asdict(reward)),
        "info": json.dumps(info),
    }
    tmp = path.with_name(path.name + ".tmp")
    save_file({k: v.detach().cpu().contiguous() for k, v in weights.items()}, str(tmp), metadata=meta)
    tmp.replace(path)
    return path


def _run_files(path: Path) -> tuple[Path, Path | None]:
    """(weights file, the run's config.json or None for a policy file)."""
    if path.is_dir():
        if (path / "actor.safetensors").exists():
            return path / "actor.safetensors", path / "config.json"
        runs = sorted(p.parent for p in path.glob("*/actor.safetensors"))
        if len(runs) != 1:
            found = ", ".join(p.name for p in runs) or "none"
            raise CheckpointError(f"{path} must hold one run's actor.safetensors (found runs: {found}); name the run")
        return runs[0] / "actor.safetensors", runs[0] / "config.json"
    if not path.exists():
        raise CheckpointError(f"no policy or run at {path}")
    side = run_folder(path) / "config.json"
    return path, side if side.exists() else None


def load_policy(path: str | Path, device: str = "cpu") -> Policy:
    """Load a policy file or a training run's actor (see the module docstring)."""
    if not isinstance(path, (str, Path)):
        raise ConfigError(f"a policy is a file path, a run folder or a shipped name (got {path!r})")
    path = resolve(path)
    weights_path, config_path = _run_files(path)
    try:
        with safe_open(str(weights_path), framework="pt", device=device) as fh:
            meta = fh.metadata() or {}
            weights = {k: fh.get_tensor(k) for k in fh.keys()}  # noqa: SIM118 (safe_open is not a dict)
    except (SafetensorError, OSError, ValueError) as e:
        raise CheckpointError(f"{weights_path} is not a readable safetensors file ({e})") from e
    for k, v in weights.items():
        if v.is_floating_point() and not bool(torch.isfinite(v).all()):
            raise CheckpointError(f"{weights_path} holds non-finite weights in {k}: not a usable policy")
    try:
        if meta.get("format") == POLICY_FORMAT:
            net = net_config_from_json(json.loads(meta["net"]))
            sim = sim_config_from_json(json.loads(meta["sim"]))
            reward = RewardConfig(**json.loads(meta["reward"]))
            info = json.loads(meta.get("info", "{}"))
        elif config_path is not None and config_path.exists():
            st = Settings.from_json(json.loads(config_path.read_text()))
            net = dataclasses.replace(st.net, embedding=meta.get("embedding", st.embeddings[0]))
            sim, reward = st.sim, st.reward
            info = {
                "run": str(weights_path.parent),
                "preset": st.preset,
                "seed": meta.get("seed"),
                "episodes": int(meta["episode"]) if "episode" in meta else None,
            }
        else:
            raise CheckpointError(f"{weights_path} has no policy metadata and no config.json beside it")
    except (KeyError, TypeError, json.JSONDecodeError) as e:
        raise CheckpointError(f"{weights_path}: unreadable policy metadata ({e})") from e
    actor = Actor(net, sim, reward).to(device)
    try:
        actor.load_state_dict(weights)
    except RuntimeError as e:
        raise CheckpointError(f"{weights_path} does not fit a {net.embedding} actor ({str(e).splitlines()[0]})") from e
    actor.eval()
    return Policy(actor, net, sim, reward, info, weights_path)


SHIPPED = Path(__file__).resolve().parent.parent / "policies"
"""Trained policies that come with the package (``--checkpoint semp`` finds ``policies/semp.safetensors``)."""


def resolve(path_or_name: str | Path) -> Path:
    """A path as given, or the shipped policy of that name when no such path exists."""
    p = Path(path_or_name)
    if not p.exists() and (SHIPPED / f"{path_or_name}.safetensors").exists():
        return SHIPPED / f"{path_or_name}.safetensors"
    return p
