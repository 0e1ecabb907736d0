"""Leader models. The paper's leader is flown by a human; in simulation it draws random commands.

A leader turns the flock's current state into the leader's setpoints (phi_d, v_d) once per
decision step. Add a new one in one file with :func:`register_leader`; the flock looks leaders up
by name (``ScenarioConfig.leader``).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import torch
from torch import Tensor

from fwflock.config import ConfigError
from fwflock.registry import Registry
from fwflock.sim.kinematics import V, action_to_setpoint

if TYPE_CHECKING:
    from fwflock.sim.flock import Flock

LEADERS: Registry[Leader] = Registry("leader")


def register_leader(name: str) -> Callable[[type[Leader]], type[Leader]]:
    """Class decorator that makes a leader available under ``name``."""
    return LEADERS.register(name)


def make_leader(name: str, **kwargs) -> Leader:
    """Build a registered leader by name."""
    return LEADERS.lookup(name, "leader")(**kwargs)


class Leader:
    """Base class. Subclasses implement :meth:`setpoints`."""

    def reset(self, flock: Flock, mask: Tensor) -> None:
        """Called when the flocks in ``mask`` ([B] bool) start a new episode."""

    def setpoints(self, flock: Flock) -> Tensor:
        """Return the leader's setpoints ``[B, 2]`` (phi_d, v_d) for the coming decision step."""
        raise NotImplementedError


@register_leader("random")
class RandomLeader(Leader):
    """The paper's simulated operator: a uniform action from the followers' action space at every
    step, turned into setpoints by eqs. (4)-(5) (Sec. IV-B)."""

    def setpoints(self, flock: Flock) -> Tensor:
        b = flock.batch_size
        u = torch.rand(b, 2, generator=flock.generator, device=flock.device, dtype=flock.dtype)
        bound = flock.action_high  # [2]
        action = (2.0 * u - 1.0) * bound  # uniform in [-bound, bound]
        return action_to_setpoint(flock.leader_state, action, flock.sim_cfg)


@register_leader("straight")
class StraightLeader(Leader):
    """Holds wings level at a fixed airspeed (or its initial airspeed when ``speed`` is None)."""

    def __init__(self, speed: float | None = None) -> None:
        self.speed = speed
        self._v: Tensor | None = None

    def reset(self, flock: Flock, mask: Tensor) -> None:
        v0 = flock.leader_state[:, V]
        if self.speed is not None:
            v0 = torch.full_like(v0, self.speed)
        self._v = v0.clone() if self._v is None or self._v.shape != v0.shape else torch.where(mask, v0, self._v)

    def setpoints(self, flock: Flock) -> Tensor:
        assert self._v is not None, "reset() first"
        phi_d = torch.zeros_like(self._v)
        return torch.stack((phi_d, self._v), dim=-1)


@register_leader("schedule")
class ScheduleLeader(Leader):
    """A pre-planned path: a piecewise-constant roll-setpoint schedule and an airspeed setpoint.

    Args:
        roll: ``[(start_step, phi_d [rad]), ...]``, sorted by step; the first entry should start at 0.
        speed: airspeed setpoint [m/s] held throughout, unless ``speed_change_every`` is set.
        speed_change_every: every this many steps draw a new airspeed setpoint uniformly from
            [v_min, v_max] (the paper's leader "changed its velocity randomly", Sec. IV-C).
    """

    def __init__(
        self,
        roll: Sequence[tuple[int, float]] = ((0, 0.0),),
        speed: float = 15.0,
        speed_change_every: int | None = None,
    ) -> None:
        steps = [int(s) for s, _ in roll]
        if not steps or steps != sorted(steps) or steps[0] != 0:
            raise ConfigError("ScheduleLeader.roll must be sorted by step and start at step 0")
        if speed_change_every is not None and speed_change_every < 1:
            raise ConfigError(f"ScheduleLeader.speed_change_every must be >= 1 (got {speed_change_every})")
        self.roll = [(int(s), float(r)) for s, r in roll]
        self.speed = float(speed)
        self.speed_change_every = speed_change_every
        self._v: Tensor | None = None

    def reset(self, flock: Flock, mask: Tensor) -> None:
        v0 = torch.full((flock.batch_size,), self.speed, device=flock.device, dtype=flock.dtype)
        self._v = v0 if self._v is None or self._v.shape != v0.shape else torch.where(mask, v0, self._v)

    def setpoints(self, flock: Flock) -> Tensor:
        assert self._v is not None, "reset() first"
        cfg = flock.sim_cfg
        t = flock.t  # [B]
        starts = torch.tensor([s for s, _ in self.roll], device=flock.device)
        values = torch.tensor([r for _, r in self.roll], device=flock.device, dtype=flock.dtype)
        seg = torch.searchsorted(starts, t, right=True) - 1  # [B] index of the active segment
        phi_d = values[seg].clamp(-cfg.roll_bound, cfg.roll_bound)
        if self.speed_change_every is not None:
            change = (t % self.speed_change_every == 0) & (t > 0)
            u = torch.rand(flock.batch_size, generator=flock.generator, device=flock.device, dtype=flock.dtype)
            self._v = torch.where(change, cfg.v_min + (cfg.v_max - cfg.v_min) * u, self._v)
        return torch.stack((phi_d, self._v.clamp(cfg.v_min, cfg.v_max)), dim=-1)


__all__ = ["LEADERS", "Leader", "RandomLeader", "ScheduleLeader", "StraightLeader", "make_leader", "register_leader"]
