"""The batched flocking MDP: B flocks stepped in lockstep, observations and rewards for every follower."""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import Tensor

from fwflock.compiling import compile_static
from fwflock.config import RewardConfig, ScenarioConfig, SimConfig
from fwflock.mdp.observation import Observation, observe
from fwflock.mdp.reward import Reward, compute_reward
from fwflock.sim.flock import Flock, Membership, membership
from fwflock.sim.leaders import Leader


class StepResult(NamedTuple):
    """What :meth:`FlockEnv.step` returns. Masks are ``[B, N]`` bool unless noted."""

    obs: Observation
    """Observations of the squad as it is now, for the next decision."""
    reward: Reward
    """Reward of the transition (eqs. 6-8, computed on s'), for the followers that acted."""
    next_obs: Observation
    """s' as seen by the followers that acted; the same object as ``obs`` unless the squad changed."""
    acted: Tensor
    """Followers that chose this step's actions: store ``(s, a, r, s')`` for these."""
    joined: Tensor
    """Followers that joined at the end of this step (no transition yet)."""
    left: Tensor
    """Followers that left at the end of this step (``next_obs`` is their last state)."""
    truncated: Tensor
    """``[B]`` bool: the flock reached ``max_steps``; call :meth:`FlockEnv.reset` on it."""


class Transition(NamedTuple):
    """What :attr:`FlockEnv.physics_fn` computes for one decision step, before it is installed."""

    state: Tensor
    """``[B, 1+N, 6]`` UAV states after the step (joining followers not yet spawned)."""
    setpoint: Tensor
    """``[B, 1+N, 2]`` setpoints flown during the step."""
    t: Tensor
    """``[B]`` decision steps since reset, after the step."""
    active: Tensor
    """``[B, N]`` the squad after the step."""
    changed: Tensor
    """``[2]`` bool: whether any follower joined, and whether any joined or left."""


