"""PettingZoo ``ParallelEnv`` for one flock: agents are the followers, and they may join and leave."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, ClassVar

import numpy as np
import torch
from gymnasium import spaces
from pettingzoo import ParallelEnv

from fwflock.config import ConfigError, split_overrides
from fwflock.mdp.env import FlockEnv
from fwflock.mdp.observation import S_E_DIM, S_O_DIM, Observation
from fwflock.sim.flock import NEVER

_ObsDict = dict[str, dict[str, np.ndarray]]  # agent -> {"s_e", "s_o", "s_o_mask"}
_InfoDict = dict[str, dict[str, Any]]  # agent -> info


class FlockParallelEnv(ParallelEnv):
    """One flock as a PettingZoo parallel environment.

    Agents are ``follower_0 .. follower_{N-1}``; ``agents`` lists those in the squad now, so it
    grows when followers join and shrinks when they leave (a follower that left is truncated and
    never comes back). Each observation is a dict:

    - ``s_e``: ``float32 [9]``, eq. (2);
    - ``s_o``: ``float32 [N-1, 5]``, eq. (3), padded with zeros;
    - ``s_o_mask``: ``int8 [N-1]``, 1 where the row of ``s_o`` is a follower in the squad.

    Actions are ``float32 [2]``: (a_r, a_v) in the box of eqs. (4)-(5). Rewards are eq. (8).
    ``infos`` carry ``rho``, ``min_gap`` and ``collided``.

    Args:
        n_followers: number of follower slots N.
        seed: seed for the first reset (later resets continue the stream unless reseeded).
        join_steps: per slot, the step at which it joins (default: all at 0). ``None`` entries never join.
        leave_steps: per slot, the step at which it leaves (default: never).
        **overrides: fields of SimConfig, ScenarioConfig or RewardConfig, e.g. ``max_steps=200``.
    """

    metadata: ClassVar[dict[str, Any]] = {"name": "fwflock_v0", "render_modes": [], "is_parallelizable": True}

    def __init__(
        self,
        n_followers: int = 4,
        seed: int | None = 0,
        join_steps: Sequence[int | None] | None = None,
        leave_steps: Sequence[int | None] | None = None,
        **overrides: Any,
    ) -> None:
        if not isinstance(n_followers, int) or n_followers < 1:
            raise ConfigError(f"n_followers must be an integer >= 1 (got {n_followers!r})")
        overrides = {"min_followers": 1, "max_followers": n_followers, **overrides}
        sim, scenario, reward = split_overrides(overrides)
        if scenario.max_followers != n_followers:
            raise ConfigError("max_followers cannot be overridden here; use n_followers")
        self._join = self._schedule("join_steps", join_steps, n_followers, default=0)
        self._leave = self._schedule("leave_steps", leave_steps, n_followers, default=NEVER)
        self.core = FlockEnv(1, sim, scenario, reward, seed=seed)
        self._seed = seed
        self.possible_agents = [f"follower_{i}" for i in range(n_followers)]
        self.agents: list[str] = []
        high = np.array([sim.max_roll_action, sim.max_speed_action], dtype=np.float32)
        self._action_space = spaces.Box(-high, high, dtype=np.float32)
        self._observation_space = spaces.Dict(
            {
                "s_e": spaces.Box(-np.inf, np.inf, (S_E_DIM,), np.float32),
                "s_o": spaces.Box(-np.inf, np.inf, (n_followers - 1, S_O_DIM), np.float32),
                "s_o_mask": spaces.Box(0, 1, (n_followers - 1,), np.int8),
            }
        )

    @staticmethod
    def _schedule(name: str, steps: Sequence[int | None] | None, n: int, default: int) -> torch.Tensor:
        if steps is None:
            return torch.full((n,), default, dtype=torch.long)
        if len(steps) != n:
            raise ConfigError(f"{name} must list one step per follower slot ({n}) (got {len(steps)})")
        vals = [NEVER if s is None else int(s) for s in steps]
        if any(v < 0 for v in vals):
            raise ConfigError(f"{name} must be >= 0 (got {list(steps)})")
        return torch.tensor(vals, dtype=torch.long)

    def observation_space(self, agent: str) -> spaces.Space[Any]:
        return self._observation_space

    def action_space(self, agent: str) -> spaces.Space[Any]:
        return self._action_space

    # --- conversions ---------------------------------------------------------------------------
    def _slot(self, agent: str) -> int:
        return self.possible_agents.index(agent)

    def _obs_dict(self, obs: Observation) -> _ObsDict:
        s_e = obs.s_e[0].numpy().astype(np.float32)
        s_o = obs.s_o[0].numpy().astype(np.float32)
        mask = obs.s_o_mask[0].numpy().astype(np.int8)
        return {
            a: {"s_e": s_e[i], "s_o": s_o[i], "s_o_mask": mask[i]}
            for i, a in enumerate(self.possible_agents)
            if bool(obs.ego_mask[0, i])
        }

    def _live(self) -> list[str]:
        act = self.core.active[0].tolist()
        return [a for a, on in zip(self.possible_agents, act) if on]

    # --- API -----------------------------------------------------------------------------------
    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[_ObsDict, _InfoDict]:
        if seed is not None:
            self.core.seed(seed)
        elif self._seed is not None:
            self.core.seed(self._seed)
            self._seed = None  # later seedless resets continue the stream
        obs = self.core.reset(join_step=self._join[None], leave_step=self._leave[None])
        self.agents = self._live()
        return self._obs_dict(obs), {a: {} for a in self.agents}

    def step(
        self, actions: dict[str, np.ndarray]
    ) -> tuple[_ObsDict, dict[str, float], dict[str, bool], dict[str, bool], _InfoDict]:
        n = len(self.possible_agents)
        act = torch.zeros(1, n, 2)
        for agent, action in actions.items():
            if agent not in self.agents:
                raise ValueError(f"action given for {agent!r}, which is not in the squad now")
            act[0, self._slot(agent)] = torch.as_tensor(np.asarray(action, dtype=np.float32).reshape(2))
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ValueError(f"actions missing for {missing}")
        res = self.core.step(act)
        truncated_all = bool(res.truncated[0])
        acted = res.acted[0].tolist()
        left = res.left[0].tolist()
        out_obs = self._obs_dict(res.obs)
        final = self._obs_dict(res.next_obs)
        rew: dict[str, float] = {}
        term: dict[str, bool] = {}
        trunc: dict[str, bool] = {}
        info: _InfoDict = {}
        for i, a in enumerate(self.possible_agents):
            joined = bool(res.joined[0, i])
            if not (acted[i] or joined):
                continue
            if acted[i]:
                rew[a] = float(res.reward.total[0, i])
                info[a] = {
                    "rho": float(res.reward.rho[0, i]),
                    "min_gap": float(res.reward.min_gap[0, i]),
                    "collided": bool(res.reward.collided[0, i]),
                }
            else:
                rew[a], info[a] = 0.0, {}
            term[a] = False
            trunc[a] = truncated_all or left[i]
            if a not in out_obs:  # it left: its last observation is s' (it acted, so next_obs has it)
                out_obs[a] = final[a]
        self.agents = [] if truncated_all else self._live()
        return out_obs, rew, term, trunc, info

    def render(self) -> None:
        return None

    def close(self) -> None:
        return None


def make_parallel_env(n_followers: int = 4, seed: int | None = 0, **overrides: Any) -> FlockParallelEnv:
    """Build a one-flock PettingZoo ParallelEnv (see :class:`FlockParallelEnv`)."""
    return FlockParallelEnv(n_followers=n_followers, seed=seed, **overrides)
