import math

import numpy as np
import pytest
import torch

from fwflock.config import SimConfig
from fwflock.sim.kinematics import PHI, PSI, STATE_DIM, FixedWingKinematics, V, action_to_setpoint, wrap_angle

QUIET = {"noise_xy": 0.0, "noise_psi": 0.0}


def _state(phi=0.0, v=15.0, psi=0.0, batch=(1,), dtype=torch.float64):
    s = torch.zeros(*batch, STATE_DIM, dtype=dtype)
    s[..., PSI], s[..., PHI], s[..., V] = psi, phi, v
    return s


def _reference_rk4(state, setpoint, eta, cfg):
    """Plain textbook RK4 of the whole eq. (1) system, to check the optimized integrator against."""

    def f(s):
        _, _, psi, phi, v, _ = s.unbind(-1)
        return torch.stack(
            (
                v * torch.cos(psi) + eta[..., 0],
                v * torch.sin(psi) + eta[..., 1],
                -(cfg.g / v) * torch.tan(phi) + eta[..., 2],
                (setpoint[..., 0] - phi) / cfg.tau_roll,
                (setpoint[..., 1] - v) / cfg.tau_speed,
                torch.zeros_like(v),
            ),
            -1,
        )

    h = cfg.dt / cfg.substeps
    s = state.clone()
    for _ in range(cfg.substeps):
        k1 = f(s)
        k2 = f(s + h / 2 * k1)
        k3 = f(s + h / 2 * k2)
        k4 = f(s + h * k3)
        s = s + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    s[..., PSI] = wrap_angle(s[..., PSI])
    return s


def _fit_circle(xy):
    """Algebraic least-squares circle fit; returns (cx, cy, r)."""
    x, y = xy[:, 0], xy[:, 1]
    a = np.stack([x, y, np.ones_like(x)], 1)
    b = x**2 + y**2
    c = np.linalg.lstsq(a, b, rcond=None)[0]
    cx, cy = c[0] / 2, c[1] / 2
    return cx, cy, math.sqrt(c[2] + cx**2 + cy**2)


@pytest.mark.parametrize(("phi", "v"), [(0.3, 15.0), (-0.5, 12.0), (0.1, 18.0)])
def test_steady_turn_radius(phi, v):
    cfg = SimConfig(**QUIET)
    kin = FixedWingKinematics(cfg)
    s = _state(phi, v)
    sp = torch.tensor([[phi, v]], dtype=torch.float64)
    eta = torch.zeros(1, 3, dtype=torch.float64)
    pts = []
    for _ in range(80):
        s = kin.step(s, sp, eta)
        pts.append(s[0, :2].numpy().copy())
    _, _, r = _fit_circle(np.array(pts))
    expected = v**2 / (cfg.g * math.tan(abs(phi)))
    assert abs(r - expected) / expected < 0.01


def test_positive_roll_turns_heading_negative():
    # eq. (1): dpsi/dt = -(g/v) tan(phi)
    kin = FixedWingKinematics(SimConfig(**QUIET))
    s = kin.step(_state(0.2), torch.tensor([[0.2, 15.0]], dtype=torch.float64), torch.zeros(1, 3, dtype=torch.float64))
    assert s[0, PSI] == pytest.approx(-9.8 / 15.0 * math.tan(0.2), rel=1e-6)


def test_first_order_lags_reach_63_percent_at_tau():
    cfg = SimConfig(dt=0.5, substeps=10, tau_roll=0.5, **QUIET)
    s = FixedWingKinematics(cfg).step(
        _state(0.0, 15.0), torch.tensor([[0.2, 15.0]], dtype=torch.float64), torch.zeros(1, 3, dtype=torch.float64)
    )
    assert s[0, PHI] / 0.2 == pytest.approx(1 - math.exp(-1), abs=2e-4)
    cfg = SimConfig(dt=1.0, tau_speed=1.0, **QUIET)
    s = FixedWingKinematics(cfg).step(
        _state(0.0, 12.0), torch.tensor([[0.0, 15.0]], dtype=torch.float64), torch.zeros(1, 3, dtype=torch.float64)
    )
    assert (s[0, V] - 12.0) / 3.0 == pytest.approx(1 - math.exp(-1), abs=2e-4)


@pytest.mark.parametrize("substeps", [1, 4, 10])
def test_matches_textbook_rk4(substeps):
    cfg = SimConfig(substeps=substeps, dtype="float64")
    g = torch.Generator().manual_seed(0)
    b = (7, 5)
    s = torch.zeros(*b, STATE_DIM, dtype=torch.float64)
    s[..., :2] = torch.randn(*b, 2, generator=g, dtype=torch.float64) * 100
    s[..., PSI] = (torch.rand(*b, generator=g, dtype=torch.float64) * 2 - 1) * math.pi
    s[..., PHI] = (torch.rand(*b, generator=g, dtype=torch.float64) * 2 - 1) * 0.5
    s[..., V] = 12 + 6 * torch.rand(*b, generator=g, dtype=torch.float64)
    sp = torch.stack(
        (
            (torch.rand(*b, generator=g, dtype=torch.float64) * 2 - 1) * 0.5,
            12 + 6 * torch.rand(*b, generator=g, dtype=torch.float64),
        ),
        -1,
    )
    eta = torch.randn(*b, 3, generator=g, dtype=torch.float64) * torch.tensor([0.5, 0.5, 0.02], dtype=torch.float64)
    got = FixedWingKinematics(cfg).step(s, sp, eta)
    ref = _reference_rk4(s, sp, eta, cfg)
    torch.testing.assert_close(got, ref, rtol=1e-10, atol=1e-9)


