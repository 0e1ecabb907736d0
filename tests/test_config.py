import dataclasses
import math

import pytest
import torch

import fwflock
from fwflock.config import (
    SET_CONFIGS,
    ConfigError,
    GcsConfig,
    HighFiConfig,
    LinkConfig,
    NetConfig,
    RewardConfig,
    RuleConfig,
    ScenarioConfig,
    SimConfig,
    TrainConfig,
    describe_fields,
    field_specs,
    split_overrides,
)


@pytest.mark.parametrize(
    ("cls", "kwargs", "field"),
    [
        (RewardConfig, {"d1": 70.0}, "d2"),
        (RewardConfig, {"d1": 65.0}, "d2"),
        (RewardConfig, {"omega": -1.0}, "omega"),
        (SimConfig, {"v_min": 18.0}, "v_max"),
        (SimConfig, {"v_min": 20.0, "v_max": 15.0}, "v_max"),
        (SimConfig, {"noise_xy": -0.1}, "noise_xy"),
        (SimConfig, {"noise_psi": -0.1}, "noise_psi"),
        (SimConfig, {"noise_xy": math.nan}, "noise_xy"),
        (SimConfig, {"tau_roll": 0.0}, "tau_roll"),
        (SimConfig, {"substeps": 0}, "substeps"),
        (SimConfig, {"roll_model": "third_order"}, "roll_model"),
        (SimConfig, {"roll_bound": 2.0}, "roll_bound"),
        (ScenarioConfig, {"min_followers": 0}, "min_followers"),
        (ScenarioConfig, {"min_followers": 5, "max_followers": 4}, "max_followers"),
        (ScenarioConfig, {"init_radius_min": 200.0}, "init_radius_max"),
    ],
)
def test_bad_values_name_the_field(cls, kwargs, field):
    with pytest.raises(ConfigError, match=rf"{cls.__name__}\.{field} must be"):
        cls(**kwargs)


def test_error_is_one_line_with_value():
    with pytest.raises(ConfigError) as e:
        SimConfig(noise_xy=-0.5)
    msg = str(e.value)
    assert "\n" not in msg and "-0.5" in msg and ">= 0" in msg


def test_defaults_match_table_one():
    r, s = RewardConfig(), SimConfig()
    assert (r.d1, r.d2, r.omega, r.m) == (40.0, 65.0, 0.05, 2.0)
    assert (s.g, s.roll_bound, s.v_min, s.v_max) == (9.8, math.pi / 6, 12.0, 18.0)
    assert (s.max_roll_action, s.max_speed_action) == (math.pi / 18, 1.0)


def test_split_overrides_routes_and_rejects_unknown():
    sim, sc, rw = split_overrides({"noise_xy": 0.0, "max_steps": 7, "d2": 80.0})
    assert sim.noise_xy == 0.0 and sc.max_steps == 7 and rw.d2 == 80.0
    with pytest.raises(ConfigError, match="unknown environment setting 'nope'"):
        split_overrides({"nope": 1})


def test_n_followers_below_one_rejected():
    with pytest.raises(ConfigError, match="n_followers"):
        fwflock.make_parallel_env(n_followers=0)
    env = fwflock.FlockEnv(2, seed=0)
    with pytest.raises(ConfigError, match="n_followers"):
        env.reset(n_followers=0)
    with pytest.raises(ConfigError, match="batch_size"):
        fwflock.FlockEnv(0)


def test_non_finite_actions_rejected():
    env = fwflock.FlockEnv(2, scenario=ScenarioConfig(min_followers=3, max_followers=3), seed=0)
    env.reset()
    a = torch.zeros(2, 3, 2)
    a[1, 2, 0] = math.nan
    with pytest.raises(ValueError, match="flock 1, follower slot 2"):
        env.step(a)
    a[1, 2, 0] = math.inf
    with pytest.raises(ValueError, match="finite"):
        env.step(a)
    with pytest.raises(ValueError, match="shape"):
        env.step(torch.zeros(2, 4, 2))


@pytest.mark.parametrize(
    "value",
    [
        "x9",
        [("g", 1.0, 2.0)],
        [("tau_roll", 0.6, 0.5)],
        [("tau_roll", math.nan, 0.6)],
        [("turn_rate_factor", 0.2, 1.0)],
        [("tau_roll", 0.5, 0.6), ("tau_roll", 0.5, 0.6)],
    ],
)
def test_bad_dynamics_randomization_names_the_field(value):
    with pytest.raises(ConfigError, match="dynamics_randomization"):
        ScenarioConfig(dynamics_randomization=value)


def test_dynamics_randomization_round_trips_through_json():
    import json

    from fwflock.config import X8_DYNAMICS, scenario_config_from_json

    sc = ScenarioConfig(dynamics_randomization="x8")
    assert sc.dynamics_randomization == X8_DYNAMICS
    back = scenario_config_from_json(json.loads(json.dumps(dataclasses.asdict(sc))))
    assert back == sc
    with pytest.raises(ConfigError, match="turn_rate_factor"):
        SimConfig(turn_rate_factor=2.0)
    with pytest.raises(ConfigError, match="tau_speed_down"):
        SimConfig(tau_speed_down=0.0)


