"""Every parameter of the simulator and the MDP, in one place.

Values marked *Table I* come from the paper's Table I. Everything else is a modelling choice of
ours, because the paper defers the kinematic model to earlier work (its refs. [14, 15]); each such
field says so. All configs are frozen dataclasses; each field declares its accepted values next to
it (:func:`field`), :func:`validate` checks them in ``__post_init__``, and a bad value raises
:class:`ConfigError` naming the field and the accepted range. :func:`describe_fields` lists them
for the docs' settings reference.
"""

from __future__ import annotations

import dataclasses
import fractions
import itertools
import math
import re
from dataclasses import dataclass
from typing import Any

ROLL_MODELS = ("first_order", "second_order")
DTYPES = ("float32", "float64")
LEADER_SETPOINT_OBS = ("coming", "flown")


class ConfigError(ValueError):
    """A configuration value is outside its accepted range. The message is one line for users."""


def _check(cond: bool, cls: str, name: str, rule: str, value: Any) -> None:
    if not cond:
        raise ConfigError(f"{cls}.{name} must be {rule} (got {value!r})")


def _finite(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def field(
    default: Any,
    *,
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = False,
    hi_open: bool = False,
    choices: tuple[Any, ...] | None = None,
    unit: str = "",
    name: str = "",
    rule: str = "",
    also: str = "",
    free: bool = False,
) -> Any:
    """A dataclass field that declares its accepted values, checked by :func:`validate`.

    The kind of value (float, int, bool, str, a tuple of one of them, each maybe ``| None``) comes
    from the field's annotation; a float must be finite, an int must not be a bool.

    Args:
        default: The default value.
        lo: Lower bound (of each element, for a tuple), closed unless ``lo_open``.
        hi: Upper bound (of each element, for a tuple), closed unless ``hi_open``.
        lo_open: Whether ``lo`` itself is refused.
        hi_open: Whether ``hi`` itself is refused.
        choices: The accepted values (of each element, for a tuple).
        unit: Unit of the value ('-': none), as in the field's docstring.
        name: For a str field, what the non-empty string names, e.g. "a leader name"; it is looked
            up where it is used.
        rule: A structure that ``__post_init__`` checks by hand, in words (the value is not checked
            here).
        also: A rule between fields that ``__post_init__`` checks by hand, in words, e.g. "> v_min".
        free: Any value of the field's kind is accepted (any finite number for a float).
    """
    meta = dict(lo=lo, hi=hi, lo_open=lo_open, hi_open=hi_open, choices=choices, unit=unit)
    meta.update(name=name, rule=rule, also=also, free=free)
    return dataclasses.field(default=default, metadata={"fwflock": meta})


def _num(x: float, unit: str = "") -> str:
    """A bound or default as users read it: 86400, 0.05, and pi/2 for an angle in rad."""
    if isinstance(x, int) or (float(x).is_integer() and abs(x) < 1e15):
        return str(int(x))
    if unit.startswith("rad"):
        for den in (1, 2, 3, 4, 6, 9, 12, 18, 36, 180):
            k = x * den / math.pi
            if abs(k - round(k)) < 1e-9 and 0 < abs(round(k)) <= 2 * den:
                q = fractions.Fraction(round(k), den)
                return f"{'' if q.numerator == 1 else q.numerator}pi" + (
                    "" if q.denominator == 1 else f"/{q.denominator}"
                )
    return f"{x:g}"


@dataclass(frozen=True)
class FieldSpec:
    """One declared field of a config class, as :func:`validate` checks it and the docs list it."""

    config: str
    """The config class's name."""
    name: str
    """The field's name (also its key after ``--set``)."""
    type: str
    """The field's annotation."""
    kind: str
    """'float', 'int', 'bool', 'str', 'tuple' (of ``item``) or 'rule' (checked by hand)."""
    item: str
    """The element kind of a tuple field, else ''."""
    optional: bool
    """Whether None is accepted."""
    meta: dict[str, Any]
    """What :func:`field` declared."""

    @property
    def declared(self) -> bool:
        """Whether the accepted values are declared (bounds, choices, a name, a rule or free)."""
        m = self.meta
        bounds = m["lo"] is not None or m["hi"] is not None or m["choices"] is not None
        return self.kind == "bool" or bounds or bool(m["name"] or m["rule"] or m["free"])

    def _item_ok(self, kind: str, v: Any) -> bool:
        m = self.meta
        if kind == "bool":
            return isinstance(v, bool)
        if m["choices"] is not None:
            return v in m["choices"]
        if kind == "str":
            return isinstance(v, str) and (v != "" or not m["name"])
        ok = (isinstance(v, int) and not isinstance(v, bool)) if kind == "int" else _finite(v)
        lo, hi = m["lo"], m["hi"]
        ok = ok and (lo is None or (v > lo if m["lo_open"] else v >= lo))
        return ok and (hi is None or (v < hi if m["hi_open"] else v <= hi))

    def accepts(self, v: Any) -> bool:
        """Whether ``v`` is an accepted value of the field (always True for a 'rule' field)."""
        if self.kind == "rule" or (self.optional and v is None):
            return True
        if self.kind == "tuple":
            return isinstance(v, tuple) and len(v) > 0 and all(self._item_ok(self.item, x) for x in v)
        return self._item_ok(self.kind, v)

    def _item_rule(self, kind: str, plural: bool) -> str:
        m, unit = self.meta, self.meta["unit"]
        if kind == "bool":
            return "True or False"
        if m["choices"] is not None:
            return ("values among " if plural else "one of ") + ", ".join(
                _num(c) if isinstance(c, float) else str(c) for c in m["choices"]
            )
        if kind == "str":
            return m["name"] or ("strings" if plural else "a string")
        lo, hi = m["lo"], m["hi"]
        what = (
            ("integers" if plural else "an integer") if kind == "int" else ("numbers" if plural else "a finite number")
        )
        if lo is not None and hi is not None and kind == "int":
            rule = f"{what} in {lo}..{hi}"
        elif lo is not None and hi is not None:
            left, right = "(" if m["lo_open"] else "[", ")" if m["hi_open"] else "]"
            rule = f"{'numbers ' if plural else ''}in {left}{_num(lo, unit)}, {_num(hi, unit)}{right}"
        elif lo is not None:
            rule = f"{what} {'>' if m['lo_open'] else '>='} {_num(lo, unit)}"
        elif hi is not None:
            rule = f"{what} {'<' if m['hi_open'] else '<='} {_num(hi, unit)}"
        else:
            return what
        if unit in ("", "-") or (kind == "int" and (lo is None or hi is None)):
            return rule  # "an integer >= 1", not "an integer >= 1 episodes"
        return f"{rule} {unit}"

    @property
    def accepted(self) -> str:
        """The accepted values in words, as a :class:`ConfigError` says them after "must be"."""
        if self.kind == "rule":
            return self.meta["rule"]
        if self.kind == "tuple":
            rule = f"a non-empty tuple of {self._item_rule(self.item, plural=True)}"
        else:
            rule = self._item_rule(self.kind, plural=False)
        rule = f"None or {rule}" if self.optional else rule
        return f"{rule}, and {self.meta['also']}" if self.meta["also"] else rule


_SCALARS = ("float", "int", "bool", "str")
_SPECS: dict[type, tuple[FieldSpec, ...]] = {}


def field_specs(cls: type) -> tuple[FieldSpec, ...]:
    """The declared fields of a config class, in order (cached)."""
    if cls not in _SPECS:
        specs = []
        for f in dataclasses.fields(cls):
            t = str(f.type)
            base = t.removesuffix(" | None")
            item = base[len("tuple[") : -len(", ...]")] if base.startswith("tuple[") and base.endswith(", ...]") else ""
            meta = dict(f.metadata.get("fwflock", {}))
            if not meta:
                raise TypeError(f"{cls.__name__}.{f.name} is declared without fwflock.config.field")
            if meta["rule"]:
                kind = "rule"
            elif base in _SCALARS:
                kind = base
            elif item in _SCALARS:
                kind = "tuple"
            else:
                raise TypeError(f"{cls.__name__}.{f.name}: a {t} field needs a rule= checked by hand")
            specs.append(FieldSpec(cls.__name__, f.name, t, kind, item, base != t, meta))
        _SPECS[cls] = tuple(specs)
    return _SPECS[cls]


def validate(cfg: Any) -> None:
    """Check every declared field of a config dataclass (call it first in ``__post_init__``).

    A list given for a tuple field is stored as a tuple.

    Raises:
        ConfigError: at the first field outside its declared values, naming it and the accepted range.
    """
    for spec in field_specs(type(cfg)):
        v = getattr(cfg, spec.name)
        if spec.kind == "tuple" and isinstance(v, list):
            v = tuple(v)
            object.__setattr__(cfg, spec.name, v)
        _check(spec.accepts(v), spec.config, spec.name, spec.accepted, v)


DYNAMICS_FIELDS = {
    "tau_roll": (0.05, 5.0),
    "tau_speed": (0.05, 10.0),
    "tau_speed_down": (0.05, 10.0),
    "turn_rate_factor": (0.5, 1.5),
}
"""The SimConfig fields that ``ScenarioConfig.dynamics_randomization`` may draw, with their bounds."""
_DYNAMICS_RULE = "'x8', or a list of (field, low, high) with low <= high, within: " + ", ".join(
    f"{k} [{a}, {b}]" for k, (a, b) in DYNAMICS_FIELDS.items()
)
X8_DYNAMICS = (
    ("tau_roll", 0.5, 0.6),
    ("tau_speed", 1.0, 1.2),
    ("tau_speed_down", 1.0, 3.1),
    ("turn_rate_factor", 0.91, 1.0),
)
"""From eq. (1)'s defaults to the X8 fitted in JSBSim (``fwflock highfi-fit``; the fit: docs/jsbsim.md)."""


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

    g: float = field(9.8, lo=0, lo_open=True, unit="m/s^2")
    """Gravitational acceleration alpha_g [m/s^2]. *Table I*."""
    dt: float = field(1.0, lo=0, lo_open=True, unit="s")
    """Decision step [s]: one action per UAV per step. Ours (the paper's tests count seconds as steps)."""
    substeps: int = field(10, lo=1)
    """RK4 sub-steps per decision step. Ours."""
    roll_model: str = field("first_order", choices=ROLL_MODELS)
    """Roll response f_phi: 'first_order' lag, or 'second_order' (natural frequency + damping). Ours."""
    tau_roll: float = field(0.5, lo=0, lo_open=True, unit="s")
    """Time constant tau_phi of the first-order roll response [s]. Ours."""
    roll_omega: float = field(3.0, lo=0, lo_open=True, unit="rad/s")
    """Natural frequency of the second-order roll response [rad/s]. Ours."""
    roll_zeta: float = field(0.8, lo=0, lo_open=True, unit="-")
    """Damping ratio of the second-order roll response [-]. Ours."""
    tau_speed: float = field(1.0, lo=0, lo_open=True, unit="s")
    """Time constant tau_v of the first-order airspeed response f_v [s]. Ours."""
    tau_speed_down: float | None = field(None, lo=0, lo_open=True, unit="s")
    """Time constant of f_v while slowing down (v > v_d) [s]; None (the default): ``tau_speed`` both
    ways. Ours, for an airframe that brakes by drag alone, like the X8 (see docs/jsbsim.md)."""
    turn_rate_factor: float = field(1.0, lo=0.5, hi=1.5, unit="-")
    """Turn-rate factor k in dpsi/dt = -k (g / v) tan(phi) + eta_psi [-]; 1 (the default) is eq. (1).
    Ours, to match a fitted airframe (``fwflock highfi-fit``, see docs/jsbsim.md)."""
    noise_xy: float = field(0.5, lo=0, unit="m/s")
    """Std of the position disturbances eta_x, eta_y [m/s], drawn once per decision step. Ours."""
    noise_psi: float = field(math.radians(1.0), lo=0, unit="rad/s")
    """Std of the heading-rate disturbance eta_psi [rad/s], drawn once per decision step. Ours."""
    leader_noise: bool = field(True)
    """Whether the leader is disturbed too (it flies the same stochastic model). Ours."""
    roll_bound: float = field(math.pi / 6, lo=0, lo_open=True, hi=math.pi / 2, hi_open=True, unit="rad")
    """Roll-setpoint bound r_bd [rad], eq. (4). *Table I*."""
    v_min: float = field(12.0, lo=0, lo_open=True, unit="m/s")
    """Minimum airspeed setpoint v_min [m/s], eq. (5). *Table I*."""
    v_max: float = field(18.0, lo=0, lo_open=True, unit="m/s", also="> v_min")
    """Maximum airspeed setpoint v_max [m/s], eq. (5). *Table I*."""
    max_roll_action: float = field(math.pi / 18, lo=0, lo_open=True, unit="rad")
    """Roll action bound [rad]: a_r in [-max_roll_action, max_roll_action]. Sec. II-C-2."""
    max_speed_action: float = field(1.0, lo=0, lo_open=True, unit="m/s")
    """Speed action bound [m/s]: a_v in [-max_speed_action, max_speed_action]. Sec. II-C-2."""
    clip_actions: bool = field(True)
    """Clip actions into the action box before eqs. (4)-(5); if False, out-of-box actions raise."""
    dtype: str = field("float32", choices=DTYPES)
    """Floating-point type of every simulator tensor: 'float32' or 'float64'."""
    leader_setpoint_obs: str = field("coming", choices=LEADER_SETPOINT_OBS)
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
        validate(self)
        _check(self.v_max > self.v_min, "SimConfig", "v_max", f"> v_min={self.v_min}", self.v_max)


@dataclass(frozen=True)
class ScenarioConfig:
    """Squad size, initial states and episode length. Sec. IV-A, plus our choices."""

    min_followers: int = field(3, lo=1)
    """Fewest followers n drawn per episode. Sec. IV-A (n drawn from 3..10)."""
    max_followers: int = field(10, lo=1, also=">= min_followers")
    """Most followers n drawn per episode; also the number of follower slots N. Sec. IV-A."""
    max_steps: int = field(60, lo=1, unit="steps")
    """Decision steps per episode N_s (60 in training, 180 in the paper's tests). Sec. IV-A."""
    leader: str = field("random", name="a leader name, a key of fwflock.sim.LEADERS")
    """Leader model, a key of ``fwflock.sim.LEADERS``: 'random' draws uniform actions as in the paper
    (Sec. IV-B); 'path' flies random pre-planned paths (the ``path_*`` fields); 'mixture' picks one
    of ``leader_mixture`` per episode; the leader suite's named paths are listed in ``LEADER_SUITE``."""
    leader_mixture: tuple[tuple[str, float], ...] = field(
        (("random", 0.5), ("path", 0.5)),
        rule="a non-empty list of (leader name, weight) pairs, weights finite, >= 0 and not all 0",
    )
    """For ``leader='mixture'``: (leader name, weight) pairs; each episode's leader is drawn with
    probability weight / sum of weights. Also accepts a dict {name: weight}. Ours."""
    path_min_bank: float = field(
        math.radians(5.0), lo=0, hi=math.pi / 2, hi_open=True, unit="rad", also="<= path_max_bank"
    )
    """For ``leader='path'``: smallest roll setpoint of a turning segment [rad]. Ours."""
    path_max_bank: float = field(
        math.radians(25.0),
        lo=0,
        lo_open=True,
        hi=math.pi / 2,
        hi_open=True,
        unit="rad",
        also="<= roll_bound when the flock is built",
    )
    """Largest roll setpoint of a turning segment [rad], at most r_bd (SimConfig.roll_bound). Ours."""
    path_segment_min: int = field(10, lo=1, unit="steps")
    """Shortest segment of constant roll setpoint [decision steps]. Ours."""
    path_segment_max: int = field(40, lo=1, unit="steps", also=">= path_segment_min")
    """Longest segment of constant roll setpoint [decision steps]. Ours."""
    path_straight_prob: float = field(0.3, lo=0, hi=1, unit="-")
    """Probability that a segment is a straight leg (roll setpoint 0). Ours."""
    path_speed_change_prob: float = field(0.5, lo=0, hi=1, unit="-")
    """Probability that a segment starts with a new airspeed setpoint, uniform in [path_speed_min,
    path_speed_max]; otherwise it keeps the previous one. Ours."""
    path_speed_min: float = field(12.0, lo=0, lo_open=True, unit="m/s", also=">= v_min when the flock is built")
    """Lowest airspeed setpoint of a path [m/s], at least v_min. Ours."""
    path_speed_max: float = field(
        18.0, lo=0, lo_open=True, unit="m/s", also=">= path_speed_min and <= v_max when the flock is built"
    )
    """Highest airspeed setpoint of a path [m/s], at most v_max. Ours."""
    init_radius_min: float = field(100.0, lo=0, unit="m")
    """Followers start at a distance [m] from the leader drawn uniformly from [min, max]. Ours."""
    init_radius_max: float = field(150.0, lo=0, unit="m", also=">= init_radius_min")
    """See ``init_radius_min`` [m]. Ours."""
    init_heading_spread: float = field(math.pi / 6, lo=0, hi=math.pi, unit="rad")
    """Follower headings start uniform within +-this of the leader's heading [rad]. Ours."""
    init_min_separation: float = field(20.0, lo=0, unit="m")
    """Minimum pairwise distance between followers at spawn [m] (best effort if crowded). Ours."""
    init_speed_min: float = field(12.0, lo=0, lo_open=True, unit="m/s")
    """Initial airspeeds [m/s] (leader and followers) are uniform in [min, max]. Ours."""
    init_speed_max: float = field(18.0, lo=0, lo_open=True, unit="m/s", also=">= init_speed_min")
    """See ``init_speed_min`` [m/s]. Ours."""
    spawn_candidates: int = field(32, lo=1)
    """Candidate positions tried per follower when enforcing the spawn separation. Ours."""
    dynamics_randomization: tuple[tuple[str, float, float], ...] | str = field((), rule=_DYNAMICS_RULE)
    """Per-episode randomization of the kinematic model: (SimConfig field, low, high) triples, each
    field drawn uniformly per flock at every reset, the same for all its UAVs; fields:
    ``DYNAMICS_FIELDS``. ``'x8'`` names ``X8_DYNAMICS``, the ranges between eq. (1)'s defaults and
    the X8 fitted in JSBSim. Empty (the default): the fixed model of ``SimConfig``. Ours."""
    wind_max: float = field(0.0, lo=0, hi=20, unit="m/s")
    """Steady wind per episode [m/s]: speed uniform between 0 and wind_max, direction uniform, the same for
    every UAV of a flock and held for the episode. Ground velocity = air velocity + wind, in eq. (1)'s
    rows 1-2 for every UAV, the leader included. 0 (the default): the paper's model, no wind. Ours."""
    gust_sigma: float = field(0.0, lo=0, hi=5, unit="m/s")
    """Gusts on top of the steady wind: per UAV and axis an Ornstein-Uhlenbeck process of this
    stationary standard deviation [m/s], held over each decision step; 0 (the default): none. Ours,
    sized from JSBSim's Dryden turbulence (MIL-F-8785C; see docs/model.md)."""
    gust_tau: float = field(5.0, lo=0, lo_open=True, hi=600, unit="s")
    """Correlation time of the gusts [s] (the Dryden length scale over the airspeed). Ours."""

    def __post_init__(self) -> None:
        validate(self)
        c = "ScenarioConfig"
        for low, high in (
            ("min_followers", "max_followers"), ("path_segment_min", "path_segment_max"),
            ("path_speed_min", "path_speed_max"), ("init_radius_min", "init_radius_max"),
            ("init_speed_min", "init_speed_max"),
        ):  # fmt: skip
            a, b = getattr(self, low), getattr(self, high)
            _check(b >= a, c, high, f">= {low}={a}", b)
        _check(
            self.path_min_bank <= self.path_max_bank, c, "path_min_bank",
            f"in [0, path_max_bank={self.path_max_bank:.4f}] rad", self.path_min_bank,
        )  # fmt: skip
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


@dataclass(frozen=True)
class RewardConfig:
    """Reward of eqs. (6)-(8) and the collision metric. Values from Table I and Sec. IV-B."""

    d1: float = field(40.0, lo=0, lo_open=True, unit="m")
    """Inner radius of the desired annulus d_1 [m]; also the collision-penalty radius, eq. (7). *Table I*."""
    d2: float = field(65.0, lo=0, lo_open=True, unit="m", also="> d1")
    """Outer radius of the desired annulus d_2 [m]. *Table I*."""
    omega: float = field(0.05, lo=0, unit="1/m")
    """Tuning parameter omega of eq. (6) [1/m]. *Table I*."""
    m: float = field(2.0, lo=0, lo_open=True, unit="-")
    """Tuning parameter m of eqs. (6)-(7) [-]. *Table I*."""
    collision_distance: float = field(2.0, lo=0, lo_open=True, unit="m")
    """Two followers closer than this have collided, for the collision-rate metric [m]. Sec. IV-B."""

    def __post_init__(self) -> None:
        validate(self)
        _check(self.d2 > self.d1, "RewardConfig", "d2", f"> d1={self.d1}", self.d2)


@dataclass(frozen=True)
class RuleConfig:
    """Gains of the non-learned reference controller (``fwflock.eval.rule``). All ours.

    A potential-field leader-follower law with separation: each follower steers toward a velocity
    made of the leader's velocity, a radial pull toward the middle of the annulus [d1, d2], and a
    push away from other followers closer than ``separation_radius``.
    """

    radial_gain: float = field(0.1, lo=0, unit="1/s")
    """Radial pull toward rho* = (d1 + d2) / 2: desired radial speed per metre of error [1/s]."""
    max_radial_speed: float = field(6.0, lo=0, unit="m/s")
    """Cap of the radial correction [m/s]."""
    separation_radius: float = field(20.0, lo=0, unit="m")
    """Other followers closer than this push the follower away [m]."""
    separation_gain: float = field(3.0, lo=0, unit="m/s")
    """Push at distance d: gain * (radius / d - 1), along the line between the two [m/s]."""
    heading_gain: float = field(0.3, lo=0, unit="1/s")
    """Desired turn rate per radian of heading error [1/s]."""

    def __post_init__(self) -> None:
        validate(self)


TURBULENCE = ("none", "light", "moderate", "severe")


@dataclass(frozen=True)
class HighFiConfig:
    """The JSBSim transfer test (``fwflock highfi``, paper Sec. IV-C). All ours unless marked.

    Each UAV is a Skywalker X8 in JSBSim with an autopilot (roll, airspeed and altitude hold) that
    tracks the setpoints of eqs. (4)-(5); the followers' policy runs at 1 / SimConfig.dt.
    """

    followers: int = field(5, lo=1, hi=10)
    """Followers flying the policy (Sec. IV-C uses 5)."""
    duration: float = field(200.0, lo=0, lo_open=True, hi=86_400, unit="s")
    """Flight time [s]."""
    jsbsim_rate: float = field(100.0, lo=0, lo_open=True, unit="Hz")
    """JSBSim integration rate [Hz]; the autopilot runs at every step."""
    altitude: float = field(100.0, lo=0, lo_open=True, unit="m")
    """Altitude of every UAV [m above sea level], held by each autopilot."""
    wind_speed: float = field(0.0, lo=0, hi=15, unit="m/s")
    """Steady wind speed [m/s]."""
    wind_from: float = field(270.0, free=True, unit="deg")
    """Direction the steady wind blows from [deg, clockwise from north]."""
    turbulence: str = field("none", choices=TURBULENCE)
    """JSBSim's MIL-F-8785C / MIL-HDBK-1797 Dryden turbulence: none, light, moderate or severe."""
    wind_ramp: float = field(0.0, lo=0, hi=120, unit="s")
    """Seconds over which the steady wind rises linearly from 0 after each UAV's still-air trim (0:
    at once, which steps each UAV's airspeed by the wind's component along its heading). Ours."""
    drift_noise: float = field(0.5, lo=0, hi=10, unit="m/s")
    """Standard deviation, per axis and decision step, of the noise on each follower's drift as the
    shield's ground tracks (ShieldConfig.ground) receive it: the aircraft's reported ground velocity
    less its true airspeed along its heading, as an autopilot estimates the wind it flies in, never
    the simulator's wind. Ours."""
    leader_roll_schedule: tuple[float, ...] = field(
        (0.0, 15.0, 0.0, -15.0, 0.0, 20.0, -10.0, 0.0), lo=-30, hi=30, unit="deg"
    )
    """Leader roll setpoints [deg], each held for ``leader_segment`` seconds, then repeated."""
    leader_segment: float = field(25.0, lo=0, lo_open=True, unit="s")
    """Seconds per leader roll setpoint and between the leader's random speed changes [s]."""

    def __post_init__(self) -> None:
        validate(self)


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

    margin: float = field(8.0, lo=0, lo_open=True, hi=100, unit="m")
    """Predicted closest approach below which the shield takes over [m]."""
    horizon: float = field(4.0, lo=0, lo_open=True, hi=30, unit="s")
    """Prediction horizon [s]."""
    resolution: float = field(0.25, lo=0, lo_open=True, unit="s", also="<= horizon")
    """Time between predicted samples [s]."""
    roll_levels: int = field(3, lo=1, hi=9)
    """Candidate roll actions: this many, evenly over [-a_r, a_r] (3: -a_r, 0, +a_r)."""
    speed_levels: int = field(3, lo=1, hi=9)
    """Candidate airspeed actions: this many, evenly over [-a_v, a_v]."""
    stale_margin: float = field(2.0, lo=0, hi=50, unit="m")
    """Margin added per step of age of another follower's last received state [m]."""
    stale_levels: int = field(1, lo=1, hi=9)
    """Hypotheses per axis for another follower whose state is ``age`` steps old: it may have
    changed its roll and airspeed setpoints by up to ``age`` actions since, so the prediction flies
    it with each of this many roll changes evenly over [-age a_r, age a_r] times as many airspeed
    changes over [-age a_v, age a_v], and keeps the closest (1: it holds, as with fresh states)."""

    ground: bool = field(True)
    """Predict ground tracks where the caller knows each follower's drift (its ground velocity less its
    air velocity: the wind it flies in, which an autopilot estimates, as ArduPilot's WIND message
    does): each other follower then also moves by its drift less the ego's, held over the horizon. A
    wind common to the squad cancels in that difference; what is left is the turbulence each UAV
    meets on its own. Off, or without drift (the kinematic model in calm air), the prediction is
    eq. (1) alone."""
    drift_error: float = field(1.0, lo=0, hi=10, unit="m/s")
    """With drift (``ground``), the error allowed for holding it over the horizon: a sample t seconds
    ahead must keep ``margin + drift_error * t`` [m/s]."""

    react: str = field("fallback", choices=REACTS)
    """Whether the prediction also doubts the others' coming action, which no link can carry (each
    follower chooses it at the same moment): ``off``: they hold (or fly their sent intent); with
    ``fallback`` (the default) or ``always`` each other follower also flies each of
    ``max(stale_levels, 3)`` x as many roll and airspeed changes of up to one action more than its
    age allows, and the closest counts, when the shield chooses its manoeuvre (``fallback``) or also
    when it decides whether to take over (``always``: it takes over far more often, for a user who
    would rather trade reward for room). The manoeuvre is then the best against whatever the other
    does. See docs/safety.md."""

    def __post_init__(self) -> None:
        validate(self)
        _check(
            self.resolution <= self.horizon, type(self).__name__, "resolution", f"<= horizon={self.horizon}",
            self.resolution,
        )  # fmt: skip


@dataclass(frozen=True)
class LinkConfig:
    """The radio links between the UAVs (:mod:`fwflock.safety.links`). All ours; the paper's are perfect.

    Every UAV broadcasts its state once per decision step; each follower builds its observation
    (eqs. 2-3) from what it has received: its own state exactly, the others' and the leader's as
    they arrived over each link.
    """

    delay: int = field(0, lo=0, hi=10, unit="steps")
    """Steps between sending and receiving, on every link (a state arrives ``delay`` steps old)."""
    loss: float = field(0.0, lo=0, hi=1, hi_open=True, unit="-")
    """Probability that a packet is lost, independently per link and step; the last received value is held."""
    position_noise: float = field(0.0, lo=0, hi=100, unit="m")
    """Standard deviation of the noise on each received x and y [m]."""
    dead_reckoning: bool = field(True)
    """Each packet carries its send time, and the receiver carries every received state forward by
    its age under eq. (1), holding the sender's roll and airspeed (the leader's: its setpoints)."""
    intent: bool = field(True)
    """Each follower's packet also carries the setpoints it chose to fly from its send time (as the
    leader's carries its own, eq. 2), and dead reckoning flies those instead of holding roll and
    airspeed. Ours; on by default (why: docs/safety.md); off, packets carry states only."""
    commands: bool = field(True)
    """The ground station sends each of the operator's commands to the whole squad as it sends it to
    the leader, so that every follower receives it (unless its copy is lost, with probability
    ``loss``; the last one received is held) when the leader starts to fly it, instead of a
    ``delay`` later in the leader's own broadcast. The followers then see the leader's setpoints
    (s_6^e, s_9^e) as they are flown, and dead reckoning flies them. Ours; on by default, as a
    station that watches the squad has a link to every follower (fwflock's own does; see
    docs/safety.md). Off, the paper's relay: the station talks to the leader alone, and the
    followers hear each command in the leader's broadcast."""

    @property
    def perfect(self) -> bool:
        return self.delay == 0 and self.loss == 0.0 and self.position_noise == 0.0

    def __post_init__(self) -> None:
        validate(self)


GCS_BACKENDS = ("kinematic", "jsbsim", "mavlink")
TIME_FACTORS = (1.0, 2.0, 5.0, 10.0)


@dataclass(frozen=True)
class GcsConfig:
    """The browser ground control station (``fwflock gcs``). All ours: the paper's station is not described.

    The simulation runs at the decision rate (``SimConfig.dt``) in real time times ``time_factor``;
    the page is sent the squad's state ``display_hz`` times per wall-clock second.
    """

    followers: int = field(6, lo=0, hi=20, also="<= max_followers")
    """Followers in the sky at the start (and after a reset)."""
    max_followers: int = field(20, lo=1, hi=20)
    """Most followers the squad may hold; joins beyond it are refused."""
    backend: str = field("kinematic", choices=GCS_BACKENDS)
    """``kinematic`` (eq. 1), ``jsbsim`` (X8s with their autopilots; wind and turbulence from HighFiConfig) or
    ``mavlink`` (the vehicles of a ``vehicles.json`` over MAVLink, flown by their companions; the station
    shows them and flies the leader, :mod:`fwflock.gcs.mavlink`)."""
    time_factor: float = field(1.0, choices=TIME_FACTORS)
    """Simulated seconds per wall-clock second at the start: one of 1, 2, 5, 10."""
    display_hz: float = field(20.0, lo=1, hi=60, unit="Hz")
    """State messages per wall-clock second to each page."""
    roll_step_deg: float = field(5.0, lo=0, lo_open=True, hi=30, unit="deg")
    """Roll setpoint change per left/right key press [deg]."""
    speed_step: float = field(1.0, lo=0, lo_open=True, hi=6, unit="m/s")
    """Airspeed setpoint change per up/down key press [m/s]."""
    max_message_bytes: int = field(1024, lo=64, unit="bytes")
    """Largest accepted client message [bytes]; a larger one gets an error."""
    max_messages_per_s: float = field(20.0, lo=0, lo_open=True, unit="1/s")
    """Sustained client message rate; bursts of ``message_burst`` are allowed. Past that: closed."""
    message_burst: int = field(40, lo=1)
    """Messages a client may send at once before the rate limit applies."""
    max_clients: int = field(8, lo=2)
    """Pages connected at once. A new page past it replaces the longest-idle page that does not
    hold the stick, so the holder and a new page always get in."""
    record_steps: int = field(36_000, lo=1, unit="steps")
    """Decision steps kept for the download (10 h at 1 s); older ones are dropped."""
    stick_timeout: float = field(3.0, lo=0, lo_open=True, hi=600, unit="s")
    """Wall-clock seconds with nobody holding the stick, or with the holder's page silent, before the
    leader falls back to the safe command: wings level at mid airspeed [s]."""
    handshake_timeout: float = field(10.0, lo=0, lo_open=True, hi=600, unit="s")
    """Wall-clock seconds a new connection may take to send its request before it is closed [s]."""
    max_catch_up_steps: int = field(10, lo=0, unit="steps")
    """Decision steps the engine flies back to back to make up simulated time after a stall; a longer
    stall is dropped, counted and shown to every page."""

    def __post_init__(self) -> None:
        validate(self)
        _check(
            self.followers <= self.max_followers, "GcsConfig", "followers", f"an integer in 0..{self.max_followers}",
            self.followers,
        )  # fmt: skip


ACTIVATIONS = ("relu", "tanh", "elu", "sigmoid", "identity")


@dataclass(frozen=True)
class NetConfig:
    """Actor and critic (Fig. 3) and the set embeddings (Fig. 2, Table II baselines).

    The paper's Figs. 2-3 give the structure but not legible widths; the widths here are ours
    unless a field says otherwise.
    """

    embedding: str = field("semp", name="an embedding name, a key of fwflock.nets.EMBEDDINGS")
    """Set embedding of s^o, a key of ``fwflock.nets.EMBEDDINGS`` (semp, cnnmp, lstm, sa)."""
    se_hidden: int = field(64, lo=1)
    """Width of the dense ReLU layer on s^e (Fig. 3). Ours."""
    trunk: tuple[int, ...] = field((256, 128, 64), lo=1)
    """Widths of the three dense layers after the merge (Fig. 3: "3 dense layers"). Ours."""
    trunk_activations: tuple[str, ...] = field(
        ("relu", "relu", "tanh"), choices=ACTIVATIONS, also="one per trunk layer"
    )
    """Activations of the trunk's layers (Fig. 3: "different activation functions"). Ours."""
    conv_channels: tuple[int, ...] = field((64, 64), lo=1, also="two of them (Conv1, Conv2)")
    """Filters of Conv1 and Conv2 in SEMP/CNNMP; the last is the embedding size (64, Sec. IV-B)."""
    conv_activation: str = field("relu", choices=ACTIVATIONS)
    """Activation after each SEMP/CNNMP convolution. Ours."""
    se_reduction: int = field(4, lo=1, also="<= min(conv_channels)")
    """SE excitation bottleneck: hidden width = channels / se_reduction. Ours (Hu et al. use 16)."""
    lstm_hidden: int = field(64, lo=1)
    """LSTM cells (Sec. IV-B: 64, matching SEMP's embedding)."""
    sa_mlp1: tuple[int, ...] = field((150, 100), lo=1)
    """SA (Chen et al., ICRA 2019) mlp1 widths, ReLU after each."""
    sa_mlp2: tuple[int, ...] = field((100, 50), lo=1)
    """SA mlp2 widths; the last is the embedding size."""
    sa_attention: tuple[int, ...] = field((100, 100), lo=1)
    """SA attention hidden widths; a final linear layer gives one score per follower."""

    def __post_init__(self) -> None:
        validate(self)
        c = "NetConfig"
        _check(len(self.conv_channels) == 2, c, "conv_channels", "two filter counts (Conv1, Conv2)", self.conv_channels)
        _check(
            len(self.trunk_activations) == len(self.trunk), c, "trunk_activations",
            f"a tuple of {len(self.trunk)} activations, one per trunk layer", self.trunk_activations,
        )  # fmt: skip
        _check(
            self.se_reduction <= min(self.conv_channels), c, "se_reduction",
            f"an integer in [1, {min(self.conv_channels)}]", self.se_reduction,
        )  # fmt: skip


SIGMA_UNITS = ("half_range", "absolute")


@dataclass(frozen=True)
class TrainConfig:
    """PS-CACER (Algorithm 1) and the run around it. Defaults are the paper's (Sec. IV-A, Table I)."""

    episodes: int = field(30000, lo=1)
    """Training episodes M. Sec. IV-A."""
    steps: int = field(60, lo=1, unit="steps")
    """Decision steps per episode N_s. Sec. IV-A."""
    batch_size: int = field(64, lo=1, unit="transitions")
    """Minibatch N_b sampled from the replay memory per update. Sec. IV-A."""
    buffer_size: int = field(100000, lo=1, unit="transitions", also=">= batch_size")
    """Replay memory capacity N (transitions of all followers). *Table I*."""
    gamma: float = field(0.95, lo=0, hi=1, hi_open=True, unit="-")
    """Discount factor gamma. *Table I*."""
    lr_actor: float = field(1e-3, lo=0, lo_open=True, hi=1)
    """Adam learning rate of the actor. Sec. IV-A."""
    lr_critic: float = field(1e-4, lo=0, lo_open=True, hi=1)
    """Adam learning rate of the critic. Sec. IV-A."""
    sigma_start: float = field(0.5, lo=0, also="> 0 when sigma_end > 0")
    """Exploration noise std at episode 0, in the units of ``sigma_units``. Sec. IV-A."""
    sigma_end: float = field(0.05, lo=0)
    """Exploration noise std after ``sigma_episodes``, held from then on. Sec. IV-A."""
    sigma_episodes: int = field(2000, lo=0, unit="episodes")
    """Episodes over which sigma anneals exponentially from start to end. Sec. IV-A."""
    sigma_units: str = field("absolute", choices=SIGMA_UNITS)
    """What sigma is measured in; the paper does not say. ``absolute`` (the default): the actions' own
    units, rad for a_r and m/s for a_v, so sigma = 0.05 is 0.05 rad of roll (0.29 of its half-range
    pi/18). ``half_range``: each action's half-range, so sigma = 0.05 is 0.0087 rad of roll. Ours;
    why ``absolute`` is the default: docs/research/exploration-units.md. Runs saved before this field
    existed used ``half_range``."""
    update_every: int = field(1, lo=1, unit="steps")
    """Decision steps between updates (Algorithm 1: 1, an update at every step)."""
    reward_scale: float = field(1.0, lo=0, lo_open=True, unit="-")
    """Rewards are multiplied by this inside the learner [-]; 1 (the default) is the paper. Ours: the
    positive-TD set is the same for a critic of matching scale, which a smaller one reaches in fewer
    updates (the ``scaled`` preset: docs/training.md)."""
    near_penalty: float = field(0.0, lo=0)
    """Optional penalty added to eq. (8) inside the learner, ours: ``-near_penalty * max(0, 1 -
    min_gap / near_distance)``, where min_gap is the distance to the nearest other follower, so a
    pair at contact costs near_penalty (in eq. (8)'s units, before ``reward_scale``) and one at
    ``near_distance`` nothing. Eq. (7)'s penalty grows by only m = 2 per metre all the way from d1
    = 40 m to 0, so it barely tells a 10 m pass from a collision. 0 (the paper): off. Logged and
    evaluated rewards are always eq. (8) alone."""
    near_distance: float = field(5.0, lo=0, lo_open=True, unit="m")
    """Range of the ``near_penalty`` [m]."""
    learning_starts: int = field(64, lo=1, unit="transitions", also=">= batch_size")
    """Transitions in the replay memory before the first update (ours; >= batch_size)."""
    window: int = field(100, lo=1, unit="episodes")
    """Episodes averaged for the logged average reward G_Avg, eq. (9) (N_e = 100)."""
    log_every: int = field(10, lo=1, unit="episodes")
    """Episodes between log rows (TensorBoard and CSV)."""
    checkpoint_every: int = field(500, lo=1, unit="episodes")
    """Episodes between checkpoints (also written on Ctrl-C / SIGTERM and at the end)."""
    snapshot_every: int = field(0, lo=0, unit="episodes")
    """Episodes between kept copies of each run's actor, ``RUN/snapshots/actor_ep<E>.safetensors``
    (0: none), for learning curves measured on held-out flocks (``experiments/learning_curves.py``)."""
    compile: bool = field(False)
    """Train on the fused engine (``fwflock.train.fused.FusedLearner``: the whole update as one
    compiled graph) with the environment step and acting compiled too, after a one-off compile.
    Ours, for speed (timings: docs/speed.md)."""
    threads: int = field(1, lo=1)
    """torch CPU threads per process."""
    flush_denormal: bool = field(True)
    """Flush subnormal floats to zero on the CPU (``torch.set_flush_denormal``). Ours, for speed: over a
    long run, Adam's moments of weights whose gradient stays at zero (dead ReLU units) decay into the
    subnormal range below 1.2e-38, where x86 arithmetic is many times slower (docs/speed.md). Values
    that small cannot change an Adam step (sqrt(v) is far below eps = 1e-8), so the update is the same."""

    def __post_init__(self) -> None:
        validate(self)
        c = "TrainConfig"
        _check(
            self.sigma_start > 0 or self.sigma_end == 0, c, "sigma_start",
            "> 0 when sigma_end > 0 (exponential schedule)", self.sigma_start,
        )  # fmt: skip
        _check(
            self.buffer_size >= self.batch_size, c, "buffer_size", f">= batch_size={self.batch_size}", self.buffer_size
        )
        _check(
            self.learning_starts >= self.batch_size, c, "learning_starts",
            f"an integer >= batch_size={self.batch_size}", self.learning_starts,
        )  # fmt: skip


ENV_CONFIGS = (SimConfig, ScenarioConfig, RewardConfig)
SET_CONFIGS = (*ENV_CONFIGS, TrainConfig, NetConfig)
"""The configs whose fields ``--set KEY=VALUE`` reaches, by field name: ``fwflock fly`` the first
three (:func:`split_overrides`), ``fwflock train`` all five. No field name is in two of them."""


def field_docs(cls: type) -> dict[str, str]:
    """The attribute docstrings of a config class (the string literal after each field), cleaned."""
    import ast
    import inspect
    import textwrap

    body = ast.parse(textwrap.dedent(inspect.getsource(cls))).body[0].body
    docs = {}
    for node, after in itertools.pairwise(body):
        doc = after.value.value if isinstance(after, ast.Expr) and isinstance(after.value, ast.Constant) else None
        if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name) and isinstance(doc, str):
            docs[node.target.id] = inspect.cleandoc(doc)
    return docs