def test_second_order_roll_overshoot_and_settling():
    cfg = SimConfig(roll_model="second_order", roll_omega=3.0, roll_zeta=0.6, dt=0.05, substeps=2, **QUIET)
    kin = FixedWingKinematics(cfg)
    s = _state(0.0)
    sp = torch.tensor([[0.3, 15.0]], dtype=torch.float64)
    eta = torch.zeros(1, 3, dtype=torch.float64)
    phis = []
    for _ in range(200):  # 10 s
        s = kin.step(s, sp, eta)
        phis.append(float(s[0, PHI]))
    overshoot = max(phis) / 0.3 - 1
    zeta = cfg.roll_zeta
    assert overshoot == pytest.approx(math.exp(-math.pi * zeta / math.sqrt(1 - zeta**2)), abs=0.005)
    assert phis[-1] == pytest.approx(0.3, abs=1e-4)


def test_headings_wrapped():
    kin = FixedWingKinematics(SimConfig(**QUIET))
    s = _state(-0.5, 12.0, psi=math.pi - 0.01, batch=(3,))
    sp = torch.tensor([[-0.5, 12.0]] * 3, dtype=torch.float64)
    for _ in range(20):
        s = kin.step(s, sp, torch.zeros(3, 3, dtype=torch.float64))
        assert bool(((s[:, PSI] >= -math.pi) & (s[:, PSI] < math.pi)).all())
    a = wrap_angle(torch.tensor([math.pi, -math.pi, 3 * math.pi, -0.1]))
    torch.testing.assert_close(a, torch.tensor([-math.pi, -math.pi, -math.pi, -0.1]))


def test_action_to_setpoint_clips_as_eqs_4_5():
    cfg = SimConfig()
    s = torch.zeros(6, STATE_DIM)
    s[:, PHI] = torch.tensor([0.5, -0.5, 0.1, 0.0, 0.0, 0.0])
    s[:, V] = torch.tensor([15.0, 15.0, 15.0, 17.5, 12.3, 15.0])
    a = torch.tensor([[0.1, 0.0], [-0.1, 0.0], [0.05, 0.0], [0.0, 1.0], [0.0, -1.0], [0.0, 0.5]])
    sp = action_to_setpoint(s, a, cfg)
    rb = math.pi / 6
    torch.testing.assert_close(sp[:, 0], torch.tensor([rb, -rb, 0.15, 0.0, 0.0, 0.0]))
    torch.testing.assert_close(sp[:, 1], torch.tensor([15.0, 15.0, 15.0, 18.0, 12.0, 15.5]))


def _turn_rate(cfg, dyn=None, phi=0.3, v=15.0):
    kin = FixedWingKinematics(cfg)
    s = kin.step(
        _state(phi, v), torch.tensor([[phi, v]], dtype=torch.float64), torch.zeros(1, 3, dtype=torch.float64), dyn
    )
    return float(s[0, PSI])


def test_turn_rate_factor_scales_eq_1_and_one_is_the_paper():
    paper = _turn_rate(SimConfig(**QUIET))
    assert paper == pytest.approx(-9.8 / 15.0 * math.tan(0.3), rel=1e-6)
    assert _turn_rate(SimConfig(turn_rate_factor=0.92, **QUIET)) == pytest.approx(0.92 * paper, rel=1e-9)
    dyn = torch.tensor([[0.5, 1.0, 1.0, 0.92]], dtype=torch.float64)
    assert _turn_rate(SimConfig(**QUIET), dyn) == pytest.approx(0.92 * paper, rel=1e-9)


def test_slowing_down_has_its_own_lag():
    cfg = SimConfig(tau_speed=1.0, tau_speed_down=3.0, **QUIET)
    kin = FixedWingKinematics(cfg)
    s = _state(0.0, 15.0, batch=(2,))
    sp = torch.tensor([[0.0, 18.0], [0.0, 12.0]], dtype=torch.float64)
    out = kin.step(s, sp, torch.zeros(2, 3, dtype=torch.float64))
    assert float(out[0, V]) == pytest.approx(18.0 - 3.0 * math.exp(-1.0), abs=1e-4)  # up: tau_speed
    assert float(out[1, V]) == pytest.approx(12.0 + 3.0 * math.exp(-1.0 / 3.0), abs=1e-4)  # down: tau_speed_down


def test_nominal_parameters_fly_as_the_config():
    cfg = SimConfig(**QUIET)
    gen = torch.Generator().manual_seed(0)
    s = _state(batch=(3, 4))
    s[..., PHI] = torch.rand(3, 4, generator=gen, dtype=torch.float64) * 0.4 - 0.2
    s[..., V] = 12 + 6 * torch.rand(3, 4, generator=gen, dtype=torch.float64)
    sp = torch.stack((torch.full((3, 4), 0.3), torch.full((3, 4), 14.0)), -1).double()
    eta = torch.zeros(3, 4, 3, dtype=torch.float64)
    dyn = torch.tensor([cfg.tau_roll, cfg.tau_speed, cfg.tau_speed, 1.0], dtype=torch.float64).expand(3, 1, 4)
    kin = FixedWingKinematics(cfg)
    torch.testing.assert_close(kin.step(s, sp, eta, dyn), kin.step(s, sp, eta), rtol=1e-12, atol=1e-12)
