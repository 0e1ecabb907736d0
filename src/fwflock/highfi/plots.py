"""Figures of the autopilot checks."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

UNITS = {
    "roll": "roll angle [deg]",
    "airspeed up": "true airspeed [m/s]",
    "airspeed down": "true airspeed [m/s]",
    "altitude": "altitude [m]",
}


def plot_step_responses(steps: dict[str, dict[str, Any]], path: str | Path) -> Path:
    """One panel per step response, with the setpoint and the 5% settling band."""
    fig, axes = plt.subplots(1, len(steps), figsize=(4 * len(steps), 3.2), constrained_layout=True)
    for ax, (name, r) in zip(axes, steps.items()):
        ax.plot(r["t"], r["y"], "k-", lw=1.2, label="X8 (JSBSim)")
        ax.axhline(r["to"], color="tab:blue", ls="--", lw=1, label="setpoint")
        band = 0.05 * abs(r["to"] - r["from"])
        ax.axhspan(r["to"] - band, r["to"] + band, color="tab:blue", alpha=0.1)
        ax.set_xlabel("time after the step [s]")
        ax.set_ylabel(UNITS.get(name, name))
        ax.set_title(f"{name}: overshoot {r['overshoot_pct']:.1f}%, settling {r['settling_time_s']:.1f} s", fontsize=9)
        ax.legend(fontsize=7)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
