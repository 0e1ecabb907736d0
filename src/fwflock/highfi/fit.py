"""Fit the kinematic model's response parameters (SimConfig) to the JSBSim X8 and its autopilot.

Eq. (1) leaves the roll and airspeed responses f_phi, f_v to earlier work; ours are lags
(``SimConfig.tau_roll``, ``roll_omega``/``roll_zeta``, ``tau_speed``). This flies JSBSim step
responses from level trim and fits, by least squares on the recorded response:

- the first-order roll lag tau_phi, and the second-order (omega_n, zeta), to roll steps of 10, 20
  and 30 degrees;
- the first-order airspeed lag tau_v, to steps of +3 and -3 m/s, separately and jointly (SimConfig
  has one tau_v; JSBSim's X8 speeds up faster than it slows down);
- a turn-rate factor k in psi_dot = k * (-(g/v) tan(phi)) over steady turns (``checks.turn_rates``).
  Eq. (1) has no such factor, so it is reported, not applied.

Each fit comes with its RMS residual and, for the paper's default, the RMS residual of the current
SimConfig value on the same data. ``fwflock highfi-fit`` prints the table.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from fwflock.config import SimConfig
from fwflock.highfi.checks import turn_rates
from fwflock.highfi.uav import X8, LocalFrame


def _record(command, read, v: float, seconds: float, dt: float = 0.05) -> tuple[np.ndarray, np.ndarray]:
    u = X8(LocalFrame(), 0.0, 0.0, 0.0, v, 100.0)
    u.run(2.0)  # settle on the trim point
    y0 = read(u)
    command(u)
    ts, ys = [0.0], [y0]
    for k in range(round(seconds / dt)):
        u.run(dt)
        ts.append((k + 1) * dt)
        ys.append(read(u))
    return np.array(ts), np.array(ys)


def first_order(t: np.ndarray, tau: float) -> np.ndarray:
    """Unit step response of a first-order lag."""
    return 1.0 - np.exp(-t / tau)


def second_order(t: np.ndarray, omega: float, zeta: float) -> np.ndarray:
    """Unit step response of omega^2 / (s^2 + 2 zeta omega s + omega^2)."""
    if abs(zeta - 1.0) < 1e-9:
        return 1.0 - (1.0 + omega * t) * np.exp(-omega * t)
    if zeta < 1.0:
        wd = omega * math.sqrt(1 - zeta**2)
        return 1.0 - np.exp(-zeta * omega * t) * (np.cos(wd * t) + zeta * omega / wd * np.sin(wd * t))
    r = math.sqrt(zeta**2 - 1)
    p1, p2 = omega * (zeta - r), omega * (zeta + r)
    return 1.0 - (p2 * np.exp(-p1 * t) - p1 * np.exp(-p2 * t)) / (p2 - p1)


def _rms(resid: np.ndarray) -> float:
    return float(np.sqrt(np.mean(resid**2)))


Steps = list[tuple[np.ndarray, np.ndarray, float, float]]
"""Recorded steps ``(t, y, y0, y1)``: times, the response, and the step's start and end values."""


def _residuals(steps: Steps, response) -> np.ndarray:
    """The recorded responses minus ``y0 + (y1 - y0) * response(t)``, over every step."""
    return np.concatenate([y0 + (y1 - y0) * response(t) - y for t, y, y0, y1 in steps])


def fit_tau(steps: Steps) -> tuple[float, float]:
    """The first-order tau minimising the squared error over the steps; (tau, rms [units of y])."""
    taus = np.geomspace(0.05, 20.0, 4000)
    errs = np.array([np.sum(_residuals(steps, lambda t, tau=tau: first_order(t, tau)) ** 2) for tau in taus])
    best = float(taus[int(errs.argmin())])
    return best, _rms(_residuals(steps, lambda t: first_order(t, best)))


def fit_second_order(steps: Steps) -> tuple[float, float, float]:
    """(omega_n [rad/s], zeta, rms) of the second-order response minimising the squared error."""
    best = (math.inf, math.nan, math.nan)
    for omega in np.geomspace(0.3, 30.0, 160):
        for zeta in np.linspace(0.2, 3.0, 141):
            e = float(np.sum(_residuals(steps, lambda t, o=omega, z=zeta: second_order(t, o, z)) ** 2))
            if e < best[0]:
                best = (e, float(omega), float(zeta))
    return best[1], best[2], _rms(_residuals(steps, lambda t: second_order(t, best[1], best[2])))


