"""Fly followers one at a time, each from its own view: the adapters ``fwflock highfi`` and
``fwflock gcs`` share (a policy on PyTorch or ONNX Runtime, or the rule controller)."""

from __future__ import annotations

from pathlib import Path

import torch

from fwflock.config import RewardConfig, SimConfig
from fwflock.eval.policy import load_policy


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