_ABBREVIATIONS = ("eq.", "eqs.", "sec.", "fig.", "figs.", "refs.", "e.g.", "i.e.", "vs.")


def _summary(doc: str) -> str:
    """A docstring's first line, or its first sentence where that runs on to the next lines."""
    if "\n" not in doc:
        return doc
    text = " ".join(doc.split("\n\n")[0].split())
    for m in re.finditer(r"\.(?=\s|$)", text):
        word = text[: m.end()].rsplit(" ", 1)[-1].lstrip("(").lower()
        if word not in _ABBREVIATIONS:
            return text[: m.end()]
    return text


def _show(v: Any, unit: str) -> str:
    if isinstance(v, str):
        return v
    if isinstance(v, float) and "pi" in _num(v, unit):
        return f"{v:.6g} ({_num(v, unit)})"
    return f"{v:.6g}" if isinstance(v, float) and len(repr(v)) > 8 else repr(v)


def describe_fields(configs: tuple[type, ...] = SET_CONFIGS) -> list[dict[str, str]]:
    """One row per field of ``configs``, in order, for the settings reference (docs/settings.md).

    Returns:
        Dicts with ``key`` (the field's name, as typed after ``--set``), ``config``, ``type``, ``unit``,
        ``accepted`` (as a :class:`ConfigError` words it), ``default`` and ``doc`` (the docstring's
        first line, or first sentence).
    """
    rows = []
    for cls in configs:
        docs = field_docs(cls)
        defaults = {f.name: f.default for f in dataclasses.fields(cls)}
        for spec in field_specs(cls):
            unit = spec.meta["unit"]
            rows.append(
                {
                    "key": spec.name,
                    "config": spec.config,
                    "type": spec.type,
                    "unit": unit,
                    "accepted": spec.accepted,
                    "default": _show(defaults[spec.name], unit),
                    "doc": _summary(docs.get(spec.name, "")),
                }
            )
    return rows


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
