"""Checks of the JSBSim X8 and its autopilot: trim, step responses, and eq. (1)'s turn rate."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from fwflock.highfi.uav import X8, LocalFrame

G = 9.80665


def trim_table(speeds: tuple[float, ...] = (12.0, 15.0, 18.0), altitude: float = 100.0) -> list[dict[str, Any]]:
    """Level-flight trim at each airspeed: whether it converged, alpha, elevator and throttle."""
    rows = []
    for v in speeds:
        u = X8(LocalFrame(), 0.0, 0.0, 0.0, v, altitude)
        f = u.fdm
        rows.append(
            {
                "speed": v,
                "trimmed": u.trimmed,
                "alpha_deg": math.degrees(f["aero/alpha-rad"]),
                "elevator_norm": f["fcs/elevator-cmd-norm"],
                "throttle": f["fcs/throttle-cmd-norm"],
            }
        )
    return rows


def _metrics(t: np.ndarray, y: np.ndarray, y0: float, y1: float, band: float = 0.05) -> dict[str, float]:
    """Rise time (10-90%), overshoot [% of the step] and settling time into +-band of the step."""
    step = y1 - y0
    frac = (y - y0) / step
    rise10 = t[np.argmax(frac >= 0.1)] if (frac >= 0.1).any() else math.nan
    rise90 = t[np.argmax(frac >= 0.9)] if (frac >= 0.9).any() else math.nan
    outside = np.abs(frac - 1) > band
    settle = t[np.nonzero(outside)[0][-1] + 1] if outside.any() and outside.nonzero()[0][-1] + 1 < len(t) else 0.0
    if outside[-1]:
        settle = math.nan
    return {
        "rise_time_s": float(rise90 - rise10),
        "overshoot_pct": float(max(0.0, (frac.max() - 1) * 100)),
        "settling_time_s": float(settle),
        "final_error": float(y[-1] - y1),
    }


def step_responses(v: float = 15.0, seconds: float = 20.0) -> dict[str, dict[str, Any]]:
    """Roll 0 -> 20 deg, airspeed v -> v +- 3 m/s, and altitude +10 m steps, each from level trim."""
    out: dict[str, dict[str, Any]] = {}
    cases = {
        "roll": (lambda u: u.set_setpoints(math.radians(20), v), lambda u: math.degrees(u.state()[3]), 0.0, 20.0),
        "airspeed up": (lambda u: u.set_setpoints(0.0, v + 3), lambda u: u.state()[4], v, v + 3),
        "airspeed down": (lambda u: u.set_setpoints(0.0, v - 3), lambda u: u.state()[4], v, v - 3),
        "altitude": (lambda u: u.set_setpoints(0.0, v, 110.0), lambda u: u.altitude, 100.0, 110.0),
    }
    for name, (command, read, y0, y1) in cases.items():
        u = X8(LocalFrame(), 0.0, 0.0, 0.0, v, 100.0)
        u.run(2.0)  # settle on the trim point
        command(u)
        dt = 0.05
        ts, ys = [0.0], [read(u)]
        for k in range(round(seconds / dt)):
            u.run(dt)
            ts.append((k + 1) * dt)
            ys.append(read(u))
        t, y = np.array(ts), np.array(ys)
        out[name] = {"t": t, "y": y, "from": y0, "to": y1, **_metrics(t, y, y0, y1)}
    return out


def turn_rates(
    banks_deg: tuple[float, ...] = (10.0, 20.0, 30.0), speeds: tuple[float, ...] = (12.0, 15.0, 18.0)
) -> list[dict[str, float]]:
    """Steady turns held by the autopilot: JSBSim's turn rate against eq. (1)'s -(g/v) tan(phi).

    Both rates are in fwflock's frame (heading psi = -psi_true) and use the measured bank and
    airspeed, averaged over the last 10 s of a 30 s turn.
    """
    rows = []
    for v in speeds:
        for bank in banks_deg:
            u = X8(LocalFrame(), 0.0, 0.0, 0.0, v, 100.0)
            u.set_setpoints(math.radians(bank), v)
            u.run(20.0)
            psis, phis, vs = [], [], []
            for _ in range(101):
                _, _, psi, phi, vv = u.state()
                psis.append(psi)
                phis.append(phi)
                vs.append(vv)
                u.run(0.1)
            rate = float(np.polyfit(np.arange(101) * 0.1, np.unwrap(psis), 1)[0])
            phi_m, v_m = float(np.mean(phis)), float(np.mean(vs))
            model = -G / v_m * math.tan(phi_m)
            rows.append(
                {
                    "speed_cmd": v,
                    "bank_cmd_deg": bank,
                    "bank_deg": math.degrees(phi_m),
                    "speed": v_m,
                    "jsbsim_rate_deg_s": math.degrees(rate),
                    "eq1_rate_deg_s": math.degrees(model),
                    "gap_pct": 100 * (abs(rate) - abs(model)) / abs(model),  # < 0: JSBSim turns slower
                }
            )
    return rows


__all__ = ["format_checks", "step_responses", "trim_table", "turn_rates"]


def format_checks(trims: list[dict], steps: dict[str, dict], turns: list[dict]) -> str:
    """The three checks (:func:`trim_table`, :func:`step_responses`, :func:`turn_rates`) as Markdown tables."""
    out = ["| airspeed [m/s] | trimmed | alpha [deg] | elevator [-1..1] | throttle [0..1] |", "|---|---|---|---|---|"]
    out += [
        f"| {r['speed']:g} | {r['trimmed']} | {r['alpha_deg']:.2f} | {r['elevator_norm']:.3f} | {r['throttle']:.3f} |"
        for r in trims
    ]
    out += ["", "| step | from | to | rise time 10-90% [s] | overshoot [%] | settling time 5% [s] | final error |"]
    out.append("|---|---|---|---|---|---|---|")
    out += [
        f"| {name} | {r['from']:g} | {r['to']:g} | {r['rise_time_s']:.2f} | {r['overshoot_pct']:.1f} "
        f"| {r['settling_time_s']:.2f} | {r['final_error']:.3g} |"
        for name, r in steps.items()
    ]
    out += [
        "",
        "| airspeed [m/s] | bank [deg] | JSBSim turn rate [deg/s] | eq. (1) -(g/v) tan(phi) [deg/s] | gap [%] |",
    ]
    out.append("|---|---|---|---|---|")
    out += [
        f"| {r['speed']:.2f} | {r['bank_deg']:.2f} | {r['jsbsim_rate_deg_s']:.3f} | {r['eq1_rate_deg_s']:.3f} "
        f"| {r['gap_pct']:+.2f} |"
        for r in turns
    ]
    return "\n".join(out)
