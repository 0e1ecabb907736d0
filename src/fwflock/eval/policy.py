"""Load a trained actor for evaluation, and write self-contained policy files.

A *policy file* is one safetensors file: the actor's weights plus, in the file's metadata, the
configs it was built with (``net``, ``sim``, ``reward`` as JSON) and free-form ``info`` (how it
was trained). It needs nothing else to run. :func:`load_policy` also accepts a training run: a run
folder (``RUN_DIR/semp__seed0``), its ``actor.safetensors``, or a training output folder holding
exactly one run; the configs then come from the run's ``config.json``.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError, safe_open
from safetensors.torch import save_file

from fwflock.config import ConfigError, NetConfig, RewardConfig, SimConfig, sim_config_from_json
from fwflock.nets import Actor
from fwflock.train.checkpoint import CheckpointError
from fwflock.train.settings import Settings, net_config_from_json, preset_train, train_config_from_json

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


def follower_actor(checkpoint: str | Path, onnx_path: str | Path | None = None):
    """``(actor, sim, reward, name)`` for flying followers one at a time (``fwflock highfi``, ``gcs``).

    ``actor(s_e [1, 9], s_o [1, J, 5], mask [1, J]) -> [1, 2]`` is a policy on PyTorch, or on ONNX
    Runtime when ``onnx_path`` is given (exported there), or, with ``checkpoint="rule"``, the
    rule-based reference controller. ``sim`` and ``reward`` are the configs it was trained with.
    """
    if str(checkpoint) == "rule":
        from fwflock.eval.rule import rule_controller
        from fwflock.mdp.observation import Observation

        sim, reward = SimConfig(), RewardConfig()
        rule = rule_controller(sim, reward)

        def act(s_e, s_o, mask):  # one follower's view -> the controller's batched interface
            obs = Observation(s_e[None], s_o[None], mask[None], torch.ones(1, s_e.shape[0], dtype=torch.bool))
            return rule(obs)[0]

        return act, sim, reward, "rule controller"
    pol = load_policy(checkpoint)
    if onnx_path is None:
        return pol.actor, pol.sim, pol.reward, pol.name
    from fwflock.deploy import OnnxActor, export_onnx

    return OnnxActor(export_onnx(pol.actor, onnx_path)), pol.sim, pol.reward, f"{pol.name} (ONNX)"


def decide_each(actor, obs, high: torch.Tensor) -> torch.Tensor:
    """``[1, N, 2]`` actions of flock 0's followers, each from its own view alone (decentralized).

    ``actor`` is one from :func:`follower_actor`; each active follower's action is clipped into the
    box ``[-high, high]``; inactive slots get 0. A non-finite action stops with the follower named.
    """
    from fwflock.mdp.observation import unpad

    acts = torch.zeros(1, obs.ego_mask.shape[1], 2)
    for i, (s_e, s_o) in unpad(obs).items():  # one follower at a time, from what it observes
        with torch.no_grad():
            a = actor(s_e[None], s_o[None], torch.ones(1, s_o.shape[0], dtype=torch.bool))[0]
        if not bool(torch.isfinite(a).all()):
            raise RuntimeError(f"the controller gave follower {i} a non-finite action {a.tolist()}")
        acts[0, i] = torch.maximum(torch.minimum(a, high), -high)
    return acts


def _machine() -> str:
    import platform

    try:
        lines = Path("/proc/cpuinfo").read_text().splitlines()
        names = [ln.split(":", 1)[1].strip() for ln in lines if ln.startswith("model name")]
    except OSError:
        names = []
    cpu = f"{names[0]} x{len(names)}" if names else platform.processor() or platform.machine()
    return f"{cpu}, {platform.system()} {platform.release()}"


def package_run(run: str | Path, out: str | Path) -> Path:
    """Write a training run's actor as a self-contained policy file, with how far it was trained."""
    import csv

    pol = load_policy(run)
    run_dir = run_folder(pol.source)
    cfg = json.loads((run_dir / "config.json").read_text())
    metrics = run_dir / "metrics.csv"
    if not metrics.is_file():
        raise CheckpointError(f"{metrics} is missing: package-policy takes the run's training record from it")
    with open(metrics, newline="") as fh:
        rows = list(csv.DictReader(fh))
    done = pol.info.get("episodes")  # the weights' episode; a run still going has logged past it
    logged = [r for r in rows if done is None or int(r["episode"]) <= done]
    if not logged:
        raise CheckpointError(f"{metrics} has no logged episode up to the actor's episode {done}: nothing to package")
    last = logged[-1]
    info = {
        **pol.info,
        "run": run_dir.name,
        "episodes_planned": cfg["train"]["episodes"],
        "train_wall_s": round(float(last["charts/wall_s"]), 1),
        "final_avg_reward_100ep": float(last["charts/avg_reward"]),
        "final_collision_rate_100ep": float(last["charts/collision_rate"]),
        "train": cfg["train"],
        "scenario": cfg["scenario"],
        "trained_with": [f"{e}__seed{sd}" for e in cfg["embeddings"] for sd in cfg["seeds"]],
        "torch": cfg.get("torch"),
        "machine": _machine(),
    }
    return save_policy(out, pol.actor.state_dict(), pol.net, pol.sim, pol.reward, info)


