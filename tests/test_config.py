import dataclasses
import math

import pytest
import torch

import fwflock
from fwflock.config import ConfigError, RewardConfig, ScenarioConfig, SimConfig, split_overrides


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
