"""Leader models. The paper's leader is flown by a human; in simulation it draws random commands.

A leader turns the flock's current state into the leader's setpoints (phi_d, v_d) once per
decision step. Add a new one in one file with :func:`register_leader`; the flock looks leaders up
by name (``ScenarioConfig.leader``) and builds them with :meth:`Leader.from_config`.

Besides the paper's ``random`` leader there are

- ``path``: a random pre-planned path per episode (constant-roll segments, straight legs, speed
  changes; ``ScenarioConfig.path_*``), what the paper's HIL leader and an operator fly;
- ``mixture``: one of ``ScenarioConfig.leader_mixture`` per episode, drawn by weight;
- the leader suite (:data:`LEADER_SUITE`): fixed named paths for evaluation.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import torch
from torch import Tensor

from fwflock.config import ConfigError, HighFiConfig, ScenarioConfig, SimConfig
from fwflock.registry import Registry
from fwflock.sim.kinematics import V, action_to_setpoint

if TYPE_CHECKING:
    from fwflock.sim.flock import Flock

LEADERS: Registry[Leader] = Registry("leader")


def register_leader(name: str) -> Callable[[type[Leader]], type[Leader]]:
    """Class decorator that makes a leader available under ``name``."""
    return LEADERS.register(name)


def make_leader(
    name: str,
    scenario: ScenarioConfig | None = None,
    sim: SimConfig | None = None,
    field: str = "ScenarioConfig.leader",
    **kwargs: Any,
) -> Leader:
    """Build a registered leader by name: from ``kwargs`` if given, else from the configs."""
    cls = LEADERS.lookup(name, field)
    if kwargs:
        return cls(**kwargs)
    return cls.from_config(scenario or ScenarioConfig(), sim or SimConfig())


class Leader:
    """Base class. Subclasses implement :meth:`setpoints`."""

    @classmethod
    def from_config(cls, scenario: ScenarioConfig, sim: SimConfig) -> Leader:
        """The leader as ``ScenarioConfig.leader`` names it (default: built with no arguments)."""
        return cls()

    def reset(self, flock: Flock, mask: Tensor) -> None:
        """Called when the flocks in ``mask`` ([B] bool) start a new episode."""

    def setpoints(self, flock: Flock) -> Tensor:
        """Return the leader's setpoints ``[B, 2]`` (phi_d, v_d) for the coming decision step.

        It may be called for every flock while only some of them need a new command (the flock
        keeps the others), so it must not change state that later steps read.
        """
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


class TableLeader(Leader):
    """Piecewise-constant setpoints, looked up by step in per-flock tables drawn at each reset.

    Subclasses implement :meth:`tables`. The lookup is a pure function of the flock's step, so a
    path is the same however often :meth:`setpoints` is called.
    """

    def __init__(self) -> None:
        self._tab: tuple[Tensor, Tensor, Tensor, Tensor] | None = None

    def tables(self, flock: Flock) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """``(roll_start [B, S] long, roll [B, S] rad, speed_start [B, K] long, speed [B, K] m/s)``.

        Each start row is sorted and begins at step 0; entry k holds from its start to the next.
        """
        raise NotImplementedError

    def reset(self, flock: Flock, mask: Tensor) -> None:
        new = tuple(x.contiguous() for x in self.tables(flock))
        old = self._tab
        if old is None or any(a.shape != b.shape for a, b in zip(new, old)):
            self._tab = new  # type: ignore[assignment]
        else:
            self._tab = tuple(torch.where(mask[:, None], a, b) for a, b in zip(new, old))  # type: ignore[assignment]

    def setpoints(self, flock: Flock) -> Tensor:
        assert self._tab is not None, "reset() first"
        roll_start, roll, speed_start, speed = self._tab
        cfg = flock.sim_cfg
        t = flock.t[:, None]  # [B, 1]
        i = (torch.searchsorted(roll_start, t, right=True) - 1).clamp(min=0)
        j = (torch.searchsorted(speed_start, t, right=True) - 1).clamp(min=0)
        phi_d = roll.gather(1, i)[:, 0].clamp(-cfg.roll_bound, cfg.roll_bound)
        v_d = speed.gather(1, j)[:, 0].clamp(cfg.v_min, cfg.v_max)
        return torch.stack((phi_d, v_d), dim=-1)


def _expand(schedule: Sequence[tuple[int, float]], period: int | None, horizon: int) -> list[tuple[int, float]]:
    """A schedule repeated every ``period`` steps (if given) until ``horizon``."""
    if period is None:
        return list(schedule)
    out = []
    for k in range(max(1, math.ceil(horizon / period))):
        out += [(k * period + s, v) for s, v in schedule]
    return out


def _fixed(rows: list[tuple[int, float]], flock: Flock) -> tuple[Tensor, Tensor]:
    """One schedule for every flock: ``(starts [B, S] long, values [B, S])``."""
    b, dev = flock.batch_size, flock.device
    starts = torch.tensor([s for s, _ in rows], dtype=torch.long, device=dev).expand(b, -1)
    values = torch.tensor([v for _, v in rows], dtype=flock.dtype, device=dev).expand(b, -1)
    return starts, values


def _check_schedule(schedule: Sequence[tuple[int, float]], what: str) -> list[tuple[int, float]]:
    steps = [int(s) for s, _ in schedule]
    if not steps or steps != sorted(steps) or steps[0] != 0:
        raise ConfigError(f"{what} must be sorted by step and start at step 0 (got {list(schedule)})")
    return [(int(s), float(v)) for s, v in schedule]


@register_leader("schedule")
class ScheduleLeader(TableLeader):
    """A pre-planned path: a piecewise-constant roll-setpoint schedule and airspeed setpoints.

    Args:
        roll: ``[(start_step, phi_d [rad]), ...]``, sorted by step, starting at step 0.
        speed: airspeed setpoint [m/s], or ``[(start_step, v_d [m/s]), ...]`` like ``roll``.
        speed_change_every: every this many steps draw a new airspeed setpoint uniformly from
            [v_min, v_max] (the paper's leader "changed its velocity randomly", Sec. IV-C); ``speed``
            is the first one, unless ``random_first_speed``.
        period: repeat both schedules every this many steps (None: hold the last entries).
        random_first_speed: draw the first airspeed setpoint too (with ``speed_change_every``).
    """

    def __init__(
        self,
        roll: Sequence[tuple[int, float]] = ((0, 0.0),),
        speed: float | Sequence[tuple[int, float]] = 15.0,
        speed_change_every: int | None = None,
        period: int | None = None,
        random_first_speed: bool = False,
    ) -> None:
        super().__init__()
        self.roll = _check_schedule(roll, "ScheduleLeader.roll")
        if isinstance(speed, (int, float)):
            speed = [(0, float(speed))]
        self.speed = _check_schedule(speed, "ScheduleLeader.speed")
        if speed_change_every is not None and speed_change_every < 1:
            raise ConfigError(f"ScheduleLeader.speed_change_every must be >= 1 (got {speed_change_every})")
        if period is not None and period < 1:
            raise ConfigError(f"ScheduleLeader.period must be >= 1 (got {period})")
        self.speed_change_every = speed_change_every
        self.period = period
        self.random_first_speed = random_first_speed

    def tables(self, flock: Flock) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        horizon = flock.scenario_cfg.max_steps
        roll_start, roll = _fixed(_expand(self.roll, self.period, horizon), flock)
        k = self.speed_change_every
        if k is None:
            speed_start, speed = _fixed(_expand(self.speed, self.period, horizon), flock)
        else:
            cfg, b = flock.sim_cfg, flock.batch_size
            starts = list(range(0, max(horizon, 1), k))
            speed_start = torch.tensor(starts, dtype=torch.long, device=flock.device).expand(b, -1)
            u = torch.rand(b, len(starts), generator=flock.generator, device=flock.device, dtype=flock.dtype)
            speed = cfg.v_min + (cfg.v_max - cfg.v_min) * u
            if not self.random_first_speed:
                speed[:, 0] = self.speed[0][1]
        return roll_start, roll, speed_start, speed


@register_leader("path")
class PathLeader(TableLeader):
    """Random pre-planned paths: a new path per episode, as an operator or a mission plan flies.

    A path is a sequence of segments of ``path_segment_min..path_segment_max`` steps. Each segment is
    a straight leg with probability ``path_straight_prob``, otherwise a constant-roll turn with a
    roll setpoint uniform in [path_min_bank, path_max_bank] and a random sign. With probability
    ``path_speed_change_prob`` a segment starts with a new airspeed setpoint uniform in
    [path_speed_min, path_speed_max]; otherwise it keeps the previous one (the first keeps the
    leader's initial airspeed). All drawn from the flock's generator. Ours.
    """

    def __init__(
        self,
        min_bank: float,
        max_bank: float,
        segment_min: int,
        segment_max: int,
        straight_prob: float,
        speed_change_prob: float,
        speed_min: float,
        speed_max: float,
    ) -> None:
        super().__init__()
        self.min_bank, self.max_bank = min_bank, max_bank
        self.segment_min, self.segment_max = segment_min, segment_max
        self.straight_prob, self.speed_change_prob = straight_prob, speed_change_prob
        self.speed_min, self.speed_max = speed_min, speed_max

    @classmethod
    def from_config(cls, scenario: ScenarioConfig, sim: SimConfig) -> PathLeader:
        c = "ScenarioConfig"
        if scenario.path_max_bank > sim.roll_bound + 1e-12:
            raise ConfigError(
                f"{c}.path_max_bank must be in (0, r_bd={sim.roll_bound:.4f}] rad (SimConfig.roll_bound) "
                f"(got {scenario.path_max_bank!r})"
            )
        for name in ("path_speed_min", "path_speed_max"):
            v = getattr(scenario, name)
            if not sim.v_min <= v <= sim.v_max:
                raise ConfigError(f"{c}.{name} must be in [v_min={sim.v_min}, v_max={sim.v_max}] m/s (got {v!r})")
        return cls(
            scenario.path_min_bank,
            scenario.path_max_bank,
            scenario.path_segment_min,
            scenario.path_segment_max,
            scenario.path_straight_prob,
            scenario.path_speed_change_prob,
            scenario.path_speed_min,
            scenario.path_speed_max,
        )

    def tables(self, flock: Flock) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        b, dev, dt, gen = flock.batch_size, flock.device, flock.dtype, flock.generator
        s = math.ceil(max(flock.scenario_cfg.max_steps, 1) / self.segment_min) + 1  # enough segments
        length = torch.randint(self.segment_min, self.segment_max + 1, (b, s), generator=gen, device=dev)
        start = length.cumsum(1) - length  # [B, S], starts at 0
        u = torch.rand(b, s, 5, generator=gen, device=dev, dtype=dt)
        bank = self.min_bank + (self.max_bank - self.min_bank) * u[..., 0]
        roll = torch.where(u[..., 1] < self.straight_prob, 0.0, torch.where(u[..., 2] < 0.5, bank, -bank))
        new_v = self.speed_min + (self.speed_max - self.speed_min) * u[..., 3]
        change = u[..., 4] < self.speed_change_prob
        k = torch.arange(s, device=dev).expand(b, s)
        last = torch.where(change, k, -1).cummax(1).values  # [B, S] the latest segment that changed speed
        v0 = flock.leader_state[:, V].clamp(self.speed_min, self.speed_max)[:, None]
        speed = torch.where(last >= 0, new_v.gather(1, last.clamp(min=0)), v0)
        return start, roll, start, speed


@register_leader("mixture")
class MixtureLeader(Leader):
    """Per episode, one of several leaders, drawn by weight (``ScenarioConfig.leader_mixture``).

    Every component is reset and asked for setpoints for every flock, so each one's random draws
    do not depend on which flocks picked it; the flock's own pick selects among them.
    """

    def __init__(self, components: Sequence[Leader], weights: Sequence[float]) -> None:
        if len(components) != len(weights) or not components:
            raise ConfigError("MixtureLeader needs one weight per component leader")
        self.components = list(components)
        self.weights = torch.tensor([float(w) for w in weights], dtype=torch.float64)
        self._pick: Tensor | None = None

    @classmethod
    def from_config(cls, scenario: ScenarioConfig, sim: SimConfig) -> MixtureLeader:
        names = [n for n, _ in scenario.leader_mixture]
        if "mixture" in names:
            raise ConfigError("ScenarioConfig.leader_mixture must not contain 'mixture' itself")
        comps = [make_leader(n, scenario, sim, field="ScenarioConfig.leader_mixture") for n in names]
        return cls(comps, [w for _, w in scenario.leader_mixture])

    def reset(self, flock: Flock, mask: Tensor) -> None:
        b = flock.batch_size
        p = self.weights.to(flock.device).expand(b, -1)
        pick = torch.multinomial(p, 1, generator=flock.generator)[:, 0]  # [B]
        self._pick = (
            pick if self._pick is None or self._pick.shape != pick.shape else torch.where(mask, pick, self._pick)
        )
        for c in self.components:
            c.reset(flock, mask)

    def setpoints(self, flock: Flock) -> Tensor:
        assert self._pick is not None, "reset() first"
        sp = torch.stack([c.setpoints(flock) for c in self.components])  # [K, B, 2]
        return sp.gather(0, self._pick[None, :, None].expand(1, -1, 2))[0]


def _deg(schedule: Sequence[tuple[int, float]]) -> list[tuple[int, float]]:
    return [(s, math.radians(d)) for s, d in schedule]


# The leader suite: fixed pre-planned paths for evaluation (``fwflock evaluate --leader suite``).
# Roll setpoints in degrees, starts in decision steps (seconds). Ours; "jsbsim" is the JSBSim
# transfer flight's program (HighFiConfig).
_SUITE_PATHS: dict[str, dict[str, Any]] = {
    "straight_speed": {
        "doc": "straight and level, airspeed setpoint 15, 18, 12, 16, 13, 17 m/s for 30 s each",
        "roll": [(0, 0.0)],
        "speed": [(0, 15.0), (30, 18.0), (60, 12.0), (90, 16.0), (120, 13.0), (150, 17.0)],
        "period": 180,
    },
    "gentle": {
        "doc": "gentle turns of 8-10 deg between straight legs, 14 then 16 m/s",
        "roll": [(0, 0.0), (20, 8.0), (50, 0.0), (70, -8.0), (100, 0.0), (120, 10.0), (150, 0.0)],
        "speed": [(0, 14.0), (90, 16.0)],
        "period": 180,
    },
    "s_turns": {
        "doc": "S-turns: 15 deg of bank, alternating every 12 s (heading swings +-60 deg), 15 m/s",
        "roll": [(0, 15.0), (6, -15.0), (18, 15.0)],
        "speed": [(0, 15.0)],
        "period": 24,
    },
    "racetrack": {
        "doc": "a racetrack: 30 s straight legs joined by 14 s, 20 deg half-turns, 16 m/s",
        "roll": [(0, 0.0), (30, 20.0), (44, 0.0), (74, 20.0)],
        "speed": [(0, 16.0)],
        "period": 88,
    },
    "orbit": {
        "doc": "a loiter: a constant 20 deg bank at 15 m/s (a circle of about 63 m radius)",
        "roll": [(0, 20.0)],
        "speed": [(0, 15.0)],
        "period": None,
    },
}


def _register_suite_path(name: str, spec: dict[str, Any]) -> None:
    class SuitePath(ScheduleLeader):
        @classmethod
        def from_config(cls, scenario: ScenarioConfig, sim: SimConfig) -> ScheduleLeader:
            return ScheduleLeader(_deg(spec["roll"]), spec["speed"], period=spec["period"])

    SuitePath.__name__ = SuitePath.__qualname__ = f"Suite_{name}"
    SuitePath.__doc__ = f"Leader-suite path {name!r}: {spec['doc']}."
    register_leader(name)(SuitePath)


for _name, _spec in _SUITE_PATHS.items():
    _register_suite_path(_name, _spec)


@register_leader("jsbsim")
class JSBSimScheduleLeader(ScheduleLeader):
    """Leader-suite path 'jsbsim': the JSBSim transfer flight's program (``HighFiConfig``): roll 0,
    15, 0, -15, 0, 20, -10, 0 deg for 25 s each, repeated, and a random airspeed setpoint in
    [v_min, v_max] every 25 s."""

    @classmethod
    def from_config(cls, scenario: ScenarioConfig, sim: SimConfig) -> ScheduleLeader:
        hf = HighFiConfig()
        seg = max(1, round(hf.leader_segment / sim.dt))
        roll = [(k * seg, math.radians(r)) for k, r in enumerate(hf.leader_roll_schedule)]
        return ScheduleLeader(roll, 15.0, speed_change_every=seg, period=seg * len(roll), random_first_speed=True)


LEADER_SUITE = ("random", *_SUITE_PATHS, "jsbsim")
"""The leaders of ``fwflock evaluate --leader suite``: the paper's random leader and fixed paths."""


def leader_description(name: str) -> str:
    """A one-line description of a registered leader (its docstring's first sentence)."""
    doc = (LEADERS.lookup(name, "leader").__doc__ or name).strip().split("\n\n")[0]
    return " ".join(doc.split())


__all__ = [
    "LEADERS",
    "LEADER_SUITE",
    "JSBSimScheduleLeader",
    "Leader",
    "MixtureLeader",
    "PathLeader",
    "RandomLeader",
    "ScheduleLeader",
    "StraightLeader",
    "TableLeader",
    "leader_description",
    "make_leader",
    "register_leader",
]