# Fields of TrainConfig that say how a run was executed or logged, not what it learned.
_NOT_SETTINGS = (
    "episodes",
    "compile",
    "threads",
    "flush_denormal",
    "log_every",
    "checkpoint_every",
    "snapshot_every",
)


def _changed(info: dict) -> str:
    """The training settings in ``info`` that differ from its preset's, as ``key=value`` (or "none")."""
    saved, preset = info.get("train"), preset_train(info.get("preset", ""))
    if not saved or preset is None:
        return "unknown"
    train, ref = dataclasses.asdict(train_config_from_json(saved)), dataclasses.asdict(preset)
    diff = [f"{k}={train[k]}" for k in ref if k not in _NOT_SETTINGS and train[k] != ref[k]]
    return ", ".join(diff) or "none"


def _scenario(info: dict) -> str:
    """The training leader and squad sizes in ``info`` (files packaged before they were recorded: the
    paper's random leader and n = 3..10, the only setting there was)."""
    sc = info.get("scenario") or {"leader": "random", "min_followers": 3, "max_followers": 10}
    leader = sc["leader"]
    if leader == "mixture":
        leader = " + ".join(f"{w:g} {n}" for n, w in sc["leader_mixture"])
    return f"{leader}, n = {sc['min_followers']}..{sc['max_followers']}"


def write_model_card(folder: str | Path = SHIPPED) -> Path:
    """(Re)write ``MODEL_CARD.md`` in ``folder`` from the training info of every policy file there."""
    folder = Path(folder)
    lines = [
        "# Shipped policies",
        "",
        "Each file is one actor (safetensors, no pickle) with the configs it was built with and how it was",
        "trained in its metadata; load one with `fwflock evaluate --checkpoint NAME` or",
        "`fwflock.eval.policy.load_policy(NAME)`. This card is generated by `fwflock package-policy` from",
        "that metadata. A policy trained for fewer episodes than planned is a *partial* run of the",
        "preset named: its numbers are not the paper's converged result.",
        "",
        "| file | embedding | preset | changed from the preset | training leader, squad | s_6^e, s_9^e | seed "
        "| episodes trained / planned | wall time | G_Avg, last 100 episodes | collision rate, last 100 episodes "
        "| runs in the same process | machine | torch |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for path in sorted(folder.glob("*.safetensors")):
        pol = load_policy(path)
        i = pol.info
        done, planned = i.get("episodes"), i.get("episodes_planned")
        share = f" ({100 * done / planned:.1f}%)" if done and planned else ""
        lines.append(
            f"| {path.name} | {pol.net.embedding} | {i.get('preset')} | {_changed(i)} | {_scenario(i)} "
            f"| {pol.sim.leader_setpoint_obs} | {i.get('seed')} "
            f"| {done} / {planned}{share} "
            f"| {i.get('train_wall_s', 0) / 3600:.2f} h | {i.get('final_avg_reward_100ep', math.nan):.1f} "
            f"| {i.get('final_collision_rate_100ep', math.nan):.3f}% | {', '.join(i.get('trained_with', []))} "
            f"| {i.get('machine')} | {i.get('torch')} |"
        )
    lines += [
        "",
        "Training settings are the preset named (`paper`: Sec. IV-A and Table I; see docs/training.md) with the",
        "changes listed; the full settings are in each file's `info.train` metadata. The s_6^e, s_9^e",
        "column is the leader setpoints the policy was trained to see (`SimConfig.leader_setpoint_obs`):",
        "`coming` (the paper's: the setpoints about to be flown) or `flown` (those of the step just ended);",
        "every command flies each policy with its own. Runs",
        "trained in one process share its wall time (they step in lockstep), and every run here shared",
        "the 2-core machine with other jobs, so wall times are not speed measurements.",
        "",
    ]
    card = folder / "MODEL_CARD.md"
    card.write_text("\n".join(lines))
    return card
