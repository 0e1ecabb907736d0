"""Every parameter of the simulator and the MDP, in one place.

Values marked *Table I* come from the paper's Table I. Everything else is a modelling choice of
ours, because the paper defers the kinematic model to earlier work (its refs. [14, 15]); each such
field says so. All configs are frozen dataclasses validated in ``__post_init__``; a bad value raises
:class:`ConfigError` naming the field and the accepted range.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, ClassVar

ROLL_MODELS = ("first_order", "second_order")
DTYPES = ("float32", "float64")
LEADER_SETPOINT_OBS = ("coming", "flown")


class ConfigError(ValueError):
    """A configuration value is outside its accepted range. The message is one line for users."""


def _check(cond: bool, cls: str, field: str, rule: str, value: Any) -> None:
    if not cond:
        raise ConfigError(f"{cls}.{field} must be {rule} (got {value!r})")


def _finite(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


DYNAMICS_FIELDS = {
    "tau_roll": (0.05, 5.0),
    "tau_speed": (0.05, 10.0),
    "tau_speed_down": (0.05, 10.0),
    "turn_rate_factor": (0.5, 1.5),
}
"""The SimConfig fields that ``ScenarioConfig.dynamics_randomization`` may draw, with their bounds."""
X8_DYNAMICS = (
    ("tau_roll", 0.5, 0.6),
    ("tau_speed", 1.0, 1.2),
    ("tau_speed_down", 1.0, 3.1),
    ("turn_rate_factor", 0.91, 1.0),
)
"""From eq. (1)'s defaults to the X8 fitted in JSBSim (docs/jsbsim.md, ``fwflock highfi-fit``):
tau_phi 0.56 s, tau_v 1.1 s up and 3.1 s down, turn rate 0.91-0.93 of eq. (1)."""


def _dynamics_ranges(value: Any) -> tuple[tuple[str, float, float], ...]:
    """``ScenarioConfig.dynamics_randomization`` validated, as a tuple of (field, low, high)."""
    if value == "x8":
        return X8_DYNAMICS
    rule = f"'x8' or a list of (field, low, high) with field one of {tuple(DYNAMICS_FIELDS)}"
    ok = isinstance(value, (tuple, list))
    ok = ok and all(isinstance(t, (tuple, list)) and len(t) == 3 and t[0] in DYNAMICS_FIELDS for t in value)
    _check(ok, "ScenarioConfig", "dynamics_randomization", rule, value)
    names = [t[0] for t in value]
    _check(len(set(names)) == len(names), "ScenarioConfig", "dynamics_randomization", "fields named once", value)
    for name, lo, hi in value:
        a, b = DYNAMICS_FIELDS[name]
        _check(
            _finite(lo) and _finite(hi) and a <= lo <= hi <= b,
            "ScenarioConfig", "dynamics_randomization", f"{name} bounds with {a} <= low <= high <= {b}", (name, lo, hi),
        )  # fmt: skip
    return tuple((str(n), float(lo), float(hi)) for n, lo, hi in value)


@dataclass(frozen=True)
class SimConfig:
    """Fixed-wing kinematics (eq. 1) and the action-to-setpoint rules (eqs. 4-5)."""

    g: float = 9.8
    """Gravitational acceleration alpha_g [m/s^2]. *Table I*."""
    dt: float = 1.0
    """Decision step [s]: one action per UAV per step. Ours (the paper's tests count seconds as steps)."""
    substeps: int = 10
    """RK4 sub-steps per decision step. Ours."""
    roll_model: str = "first_order"
    """Roll response f_phi: 'first_order' lag, or 'second_order' (natural frequency + damping). Ours."""
    tau_roll: float = 0.5
    """Time constant tau_phi of the first-order roll response [s]. Ours."""
    roll_omega: float = 3.0
    """Natural frequency of the second-order roll response [rad/s]. Ours."""
    roll_zeta: float = 0.8
    """Damping ratio of the second-order roll response [-]. Ours."""
    tau_speed: float = 1.0
    """Time constant tau_v of the first-order airspeed response f_v [s]. Ours."""
    tau_speed_down: float | None = None
    """Time constant of f_v while slowing down (v > v_d) [s]; None: ``tau_speed`` both ways, the
    default. The X8 in JSBSim has only drag to brake with: 3.1 s down, 1.1 s up (docs/jsbsim.md). Ours."""
    turn_rate_factor: float = 1.0
    """k in dpsi/dt = -k (g / v) tan(phi) + eta_psi; 1 is eq. (1), the default. The X8 in JSBSim
    turns at 0.92 times eq. (1)'s rate (``fwflock highfi-fit``). Ours."""
    noise_xy: float = 0.5
    """Std of the position disturbances eta_x, eta_y [m/s], drawn once per decision step. Ours."""
    noise_psi: float = math.radians(1.0)
    """Std of the heading-rate disturbance eta_psi [rad/s], drawn once per decision step. Ours."""
    leader_noise: bool = True
    """Whether the leader is disturbed too (it flies the same stochastic model). Ours."""
    roll_bound: float = math.pi / 6
    """Roll-setpoint bound r_bd [rad], eq. (4). *Table I*."""
    v_min: float = 12.0
    """Minimum airspeed setpoint v_min [m/s], eq. (5). *Table I*."""
    v_max: float = 18.0
    """Maximum airspeed setpoint v_max [m/s], eq. (5). *Table I*."""
    max_roll_action: float = math.pi / 18
    """Roll action bound [rad]: a_r in [-max_roll_action, max_roll_action]. Sec. II-C-2."""
    max_speed_action: float = 1.0
    """Speed action bound [m/s]: a_v in [-max_speed_action, max_speed_action]. Sec. II-C-2."""
    clip_actions: bool = True
    """Clip actions into the action box before eqs. (4)-(5); if False, out-of-box actions raise."""
    dtype: str = "float32"
    """Floating-point type of every simulator tensor: 'float32' or 'float64'."""
    leader_setpoint_obs: str = "coming"
    """Which leader setpoints (phi_d^l, v_d^l) the followers see as s_6^e and s_9^e (eq. 2).
    ``coming`` (default, the paper's): the setpoints the leader is about to fly, chosen and broadcast
    before the followers decide (Sec. IV-C: the leader "selected its roll-angle setpoint ... then
    broadcasted its state"), a preview of its next turn. ``flown``: the setpoints it flew during the
    step just ended, which after the roll lag settles carry almost nothing beyond phi_l and v_l.
    Policy files saved before this field existed were trained with ``flown`` and load with it."""

    @property
    def tau_slowing(self) -> float:
        """The time constant of f_v while slowing down: ``tau_speed_down``, or ``tau_speed``."""
        return self.tau_speed if self.tau_speed_down is None else self.tau_speed_down

    def __post_init__(self) -> None:
        c = "SimConfig"
        for name in ("g", "dt", "tau_roll", "roll_omega", "roll_zeta", "tau_speed", "roll_bound"):
            v = getattr(self, name)
            _check(_finite(v) and v > 0, c, name, "a finite number > 0", v)
        for name in ("noise_xy", "noise_psi"):
            v = getattr(self, name)
            _check(_finite(v) and v >= 0, c, name, "a finite number >= 0", v)
        v = self.tau_speed_down
        _check(v is None or (_finite(v) and v > 0), c, "tau_speed_down", "None or a finite number > 0", v)
        v = self.turn_rate_factor
        _check(_finite(v) and 0.5 <= v <= 1.5, c, "turn_rate_factor", "in [0.5, 1.5]", v)
        _check(isinstance(self.substeps, int) and self.substeps >= 1, c, "substeps", "an integer >= 1", self.substeps)
        _check(self.roll_model in ROLL_MODELS, c, "roll_model", f"one of {ROLL_MODELS}", self.roll_model)
        _check(self.dtype in DTYPES, c, "dtype", f"one of {DTYPES}", self.dtype)
        _check(
            self.leader_setpoint_obs in LEADER_SETPOINT_OBS,
            c,
            "leader_setpoint_obs",
            f"one of {LEADER_SETPOINT_OBS}",
            self.leader_setpoint_obs,
        )
        _check(_finite(self.v_min) and self.v_min > 0, c, "v_min", "a finite number > 0", self.v_min)
        _check(_finite(self.v_max) and self.v_max > self.v_min, c, "v_max", f"> v_min={self.v_min}", self.v_max)
        _check(self.roll_bound < math.pi / 2, c, "roll_bound", "< pi/2", self.roll_bound)
        for name in ("max_roll_action", "max_speed_action"):
            v = getattr(self, name)
            _check(_finite(v) and v > 0, c, name, "a finite number > 0", v)


@dataclass(frozen=True)
class ScenarioConfig:
    """Squad size, initial states and episode length. Sec. IV-A, plus our choices."""

    min_followers: int = 3
    """Fewest followers n drawn per episode. Sec. IV-A (n drawn from 3..10)."""
    max_followers: int = 10
    """Most followers n drawn per episode; also the number of follower slots N. Sec. IV-A."""
    max_steps: int = 60
    """Decision steps per episode N_s (60 in training, 180 in the paper's tests). Sec. IV-A."""
    leader: str = "random"
    """Leader model, a key of ``fwflock.sim.LEADERS``: 'random' draws uniform actions as in the paper
    (Sec. IV-B); 'path' flies random pre-planned paths (the ``path_*`` fields); 'mixture' picks one
    of ``leader_mixture`` per episode; the leader suite's named paths are listed in ``LEADER_SUITE``."""
    leader_mixture: tuple[tuple[str, float], ...] = (("random", 0.5), ("path", 0.5))
    """For ``leader='mixture'``: (leader name, weight) pairs; each episode's leader is drawn with
    probability weight / sum of weights. Also accepts a dict {name: weight}. Ours."""
    path_min_bank: float = math.radians(5.0)
    """For ``leader='path'``: smallest roll setpoint of a turning segment [rad]. Ours."""
    path_max_bank: float = math.radians(25.0)
    """Largest roll setpoint of a turning segment [rad], at most r_bd (SimConfig.roll_bound). Ours."""
    path_segment_min: int = 10
    """Shortest segment of constant roll setpoint [decision steps]. Ours."""
    path_segment_max: int = 40
    """Longest segment of constant roll setpoint [decision steps]. Ours."""
    path_straight_prob: float = 0.3
    """Probability that a segment is a straight leg (roll setpoint 0). Ours."""
    path_speed_change_prob: float = 0.5
    """Probability that a segment starts with a new airspeed setpoint, uniform in [path_speed_min,
    path_speed_max]; otherwise it keeps the previous one. Ours."""
    path_speed_min: float = 12.0
    """Lowest airspeed setpoint of a path [m/s], at least v_min. Ours."""
    path_speed_max: float = 18.0
    """Highest airspeed setpoint of a path [m/s], at most v_max. Ours."""
    init_radius_min: float = 100.0
    """Followers start at a distance [m] from the leader drawn uniformly from [min, max]. Ours."""
    init_radius_max: float = 150.0
    """See ``init_radius_min`` [m]. Ours."""
    init_heading_spread: float = math.pi / 6
    """Follower headings start uniform within +-this of the leader's heading [rad]. Ours."""
    init_min_separation: float = 20.0
    """Minimum pairwise distance between followers at spawn [m] (best effort if crowded). Ours."""
    init_speed_min: float = 12.0
    """Initial airspeeds [m/s] (leader and followers) are uniform in [min, max]. Ours."""
    init_speed_max: float = 18.0
    """See ``init_speed_min`` [m/s]. Ours."""
    spawn_candidates: int = 32
    """Candidate positions tried per follower when enforcing the spawn separation. Ours."""
    dynamics_randomization: tuple[tuple[str, float, float], ...] | str = ()
    """Per-episode randomization of the kinematic model: (SimConfig field, low, high) triples, each
    field drawn uniformly per flock at every reset, the same for all its UAVs; fields:
    ``DYNAMICS_FIELDS``. ``'x8'`` names ``X8_DYNAMICS``, the ranges between eq. (1)'s defaults and
    the X8 fitted in JSBSim. Empty (the default): the fixed model of ``SimConfig``. Ours."""
    wind_max: float = 0.0
    """Steady wind per episode [m/s]: speed uniform between 0 and wind_max, direction uniform, the same for
    every UAV of a flock and held for the episode. Ground velocity = air velocity + wind, in eq. (1)'s
    rows 1-2 for every UAV, the leader included. 0 (the default): the paper's model, no wind. Ours."""
    gust_sigma: float = 0.0
    """Gusts on top of the steady wind: per UAV and axis an Ornstein-Uhlenbeck process of this
    stationary standard deviation [m/s], held over each decision step. About 0.5 m/s matches JSBSim's
    light turbulence and 1.5 m/s its moderate at these altitudes and speeds (Dryden, MIL-F-8785C
    intensities of 1.5 and 3 m/s at 6 m, filtered by the 1 s step). 0: none. Ours."""
    gust_tau: float = 5.0
    """Correlation time of the gusts [s] (the Dryden length scale over the airspeed). Ours."""

    def __post_init__(self) -> None:
        c = "ScenarioConfig"
        _check(_finite(self.wind_max) and 0 <= self.wind_max <= 20, c, "wind_max", "in [0, 20] m/s", self.wind_max)
        _check(
            _finite(self.gust_sigma) and 0 <= self.gust_sigma <= 5, c, "gust_sigma", "in [0, 5] m/s", self.gust_sigma
        )
        _check(_finite(self.gust_tau) and 0 < self.gust_tau <= 600, c, "gust_tau", "in (0, 600] s", self.gust_tau)
        _check(
            isinstance(self.min_followers, int) and self.min_followers >= 1,
            c,
            "min_followers",
            "an integer >= 1",
            self.min_followers,
        )
        _check(
            isinstance(self.max_followers, int) and self.max_followers >= self.min_followers,
            c,
            "max_followers",
            f"an integer >= min_followers={self.min_followers}",
            self.max_followers,
        )
        _check(
            isinstance(self.max_steps, int) and self.max_steps >= 1, c, "max_steps", "an integer >= 1", self.max_steps
        )
        _check(isinstance(self.leader, str) and self.leader != "", c, "leader", "a leader name", self.leader)
        mix = self.leader_mixture
        if isinstance(mix, dict):
            mix = tuple(mix.items())
        ok = isinstance(mix, (tuple, list)) and len(mix) > 0
        ok = ok and all(isinstance(p, (tuple, list)) and len(p) == 2 and isinstance(p[0], str) for p in mix)
        _check(ok, c, "leader_mixture", "a non-empty list of (leader name, weight) pairs", self.leader_mixture)
        mix = tuple((str(k), v) for k, v in mix)
        weights = [w for _, w in mix]
        _check(
            all(_finite(w) and w >= 0 for w in weights) and sum(weights) > 0,
            c,
            "leader_mixture",
            "weights that are finite, >= 0 and not all zero",
            self.leader_mixture,
        )
        object.__setattr__(self, "leader_mixture", tuple((k, float(w)) for k, w in mix))
        object.__setattr__(self, "dynamics_randomization", _dynamics_ranges(self.dynamics_randomization))
        _check(
            _finite(self.path_min_bank) and 0 <= self.path_min_bank <= self.path_max_bank,
            c,
            "path_min_bank",
            f"in [0, path_max_bank={self.path_max_bank:.4f}] rad",
            self.path_min_bank,
        )
        _check(
            _finite(self.path_max_bank) and 0 < self.path_max_bank < math.pi / 2,
            c,
            "path_max_bank",
            "in (0, pi/2) rad (and at most r_bd)",
            self.path_max_bank,
        )
        _check(
            isinstance(self.path_segment_min, int) and self.path_segment_min >= 1,
            c,
            "path_segment_min",
            "an integer >= 1 (decision steps)",
            self.path_segment_min,
        )
        _check(
            isinstance(self.path_segment_max, int) and self.path_segment_max >= self.path_segment_min,
            c,
            "path_segment_max",
            f"an integer >= path_segment_min={self.path_segment_min}",
            self.path_segment_max,
        )
        for name in ("path_straight_prob", "path_speed_change_prob"):
            v = getattr(self, name)
            _check(_finite(v) and 0 <= v <= 1, c, name, "in [0, 1]", v)
        _check(
            _finite(self.path_speed_min) and self.path_speed_min > 0,
            c,
            "path_speed_min",
            "a finite number > 0 (and at least v_min)",
            self.path_speed_min,
        )
        _check(
            _finite(self.path_speed_max) and self.path_speed_max >= self.path_speed_min,
            c,
            "path_speed_max",
            f">= path_speed_min={self.path_speed_min} (and at most v_max)",
            self.path_speed_max,
        )
        _check(
            _finite(self.init_radius_min) and self.init_radius_min >= 0,
            c,
            "init_radius_min",
            "a finite number >= 0",
            self.init_radius_min,
        )
        _check(
            _finite(self.init_radius_max) and self.init_radius_max >= self.init_radius_min,
            c,
            "init_radius_max",
            f">= init_radius_min={self.init_radius_min}",
            self.init_radius_max,
        )
        _check(
            _finite(self.init_heading_spread) and 0 <= self.init_heading_spread <= math.pi,
            c,
            "init_heading_spread",
            "in [0, pi]",
            self.init_heading_spread,
        )
        _check(
            _finite(self.init_min_separation) and self.init_min_separation >= 0,
            c,
            "init_min_separation",
            "a finite number >= 0",
            self.init_min_separation,
        )
        _check(
            _finite(self.init_speed_min) and self.init_speed_min > 0,
            c,
            "init_speed_min",
            "a finite number > 0",
            self.init_speed_min,
        )
        _check(
            _finite(self.init_speed_max) and self.init_speed_max >= self.init_speed_min,
            c,
            "init_speed_max",
            f">= init_speed_min={self.init_speed_min}",
            self.init_speed_max,
        )
        _check(
            isinstance(self.spawn_candidates, int) and self.spawn_candidates >= 1,
            c,
            "spawn_candidates",
            "an integer >= 1",
            self.spawn_candidates,
        )


@dataclass(frozen=True)
class RewardConfig:
    """Reward of eqs. (6)-(8) and the collision metric. Values from Table I and Sec. IV-B."""

    d1: float = 40.0
    """Inner radius of the desired annulus d_1 [m]; also the collision-penalty radius, eq. (7). *Table I*."""
    d2: float = 65.0
    """Outer radius of the desired annulus d_2 [m]. *Table I*."""
    omega: float = 0.05
    """Tuning parameter omega of eq. (6) [1/m]. *Table I*."""
    m: float = 2.0
    """Tuning parameter m of eqs. (6)-(7) [-]. *Table I*."""
    collision_distance: float = 2.0
    """Two followers closer than this have collided, for the collision-rate metric [m]. Sec. IV-B."""

    def __post_init__(self) -> None:
        c = "RewardConfig"
        _check(_finite(self.d1) and self.d1 > 0, c, "d1", "a finite number > 0", self.d1)
        _check(_finite(self.d2) and self.d2 > self.d1, c, "d2", f"> d1={self.d1}", self.d2)
        _check(_finite(self.omega) and self.omega >= 0, c, "omega", "a finite number >= 0", self.omega)
        _check(_finite(self.m) and self.m > 0, c, "m", "a finite number > 0", self.m)
        _check(
            _finite(self.collision_distance) and self.collision_distance > 0,
            c,
            "collision_distance",
            "a finite number > 0",
            self.collision_distance,
        )


@dataclass(frozen=True)
class RuleConfig:
    """Gains of the non-learned reference controller (``fwflock.eval.rule``). All ours.

    A potential-field leader-follower law with separation: each follower steers toward a velocity
    made of the leader's velocity, a radial pull toward the middle of the annulus [d1, d2], and a
    push away from other followers closer than ``separation_radius``.
    """

    radial_gain: float = 0.1
    """Radial pull toward rho* = (d1 + d2) / 2: desired radial speed per metre of error [1/s]."""
    max_radial_speed: float = 6.0
    """Cap of the radial correction [m/s]."""
    separation_radius: float = 20.0
    """Other followers closer than this push the follower away [m]."""
    separation_gain: float = 3.0
    """Push at distance d: gain * (radius / d - 1), along the line between the two [m/s]."""
    heading_gain: float = 0.3
    """Desired turn rate per radian of heading error [1/s]."""

    def __post_init__(self) -> None:
        c = "RuleConfig"
        for name in ("radial_gain", "max_radial_speed", "separation_radius", "separation_gain", "heading_gain"):
            v = getattr(self, name)
            _check(_finite(v) and v >= 0, c, name, "a finite number >= 0", v)


TURBULENCE = ("none", "light", "moderate", "severe")


@dataclass(frozen=True)
class HighFiConfig:
    """The JSBSim transfer test (``fwflock highfi``, paper Sec. IV-C). All ours unless marked.

    Each UAV is a Skywalker X8 in JSBSim with an autopilot (roll, airspeed and altitude hold) that
    tracks the setpoints of eqs. (4)-(5); the followers' policy runs at 1 / SimConfig.dt.
    """

    followers: int = 5
    """Followers flying the policy (Sec. IV-C uses 5)."""
    duration: float = 200.0
    """Flight time [s]."""
    jsbsim_rate: float = 100.0
    """JSBSim integration rate [Hz]; the autopilot runs at every step."""
    altitude: float = 100.0
    """Altitude of every UAV [m above sea level], held by each autopilot."""
    wind_speed: float = 0.0
    """Steady wind speed [m/s]."""
    wind_from: float = 270.0
    """Direction the steady wind blows from [deg, clockwise from north]."""
    turbulence: str = "none"
    """JSBSim's MIL-F-8785C / MIL-HDBK-1797 Dryden turbulence: none, light, moderate or severe."""
    leader_roll_schedule: tuple[float, ...] = (0.0, 15.0, 0.0, -15.0, 0.0, 20.0, -10.0, 0.0)
    """Leader roll setpoints [deg], each held for ``leader_segment`` seconds, then repeated."""
    leader_segment: float = 25.0
    """Seconds per leader roll setpoint and between the leader's random speed changes [s]."""

    def __post_init__(self) -> None:
        c = "HighFiConfig"
        _check(
            isinstance(self.followers, int) and 1 <= self.followers <= 10, c, "followers", "in 1..10", self.followers
        )
        _check(_finite(self.duration) and 0 < self.duration <= 86_400, c, "duration", "in (0, 86400] s", self.duration)
        for name in ("jsbsim_rate", "altitude", "leader_segment"):
            v = getattr(self, name)
            _check(_finite(v) and v > 0, c, name, "a finite number > 0", v)
        _check(
            _finite(self.wind_speed) and 0 <= self.wind_speed <= 15, c, "wind_speed", "in [0, 15] m/s", self.wind_speed
        )
        _check(_finite(self.wind_from), c, "wind_from", "a finite angle in degrees", self.wind_from)
        _check(self.turbulence in TURBULENCE, c, "turbulence", f"one of {TURBULENCE}", self.turbulence)
        _check(
            len(self.leader_roll_schedule) > 0 and all(_finite(r) and abs(r) <= 30 for r in self.leader_roll_schedule),
            c,
            "leader_roll_schedule",
            "a non-empty list of roll angles within +-30 deg",
            self.leader_roll_schedule,
        )


REACTS = ("off", "fallback", "always")
"""Where the shield doubts the others' coming action (:attr:`ShieldConfig.react`)."""


@dataclass(frozen=True)
class ShieldConfig:
    """The runtime separation shield (``--shield``; :mod:`fwflock.safety`). All ours.

    Each follower predicts, from the states it receives, its closest approach to every other
    follower over ``horizon`` seconds under eq. (1), the others holding their roll and airspeed.
    When the approach its policy's action leads to is under ``margin``, it flies the candidate
    action that the prediction keeps at least ``margin`` clear and is closest to the policy's, or,
    when none is, the one with the widest predicted separation; with ``react`` (the default) both
    judged against every action the other may choose in the coming step.
    """

    margin: float = 8.0
    """Predicted closest approach below which the shield takes over [m]."""
    horizon: float = 4.0
    """Prediction horizon [s]."""
    resolution: float = 0.25
    """Time between predicted samples [s]."""
    roll_levels: int = 3
    """Candidate roll actions: this many, evenly over [-a_r, a_r] (3: -a_r, 0, +a_r)."""
    speed_levels: int = 3
    """Candidate airspeed actions: this many, evenly over [-a_v, a_v]."""
    stale_margin: float = 2.0
    """Margin added per step of age of another follower's last received state [m]."""
    stale_levels: int = 1
    """Hypotheses per axis for another follower whose state is ``age`` steps old: it may have
    changed its roll and airspeed setpoints by up to ``age`` actions since, so the prediction flies
    it with each of this many roll changes evenly over [-age a_r, age a_r] times as many airspeed
    changes over [-age a_v, age a_v], and keeps the closest (1: it holds, as with fresh states)."""

    react: str = "fallback"
    """Whether the prediction also doubts the others' coming action, which no link can carry (each
    follower chooses it at the same moment): ``off``: they hold (or fly their sent intent); with
    ``fallback`` (the default) or ``always`` each other follower also flies each of
    ``max(stale_levels, 3)`` x as many roll and airspeed changes of up to one action more than its
    age allows, and the closest counts, when the shield chooses its manoeuvre (``fallback``) or also
    when it decides whether to take over (``always``: it takes over far more often, for a user who
    would rather trade reward for room). The manoeuvre is then the best against whatever the other
    does. See docs/safety.md."""

    reacts: ClassVar[tuple[str, ...]] = REACTS
    """The accepted values of :attr:`react` (a research subclass may widen them)."""

    def __post_init__(self) -> None:
        c = type(self).__name__
        _check(
            _finite(self.margin) and 0 < self.margin <= 100, c, "margin", "a finite distance in (0, 100] m", self.margin
        )
        _check(_finite(self.horizon) and 0 < self.horizon <= 30, c, "horizon", "in (0, 30] s", self.horizon)
        _check(
            _finite(self.resolution) and 0 < self.resolution <= self.horizon,
            c, "resolution", f"in (0, horizon = {self.horizon}] s", self.resolution,
        )  # fmt: skip
        _check(self.react in self.reacts, c, "react", f"one of {', '.join(self.reacts)}", self.react)
        for name in ("roll_levels", "speed_levels", "stale_levels"):
            v = getattr(self, name)
            _check(isinstance(v, int) and 1 <= v <= 9, c, name, "an integer in 1..9", v)
        _check(
            _finite(self.stale_margin) and 0 <= self.stale_margin <= 50, c, "stale_margin", "in [0, 50] m per step",
            self.stale_margin,
        )  # fmt: skip


@dataclass(frozen=True)
class LinkConfig:
    """The radio links between the UAVs (:mod:`fwflock.safety.links`). All ours; the paper's are perfect.

    Every UAV broadcasts its state once per decision step; each follower builds its observation
    (eqs. 2-3) from what it has received: its own state exactly, the others' and the leader's as
    they arrived over each link.
    """

    delay: int = 0
    """Steps between sending and receiving, on every link (a state arrives ``delay`` steps old)."""
    loss: float = 0.0
    """Probability that a packet is lost, independently per link and step; the last received value is held."""
    position_noise: float = 0.0
    """Standard deviation of the noise on each received x and y [m]."""
    dead_reckoning: bool = True
    """Each packet carries its send time, and the receiver carries every received state forward by
    its age under eq. (1), holding the sender's roll and airspeed (the leader's: its setpoints)."""
    intent: bool = True
    """Each follower's packet also carries the setpoints it chose to fly from its send time (as the
    leader's carries its own, eq. 2), and dead reckoning flies those instead of holding roll and
    airspeed. On by default: behind the shield it leaves an eighth of the collision-steps that
    held setpoints do (docs/safety.md); off, packets carry states only."""
    commands: bool = True
    """The ground station sends each of the operator's commands to the whole squad as it sends it to
    the leader, so that every follower receives it (unless its copy is lost, with probability
    ``loss``; the last one received is held) when the leader starts to fly it, instead of a
    ``delay`` later in the leader's own broadcast. The followers then see the leader's setpoints
    (s_6^e, s_9^e) as they are flown, and dead reckoning flies them. On by default: a station that
    watches the squad has a link to every follower (fwflock's own does), and through 1 s of delay
    it halves what the links cost (docs/safety.md). Off, the paper's relay: the station talks to the
    leader alone, and the followers hear each command in the leader's broadcast."""

    @property
    def perfect(self) -> bool:
        return self.delay == 0 and self.loss == 0.0 and self.position_noise == 0.0

    def __post_init__(self) -> None:
        c = "LinkConfig"
        _check(
            isinstance(self.delay, int) and 0 <= self.delay <= 10, c, "delay", "an integer in 0..10 steps", self.delay
        )
        _check(_finite(self.loss) and 0.0 <= self.loss < 1.0, c, "loss", "a probability in [0, 1)", self.loss)
        _check(
            _finite(self.position_noise) and 0.0 <= self.position_noise <= 100.0,
            c, "position_noise", "in [0, 100] m", self.position_noise,
        )  # fmt: skip
        _check(isinstance(self.dead_reckoning, bool), c, "dead_reckoning", "true or false", self.dead_reckoning)
        _check(isinstance(self.intent, bool), c, "intent", "true or false", self.intent)
        _check(isinstance(self.commands, bool), c, "commands", "true or false", self.commands)


GCS_BACKENDS = ("kinematic", "jsbsim")
TIME_FACTORS = (1.0, 2.0, 5.0, 10.0)


@dataclass(frozen=True)
class GcsConfig:
    """The browser ground control station (``fwflock gcs``). All ours: the paper's station is not described.

    The simulation runs at the decision rate (``SimConfig.dt``) in real time times ``time_factor``;
    the page is sent the squad's state ``display_hz`` times per wall-clock second.
    """

    followers: int = 6
    """Followers in the sky at the start (and after a reset)."""
    max_followers: int = 20
    """Most followers the squad may hold; joins beyond it are refused."""
    backend: str = "kinematic"
    """``kinematic`` (eq. 1) or ``jsbsim`` (X8s with their autopilots; wind and turbulence from HighFiConfig)."""
    time_factor: float = 1.0
    """Simulated seconds per wall-clock second at the start: one of 1, 2, 5, 10."""
    display_hz: float = 20.0
    """State messages per wall-clock second to each page."""
    roll_step_deg: float = 5.0
    """Roll setpoint change per left/right key press [deg]."""
    speed_step: float = 1.0
    """Airspeed setpoint change per up/down key press [m/s]."""
    max_message_bytes: int = 1024
    """Largest accepted client message [bytes]; a larger one gets an error."""
    max_messages_per_s: float = 20.0
    """Sustained client message rate; bursts of ``message_burst`` are allowed. Past that: closed."""
    message_burst: int = 40
    """Messages a client may send at once before the rate limit applies."""
    max_clients: int = 8
    """Pages connected at once. A new page past it replaces the longest-idle page that does not
    hold the stick, so the holder and a new page always get in."""
    record_steps: int = 36_000
    """Decision steps kept for the download (10 h at 1 s); older ones are dropped."""
    stick_timeout: float = 3.0
    """Wall-clock seconds with nobody holding the stick, or with the holder's page silent, before the
    leader falls back to the safe command: wings level at mid airspeed [s]."""
    handshake_timeout: float = 10.0
    """Wall-clock seconds a new connection may take to send its request before it is closed [s]."""
    max_catch_up_steps: int = 10
    """Decision steps the engine flies back to back to make up simulated time after a stall; a longer
    stall is dropped, counted and shown to every page."""

    def __post_init__(self) -> None:
        c = "GcsConfig"
        _check(
            isinstance(self.max_followers, int) and 1 <= self.max_followers <= 20,
            c, "max_followers", "an integer in 1..20", self.max_followers,
        )  # fmt: skip
        _check(
            isinstance(self.followers, int) and 0 <= self.followers <= self.max_followers,
            c, "followers", f"an integer in 0..{self.max_followers}", self.followers,
        )  # fmt: skip
        _check(self.backend in GCS_BACKENDS, c, "backend", f"one of {GCS_BACKENDS}", self.backend)
        _check(self.time_factor in TIME_FACTORS, c, "time_factor", "one of 1, 2, 5, 10", self.time_factor)
        _check(_finite(self.display_hz) and 1 <= self.display_hz <= 60, c, "display_hz", "in [1, 60]", self.display_hz)
        _check(
            _finite(self.roll_step_deg) and 0 < self.roll_step_deg <= 30, c, "roll_step_deg", "in (0, 30]",
            self.roll_step_deg,
        )  # fmt: skip
        _check(_finite(self.speed_step) and 0 < self.speed_step <= 6, c, "speed_step", "in (0, 6]", self.speed_step)
        for name, lo in (
            ("max_message_bytes", 64), ("message_burst", 1), ("max_clients", 2), ("record_steps", 1),
            ("max_catch_up_steps", 0),
        ):  # fmt: skip
            v = getattr(self, name)
            _check(isinstance(v, int) and v >= lo, c, name, f"an integer >= {lo}", v)
        _check(
            _finite(self.max_messages_per_s) and self.max_messages_per_s > 0, c, "max_messages_per_s", "> 0",
            self.max_messages_per_s,
        )  # fmt: skip
        for name, hi in (("stick_timeout", 600.0), ("handshake_timeout", 600.0)):
            v = getattr(self, name)
            _check(_finite(v) and 0 < v <= hi, c, name, f"in (0, {hi:g}] s", v)


ACTIVATIONS = ("relu", "tanh", "elu", "sigmoid", "identity")


def _positive_ints(v: Any) -> bool:
    return isinstance(v, tuple) and len(v) > 0 and all(isinstance(x, int) and x >= 1 for x in v)


@dataclass(frozen=True)
class NetConfig:
    """Actor and critic (Fig. 3) and the set embeddings (Fig. 2, Table II baselines).

    The paper's Figs. 2-3 give the structure but not legible widths; the widths here are ours
    unless a field says otherwise.
    """

    embedding: str = "semp"
    """Set embedding of s^o, a key of ``fwflock.nets.EMBEDDINGS`` (semp, cnnmp, lstm, sa)."""
    se_hidden: int = 64
    """Width of the dense ReLU layer on s^e (Fig. 3). Ours."""
    trunk: tuple[int, ...] = (256, 128, 64)
    """Widths of the three dense layers after the merge (Fig. 3: "3 dense layers"). Ours."""
    trunk_activations: tuple[str, ...] = ("relu", "relu", "tanh")
    """Their activations (Fig. 3: "different activation functions"). Ours."""
    conv_channels: tuple[int, ...] = (64, 64)
    """Filters of Conv1 and Conv2 in SEMP/CNNMP; the last is the embedding size (64, Sec. IV-B)."""
    conv_activation: str = "relu"
    """Activation after each SEMP/CNNMP convolution. Ours."""
    se_reduction: int = 4
    """SE excitation bottleneck: hidden width = channels / se_reduction. Ours (Hu et al. use 16)."""
    lstm_hidden: int = 64
    """LSTM cells (Sec. IV-B: 64, matching SEMP's embedding)."""
    sa_mlp1: tuple[int, ...] = (150, 100)
    """SA (Chen et al., ICRA 2019) mlp1 widths, ReLU after each."""
    sa_mlp2: tuple[int, ...] = (100, 50)
    """SA mlp2 widths; the last is the embedding size."""
    sa_attention: tuple[int, ...] = (100, 100)
    """SA attention hidden widths; a final linear layer gives one score per follower."""

    def __post_init__(self) -> None:
        c = "NetConfig"
        _check(
            isinstance(self.embedding, str) and self.embedding != "",
            c,
            "embedding",
            "an embedding name",
            self.embedding,
        )
        _check(
            isinstance(self.se_hidden, int) and self.se_hidden >= 1, c, "se_hidden", "an integer >= 1", self.se_hidden
        )
        for name in ("trunk", "conv_channels", "sa_mlp1", "sa_mlp2", "sa_attention"):
            v = getattr(self, name)
            _check(_positive_ints(v), c, name, "a non-empty tuple of integers >= 1", v)
        _check(len(self.conv_channels) == 2, c, "conv_channels", "two filter counts (Conv1, Conv2)", self.conv_channels)
        _check(
            isinstance(self.trunk_activations, tuple) and len(self.trunk_activations) == len(self.trunk),
            c,
            "trunk_activations",
            f"a tuple of {len(self.trunk)} activations, one per trunk layer",
            self.trunk_activations,
        )
        for act in (*self.trunk_activations, self.conv_activation):
            _check(act in ACTIVATIONS, c, "trunk_activations/conv_activation", f"one of {ACTIVATIONS}", act)
        _check(
            isinstance(self.se_reduction, int) and 1 <= self.se_reduction <= min(self.conv_channels),
            c,
            "se_reduction",
            f"an integer in [1, {min(self.conv_channels)}]",
            self.se_reduction,
        )
        _check(
            isinstance(self.lstm_hidden, int) and self.lstm_hidden >= 1,
            c,
            "lstm_hidden",
            "an integer >= 1",
            self.lstm_hidden,
        )


SIGMA_UNITS = ("half_range", "absolute")


@dataclass(frozen=True)
class TrainConfig:
    """PS-CACER (Algorithm 1) and the run around it. Defaults are the paper's (Sec. IV-A, Table I)."""

    episodes: int = 30000
    """Training episodes M. Sec. IV-A."""
    steps: int = 60
    """Decision steps per episode N_s. Sec. IV-A."""
    batch_size: int = 64
    """Minibatch N_b sampled from the replay memory per update. Sec. IV-A."""
    buffer_size: int = 100000
    """Replay memory capacity N (transitions of all followers). *Table I*."""
    gamma: float = 0.95
    """Discount factor gamma. *Table I*."""
    lr_actor: float = 1e-3
    """Adam learning rate of the actor. Sec. IV-A."""
    lr_critic: float = 1e-4
    """Adam learning rate of the critic. Sec. IV-A."""
    sigma_start: float = 0.5
    """Exploration noise std at episode 0, in the units of ``sigma_units``. Sec. IV-A."""
    sigma_end: float = 0.05
    """Exploration noise std after ``sigma_episodes``, held from then on. Sec. IV-A."""
    sigma_episodes: int = 2000
    """Episodes over which sigma anneals exponentially from start to end. Sec. IV-A."""
    sigma_units: str = "absolute"
    """What sigma is measured in; the paper does not say. ``absolute`` (the default): the actions' own
    units, rad for a_r and m/s for a_v, so sigma = 0.05 is 0.05 rad of roll (0.29 of its half-range
    pi/18) and sigma = 0.5 puts most roll increments at their bounds. ``half_range``: each action's
    half-range, so sigma = 0.05 is 0.0087 rad of roll; with it the policy does not learn (README,
    "Exploration units"). Runs saved before this field existed used ``half_range``."""
    update_every: int = 1
    """Decision steps between updates (Algorithm 1: 1, an update at every step)."""
    reward_scale: float = 1.0
    """Rewards are multiplied by this inside the learner (1 = the paper). Ours, an option: the
    positive-TD set is the same for a critic of matching scale, but with returns of order
    r / (1 - gamma) ~ -1000 a critic at lr 1e-4 needs many updates just to reach that scale."""
    near_penalty: float = 0.0
    """Optional penalty added to eq. (8) inside the learner, ours: ``-near_penalty * max(0, 1 -
    min_gap / near_distance)``, where min_gap is the distance to the nearest other follower, so a
    pair at contact costs near_penalty (in eq. (8)'s units, before ``reward_scale``) and one at
    ``near_distance`` nothing. Eq. (7)'s penalty grows by only m = 2 per metre all the way from d1
    = 40 m to 0, so it barely tells a 10 m pass from a collision. 0 (the paper): off. Logged and
    evaluated rewards are always eq. (8) alone."""
    near_distance: float = 5.0
    """Range of the ``near_penalty`` [m]."""
    learning_starts: int = 64
    """Transitions in the replay memory before the first update (ours; >= batch_size)."""
    window: int = 100
    """Episodes averaged for the logged average reward G_Avg, eq. (9) (N_e = 100)."""
    log_every: int = 10
    """Episodes between log rows (TensorBoard and CSV)."""
    checkpoint_every: int = 500
    """Episodes between checkpoints (also written on Ctrl-C / SIGTERM and at the end)."""
    snapshot_every: int = 0
    """Episodes between kept copies of each run's actor, ``RUN/snapshots/actor_ep<E>.safetensors``
    (0: none), for learning curves measured on held-out flocks (``experiments/learning_curves.py``)."""
    compile: bool = False
    """Train on the fused engine (``fwflock.train.fused.FusedLearner``: the whole update as one
    compiled graph) with the environment step and acting compiled too: about 3x faster per step
    than eager, for a one-off compile of 30-90 s."""
    threads: int = 1
    """torch CPU threads per process."""
    flush_denormal: bool = True
    """Flush subnormal floats to zero on the CPU (``torch.set_flush_denormal``). Ours, for speed: over a
    long run, Adam's moments of weights whose gradient stays at zero (dead ReLU units) decay into the
    subnormal range below 1.2e-38, where x86 arithmetic is many times slower; a paper run's critic
    had most of its moments there after 5,000 episodes. Values that small cannot change an Adam step
    (sqrt(v) is far below eps = 1e-8), so the update is the same."""

    def __post_init__(self) -> None:
        c = "TrainConfig"
        for name in (
            "episodes",
            "steps",
            "batch_size",
            "buffer_size",
            "update_every",
            "log_every",
            "checkpoint_every",
            "window",
            "threads",
        ):
            v = getattr(self, name)
            _check(isinstance(v, int) and not isinstance(v, bool) and v >= 1, c, name, "an integer >= 1", v)
        _check(
            isinstance(self.snapshot_every, int) and self.snapshot_every >= 0,
            c,
            "snapshot_every",
            "an integer >= 0",
            self.snapshot_every,
        )
        _check(
            isinstance(self.sigma_episodes, int) and self.sigma_episodes >= 0,
            c,
            "sigma_episodes",
            "an integer >= 0",
            self.sigma_episodes,
        )
        _check(_finite(self.gamma) and 0 <= self.gamma < 1, c, "gamma", "in [0, 1)", self.gamma)
        _check(_finite(self.reward_scale) and self.reward_scale > 0, c, "reward_scale", "> 0", self.reward_scale)
        _check(_finite(self.near_penalty) and self.near_penalty >= 0, c, "near_penalty", ">= 0", self.near_penalty)
        _check(_finite(self.near_distance) and self.near_distance > 0, c, "near_distance", "> 0", self.near_distance)
        for name in ("lr_actor", "lr_critic"):
            v = getattr(self, name)
            _check(_finite(v) and 0 < v <= 1, c, name, "in (0, 1]", v)
        _check(self.sigma_units in SIGMA_UNITS, c, "sigma_units", f"one of {', '.join(SIGMA_UNITS)}", self.sigma_units)
        _check(_finite(self.sigma_start) and self.sigma_start >= 0, c, "sigma_start", ">= 0", self.sigma_start)
        _check(_finite(self.sigma_end) and self.sigma_end >= 0, c, "sigma_end", ">= 0", self.sigma_end)
        _check(
            self.sigma_start > 0 or self.sigma_end == 0,
            c,
            "sigma_start",
            "> 0 when sigma_end > 0 (exponential schedule)",
            self.sigma_start,
        )
        _check(
            self.buffer_size >= self.batch_size, c, "buffer_size", f">= batch_size={self.batch_size}", self.buffer_size
        )
        _check(
            isinstance(self.learning_starts, int) and self.learning_starts >= self.batch_size,
            c,
            "learning_starts",
            f"an integer >= batch_size={self.batch_size}",
            self.learning_starts,
        )


ENV_CONFIGS = (SimConfig, ScenarioConfig, RewardConfig)


def split_overrides(
    overrides: dict[str, Any],
    sim: SimConfig | None = None,
    scenario: ScenarioConfig | None = None,
    reward: RewardConfig | None = None,
) -> tuple[SimConfig, ScenarioConfig, RewardConfig]:
    """Apply flat ``field=value`` overrides to the three environment configs.

    Each key must name a field of exactly one of SimConfig, ScenarioConfig or RewardConfig.

    Raises:
        ConfigError: on an unknown field or a value out of range.
    """
    base = [sim or SimConfig(), scenario or ScenarioConfig(), reward or RewardConfig()]
    fields = [{f.name for f in dataclasses.fields(cfg)} for cfg in base]
    buckets: list[dict[str, Any]] = [{}, {}, {}]
    for key, value in overrides.items():
        owners = [i for i, names in enumerate(fields) if key in names]
        if not owners:
            known = sorted(set().union(*fields))
            raise ConfigError(f"unknown environment setting {key!r}; known settings: {', '.join(known)}")
        buckets[owners[0]][key] = value
    out = [dataclasses.replace(cfg, **kw) if kw else cfg for cfg, kw in zip(base, buckets)]
    return out[0], out[1], out[2]


def sim_config_from_json(d: dict[str, Any]) -> SimConfig:
    """A :class:`SimConfig` from its JSON form; configs saved before ``leader_setpoint_obs`` existed
    were trained with the leader's flown setpoints in s^e, so they load with ``flown``."""
    return SimConfig(**{"leader_setpoint_obs": "flown", **d})


def scenario_config_from_json(d: dict[str, Any]) -> ScenarioConfig:
    """A :class:`ScenarioConfig` from its JSON form (JSON lists back to tuples)."""
    d = dict(d)
    for key in ("leader_mixture", "dynamics_randomization"):
        if key in d and not isinstance(d[key], str):
            d[key] = tuple(tuple(p) for p in d[key])
    return ScenarioConfig(**d)
