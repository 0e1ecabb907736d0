import warnings

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

import fwflock
from fwflock.config import ConfigError


@pytest.mark.parametrize(
    "kwargs",
    [
        {"n_followers": 4},
        {"n_followers": 1},
        {
            "n_followers": 6,
            "join_steps": [0, 0, 0, 5, 5, 8],
            "leave_steps": [None, 10, None, None, 12, None],
            "max_steps": 30,
        },
    ],
)
def test_parallel_api(kwargs):
    env = fwflock.make_parallel_env(seed=0, **kwargs)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # PettingZoo reports API slips as warnings
        parallel_api_test(env, num_cycles=100)


def test_agents_change_when_followers_join_and_leave():
    env = fwflock.make_parallel_env(
        n_followers=8, seed=0, join_steps=[0] * 4 + [100] * 4, leave_steps=[None, 150] + [None] * 6, max_steps=200
    )
    env.reset()
    assert env.agents == [f"follower_{i}" for i in range(4)]
    sizes = []
    for _ in range(200):
        env.step({a: env.action_space(a).sample() for a in env.agents})
        sizes.append(len(env.agents))
        if sizes[-1] == 0:
            break
    assert sizes[98] == 4 and sizes[99] == 8 and sizes[148] == 8 and sizes[149] == 7
    assert sizes[-1] == 0  # all truncated at max_steps


def test_observation_content_and_seed():
    a = fwflock.make_parallel_env(n_followers=3, seed=5)
    b = fwflock.make_parallel_env(n_followers=3, seed=5)
    oa, _ = a.reset()
    ob, _ = b.reset()
    for k in oa:
        assert set(oa[k]) == {"s_e", "s_o", "s_o_mask"}
        assert oa[k]["s_e"].shape == (9,) and oa[k]["s_o"].shape == (2, 5)
        np.testing.assert_array_equal(oa[k]["s_e"], ob[k]["s_e"])
        assert a.observation_space(k).contains(oa[k])
    act = {k: np.array([0.1, -0.5], dtype=np.float32) for k in a.agents}
    ra, rb = a.step(act), b.step(act)
    assert ra[1] == rb[1]
    assert set(ra[4]["follower_0"]) == {"rho", "min_gap", "collided"}


def test_overrides_and_errors():
    env = fwflock.make_parallel_env(n_followers=2, seed=0, noise_xy=0.0, d2=70.0, max_steps=3)
    assert env.core.flock.sim_cfg.noise_xy == 0.0 and env.core.reward_cfg.d2 == 70.0
    with pytest.raises(ConfigError, match="unknown environment setting"):
        fwflock.make_parallel_env(n_followers=2, wingspan=3)
    with pytest.raises(ConfigError, match="join_steps"):
        fwflock.make_parallel_env(n_followers=2, join_steps=[0])
    env.reset()
    with pytest.raises(ValueError, match="actions missing"):
        env.step({"follower_0": np.zeros(2, dtype=np.float32)})