# Every field declares its accepted values next to it (fwflock.config.field), one validator checks
# them, and the --set reference (docs/settings.md) is generated from the same declarations.

DECLARED = (*SET_CONFIGS, RuleConfig, HighFiConfig, LinkConfig, GcsConfig)


def _outside(spec):
    """Values just outside each declared numeric bound of a field, as the field would be given them."""
    m, integer = spec.meta, "int" in (spec.kind, spec.item)
    out = []
    if m["lo"] is not None:
        out.append(m["lo"] if m["lo_open"] else (m["lo"] - 1 if integer else math.nextafter(m["lo"], -math.inf)))
    if m["hi"] is not None:
        out.append(m["hi"] if m["hi_open"] else (m["hi"] + 1 if integer else math.nextafter(m["hi"], math.inf)))
    return [(x,) if spec.kind == "tuple" else x for x in out]


def _wrong_kind(spec):
    if spec.meta["choices"] is not None or spec.kind == "bool":
        return ("nope",) if spec.kind == "tuple" else "nope"
    bad = {"float": math.nan, "int": 1.5, "str": ""}[spec.item or spec.kind]
    return (bad,) if spec.kind == "tuple" else bad


SPECS = [(cls, spec) for cls in DECLARED for spec in field_specs(cls)]
OUTSIDE = [(cls, s.name, v, s.accepted) for cls, s in SPECS for v in _outside(s)]
WRONG = [(cls, s.name, _wrong_kind(s)) for cls, s in SPECS if s.kind != "rule" and not s.meta["free"]]


@pytest.mark.parametrize("cls", DECLARED, ids=lambda c: c.__name__)
def test_every_field_declares_its_accepted_values(cls):
    undeclared = [s.name for s in field_specs(cls) if not s.declared]
    assert not undeclared, f"{cls.__name__}: give these bounds, choices, a name, a rule or free=True: {undeclared}"
    cls()  # the defaults are accepted


@pytest.mark.parametrize(("cls", "name", "value", "accepted"), OUTSIDE, ids=lambda x: getattr(x, "__name__", None))
def test_a_value_just_outside_a_declared_bound_names_the_field_and_range(cls, name, value, accepted):
    with pytest.raises(ConfigError) as e:
        cls(**{name: value})
    msg = str(e.value)
    assert msg.startswith(f"{cls.__name__}.{name} must be {accepted} (got ") and "\n" not in msg


@pytest.mark.parametrize(("cls", "name", "value"), WRONG, ids=lambda x: getattr(x, "__name__", None))
def test_a_value_of_the_wrong_kind_names_the_field(cls, name, value):
    with pytest.raises(ConfigError, match=rf"^{cls.__name__}\.{name} must be "):
        cls(**{name: value})


def test_messages_read_as_before():
    cases = [
        (SimConfig(), "roll_bound", 2.0, "SimConfig.roll_bound must be in (0, pi/2) rad (got 2.0)"),
        (SimConfig(), "roll_model", "x", "SimConfig.roll_model must be one of first_order, second_order (got 'x')"),
        (ScenarioConfig(), "gust_tau", 0, "ScenarioConfig.gust_tau must be in (0, 600] s (got 0)"),
        (LinkConfig(), "delay", 11, "LinkConfig.delay must be an integer in 0..10 steps (got 11)"),
        (TrainConfig(), "episodes", 0, "TrainConfig.episodes must be an integer >= 1 (got 0)"),
        (GcsConfig(), "time_factor", 3, "GcsConfig.time_factor must be one of 1, 2, 5, 10 (got 3)"),
        (SimConfig(), "v_max", 11.0, "SimConfig.v_max must be > v_min=12.0 (got 11.0)"),
    ]
    for cfg, name, value, msg in cases:
        with pytest.raises(ConfigError) as e:
            dataclasses.replace(cfg, **{name: value})
        assert str(e.value) == msg


def test_tuple_fields_take_lists_and_keep_tuples():
    assert NetConfig(trunk=[128, 64], trunk_activations=["relu", "tanh"]).trunk == (128, 64)
    assert HighFiConfig(leader_roll_schedule=[0, 10]).leader_roll_schedule == (0, 10)


def test_settings_reference_covers_every_set_field():
    rows = describe_fields()
    keys = [r["key"] for r in rows]
    assert len(keys) == len(set(keys)), "a --set key names a field of two configs"
    assert keys == [f.name for cls in SET_CONFIGS for f in dataclasses.fields(cls)]
    for r in rows:
        assert r["accepted"] and r["doc"] and r["type"], r
    by_key = {r["key"]: r for r in rows}
    assert by_key["roll_bound"]["default"] == "0.523599 (pi/6)" and by_key["roll_bound"]["unit"] == "rad"
    assert by_key["gamma"]["accepted"] == "in [0, 1)" and by_key["gamma"]["default"] == "0.95"
    assert by_key["v_max"]["accepted"].endswith("and > v_min")
    assert by_key["leader_mixture"]["doc"].endswith("sum of weights.")  # first sentence, over two lines