class FlockEnv:
    """Leader-follower flocking with collision avoidance for a dynamic squad (paper, Sec. II).

    ===========  ===========================================================================
    Agents       up to N = ``max_followers`` follower slots per flock; ``active`` says who flies
    Observation  s^e ``[B, N, 9]`` (eq. 2) and s^o ``[B, N, N-1, 5]`` + mask (eq. 3)
    Action       ``[B, N, 2]`` (a_r in [-pi/18, pi/18] rad, a_v in [-1, 1] m/s), eqs. (4)-(5)
    Reward       ``[B, N]`` r = r_l + sum_j r_c^j, eqs. (6)-(8), on the state after the action
    Start        leader at the origin, followers 100-150 m away (:func:`~fwflock.sim.spawn_followers`)
    Episode end  truncation after ``max_steps`` decision steps; no termination
    ===========  ===========================================================================

    The leader is a :class:`~fwflock.sim.Leader` (random commands by default). All randomness
    comes from the environment's own generator (``seed``).

    Args:
        batch_size: number of independent flocks B.
        sim: kinematics config.
        scenario: squad and episode config.
        reward: reward config.
        leader: leader instance (default from ``scenario.leader``).
        device: torch device.
        seed: generator seed.
        compile: ``torch.compile`` the hot path (kinematics, observation, reward).
    """

    def __init__(
        self,
        batch_size: int = 1,
        sim: SimConfig | None = None,
        scenario: ScenarioConfig | None = None,
        reward: RewardConfig | None = None,
        leader: Leader | None = None,
        device: str | torch.device = "cpu",
        seed: int | None = None,
        compile: bool = False,
    ) -> None:
        self.flock = Flock(batch_size, sim, scenario, leader, device=device, seed=seed, compile=compile)
        self.reward_cfg = reward or RewardConfig()
        cfg = self.reward_cfg  # fixed for the env's life: the compiled reward is not guarded on it

        flock = self.flock

        def physics(
            state: Tensor,
            setpoint: Tensor,
            actions: Tensor,
            active: Tensor,
            sp_leader: Tensor,
            eta: Tensor,
            t: Tensor,
            join_step: Tensor,
            leave_step: Tensor,
            dyn: Tensor | None = None,
        ) -> Transition:
            state, setpoint = flock._advance_impl(state, setpoint, actions, active, sp_leader, eta, dyn)
            t = t + 1
            now = membership(t, join_step, leave_step)
            changed = torch.stack(((now & ~active).any(), (now != active).any()))  # [joined, joined or left]
            return Transition(state, setpoint, t, now, changed)

        def outcome(leader: Tensor, command: Tensor, followers: Tensor, acted: Tensor) -> tuple[Observation, Reward]:
            next_obs = observe(leader, command, followers, acted)  # s' of those who acted
            return next_obs, compute_reward(next_obs, cfg)  # eqs. (6)-(8) on s'

        self.physics_fn = physics
        """The step's physics and squad update (eqs. 1, 4-5) as one pure function of tensors."""
        self.outcome_fn = outcome
        """s' and its reward (eqs. 2-3, 6-8) from the installed state, as one pure function of tensors."""
        self._physics = compile_static(physics) if compile else physics
        self._outcome = compile_static(outcome) if compile else outcome
        self._observe = compile_static(observe) if compile else observe
        self._obs: Observation | None = None

    @property
    def batch_size(self) -> int:
        return self.flock.batch_size

    @property
    def n_slots(self) -> int:
        return self.flock.n_slots

    @property
    def active(self) -> Tensor:
        """``[B, N]`` bool active followers."""
        return self.flock.active

    def seed(self, seed: int | None) -> None:
        self.flock.seed(seed)

    def observe(self, active: Tensor | None = None) -> Observation:
        """Observations of the current state for the given (default: current) squad."""
        f = self.flock
        return self._observe(f.leader_state, f.leader_command, f.follower_state, f.active if active is None else active)

    def reset(
        self,
        mask: Tensor | None = None,
        n_followers: int | Tensor | None = None,
        join_step: Tensor | None = None,
        leave_step: Tensor | None = None,
    ) -> Observation:
        """Reset the flocks in ``mask`` (all by default); see :meth:`fwflock.sim.Flock.reset`."""
        self.flock.reset(mask, n_followers=n_followers, join_step=join_step, leave_step=leave_step)
        self._obs = self.observe()
        return self._obs

    def step(self, actions: Tensor) -> StepResult:
        """Apply ``[B, N, 2]`` follower actions and advance every flock one decision step."""
        if self._obs is None:
            raise RuntimeError("call reset() before step()")
        f = self.flock
        actions = f.check_actions(actions)
        sp_l, eta = f.draw()
        tr = self._physics(f.state, f.setpoint, actions, f.active, sp_l, eta, f.t, f.join_step, f.leave_step, f.dyn)
        change, changed = self.install(tr)
        next_obs, reward = self._outcome(f.leader_state, f.leader_command, f.follower_state, change.acted)
        return self.result(next_obs, reward, change, changed)

    def install(self, tr: Transition) -> tuple[Membership, bool]:
        """Install a :class:`Transition` computed from the current state (by :attr:`physics_fn`).

        Spawns the followers that joined and sets the leader command they observe next. Returns the
        squad changes and whether the squad changed at all.
        """
        joined_any, changed = tr.changed.tolist()  # the step's one device sync
        return self.flock.commit(tr.state, tr.setpoint, tr.t, tr.active, joined_any), changed

    def result(self, next_obs: Observation, reward: Reward, change: Membership, changed: bool) -> StepResult:
        """The :class:`StepResult` of an installed step, given s' and its reward (:attr:`outcome_fn`)."""
        obs = self.observe() if changed else next_obs
        self._obs = obs
        return StepResult(
            obs=obs,
            reward=reward,
            next_obs=next_obs,
            acted=change.acted,
            joined=change.joined,
            left=change.left,
            truncated=self.flock.t >= self.flock.scenario_cfg.max_steps,
        )