def _model_rms(steps: Steps, response) -> float:
    return _rms(_residuals(steps, response))


def fit_dynamics(v: float = 15.0, seconds: float = 15.0, sim: SimConfig | None = None) -> dict[str, Any]:
    """Fly the steps and turns in JSBSim and fit; returns the rows of ``fwflock highfi-fit``."""
    sim = sim or SimConfig()
    roll_steps = []
    for deg in (10.0, 20.0, 30.0):
        t, y = _record(lambda u, d=deg: u.set_setpoints(math.radians(d), v), lambda u: u.state()[3], v, seconds)
        roll_steps.append((t, y, 0.0, math.radians(deg)))
    speed_steps = {}
    for name, dv in (("up", 3.0), ("down", -3.0)):
        t, y = _record(lambda u, d=dv: u.set_setpoints(0.0, v + d), lambda u: u.state()[4], v, seconds)
        speed_steps[name] = (t, y, v, v + dv)
    rows: list[dict[str, Any]] = []
    tau_r, rms_r = fit_tau(roll_steps)
    rows.append(
        {
            "parameter": "tau_roll [s]",
            "data": "roll steps 10/20/30 deg",
            "current": sim.tau_roll,
            "current_rms": _model_rms(roll_steps, lambda t: first_order(t, sim.tau_roll)),
            "fitted": tau_r,
            "fitted_rms": rms_r,
            "per_step": [fit_tau([s])[0] for s in roll_steps],
            "units": "rad",
        }
    )
    om, ze, rms2 = fit_second_order(roll_steps)
    rows.append(
        {
            "parameter": "roll_omega [rad/s], roll_zeta",
            "data": "roll steps 10/20/30 deg",
            "current": [sim.roll_omega, sim.roll_zeta],
            "current_rms": _model_rms(roll_steps, lambda t: second_order(t, sim.roll_omega, sim.roll_zeta)),
            "fitted": [om, ze],
            "fitted_rms": rms2,
            "per_step": [list(fit_second_order([s])[:2]) for s in roll_steps],
            "units": "rad",
        }
    )
    both = list(speed_steps.values())
    tau_v, rms_v = fit_tau(both)
    rows.append(
        {
            "parameter": "tau_speed [s]",
            "data": "airspeed steps +3 and -3 m/s",
            "current": sim.tau_speed,
            "current_rms": _model_rms(both, lambda t: first_order(t, sim.tau_speed)),
            "fitted": tau_v,
            "fitted_rms": rms_v,
            "per_step": [fit_tau([speed_steps["up"]])[0], fit_tau([speed_steps["down"]])[0]],
            "units": "m/s",
        }
    )
    turns = turn_rates()
    model = np.array([r["eq1_rate_deg_s"] for r in turns])
    meas = np.array([r["jsbsim_rate_deg_s"] for r in turns])
    k = float(np.dot(meas, model) / np.dot(model, model))
    rows.append(
        {
            "parameter": "turn-rate factor k (not in eq. 1)",
            "data": "steady turns 10/20/30 deg x 12/15/18 m/s",
            "current": 1.0,
            "current_rms": _rms(meas - model),
            "fitted": k,
            "fitted_rms": _rms(meas - k * model),
            "per_step": [float(m / p) for m, p in zip(meas, model)],
            "units": "deg/s",
        }
    )
    return {"airspeed": v, "seconds": seconds, "rows": rows}


def format_fit(doc: dict[str, Any]) -> str:
    """The markdown table of :func:`fit_dynamics`."""

    def f(x: Any) -> str:
        if isinstance(x, list):
            return ", ".join(f"{v:.3g}" for v in x)
        return f"{x:.3g}"

    lines = [
        "| parameter | data | SimConfig now | RMS residual now | fitted | RMS residual fitted | fit per step |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in doc["rows"]:
        per = "; ".join(f(p) for p in r["per_step"])
        lines.append(
            f"| {r['parameter']} | {r['data']} | {f(r['current'])} | {r['current_rms']:.3g} {r['units']} "
            f"| {f(r['fitted'])} | {r['fitted_rms']:.3g} {r['units']} | {per} |"
        )
    return "\n".join(lines)


__all__ = ["first_order", "fit_dynamics", "fit_second_order", "fit_tau", "format_fit", "second_order"]
