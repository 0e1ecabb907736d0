import math

import pytest
import torch

from fwflock.config import RewardConfig
from fwflock.mdp.observation import Observation
from fwflock.mdp.reward import collision_penalty, compute_reward, flocking_reward

CFG = RewardConfig()  # d1 = 40, d2 = 65, omega = 0.05, m = 2


def _se(rho, dpsi):
    s = torch.zeros(9, dtype=torch.float64)
    s[0], s[1], s[2] = rho * 0.6, rho * 0.8, dpsi
    return s


@pytest.mark.parametrize(
    ("rho", "dpsi", "expected"),
    [
        # rho < d1: d_e = m (d1 - rho) = 2 * 10 = 20; heading term 40*(pi/2)/(pi*(1+0.05*20)) = 10 -> r = -20
        (30.0, math.pi / 2, -20.0),
        # rho < d1, heading term wins: d_e = 2*(40-39) = 2; 40*pi/(pi*1.1) = 36.36 -> r = -36.36
        (39.0, -math.pi, -40.0 / 1.1),
        # inside the annulus: d_e = 0, r = -d1 |dpsi| / pi
        (50.0, math.pi / 4, -10.0),
        (50.0, 0.0, 0.0),
        # rho > d2: d_e = rho - d2 = 35; heading term 40*(pi/2)/(pi*(1+1.75)) = 7.27 -> r = -35
        (100.0, math.pi / 2, -35.0),
        # rho > d2 but barely; heading term wins: d_e = 1; 40*(pi/2)/(pi*1.05) = 19.05
        (66.0, math.pi / 2, -20.0 / 1.05),
        # exactly on the boundaries: d_e = 0
        (40.0, 0.0, 0.0),
        (65.0, 0.0, 0.0),
    ],
)
def test_flocking_reward_branches(rho, dpsi, expected):
    r, got_rho = flocking_reward(_se(rho, dpsi), CFG)  # eq. (6)
    assert float(got_rho) == pytest.approx(rho)
    assert float(r) == pytest.approx(expected, rel=1e-9)


def test_collision_penalty_branches():
    # Three others at 10 m (penalty 2*(40-10) = 60), 39 m (2), 40 m (0) and one masked at 1 m.
    s_o = torch.zeros(4, 5, dtype=torch.float64)
    s_o[:, 0] = torch.tensor([10.0, 0.0, 40.0, 1.0])
    s_o[:, 1] = torch.tensor([0.0, -39.0, 0.0, 0.0])
    mask = torch.tensor([True, True, True, False])
    total, rho_o = collision_penalty(s_o, mask, CFG)  # eq. (7)
    assert float(total) == pytest.approx(-62.0)
    assert rho_o.tolist()[:3] == pytest.approx([10.0, 39.0, 40.0]) and math.isinf(rho_o[3])


def test_total_reward_and_collision_flag():
    s_e = torch.stack((_se(50.0, 0.0), _se(30.0, 0.0)))[None]  # [1, 2, 9]
    s_o = torch.zeros(1, 2, 1, 5, dtype=torch.float64)
    s_o[0, 0, 0, 0] = 1.5  # the two followers are 1.5 m apart
    s_o[0, 1, 0, 0] = -1.5
    mask = torch.ones(1, 2, 1, dtype=torch.bool)
    r = compute_reward(Observation(s_e, s_o, mask, torch.ones(1, 2, dtype=torch.bool)), CFG)
    pen = -2 * (40 - 1.5)
    torch.testing.assert_close(r.total, torch.tensor([[0.0 + pen, -20.0 + pen]], dtype=torch.float64))  # eq. (8)
    assert r.collided.tolist() == [[True, True]]
    s_o[0, :, 0, 0] = torch.tensor([2.0, -2.0])  # exactly 2 m is not a collision
    r = compute_reward(Observation(s_e, s_o, mask, torch.ones(1, 2, dtype=torch.bool)), CFG)
    assert r.collided.tolist() == [[False, False]]


def test_lone_follower_has_no_penalty():
    s_e = _se(50.0, 0.0)[None, None]
    obs = Observation(
        s_e,
        torch.zeros(1, 1, 0, 5, dtype=torch.float64),
        torch.zeros(1, 1, 0, dtype=torch.bool),
        torch.ones(1, 1, dtype=torch.bool),
    )
    r = compute_reward(obs, CFG)
    assert float(r.total) == 0.0 and math.isinf(r.min_gap) and not bool(r.collided)
