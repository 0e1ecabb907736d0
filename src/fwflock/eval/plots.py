"""Figures of a recorded flight: trajectories, distance to the leader, and the closest pair."""

from __future__ import annotations

from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from fwflock.config import RewardConfig
from fwflock.eval.rollout import Flight


def plot_flight(flight: Flight, path: str | Path, reward: RewardConfig | None = None, title: str = "") -> Path:
    """Write the paper's Fig. 5 layout: trajectories (left), rho (top right), min gap (bottom right).

    Args:
        flight: the recorded flight.
        path: output image path (PNG, PDF, ...).
        reward: for the annulus [d1, d2] and the collision distance drawn as guides.
        title: figure title.

    Returns:
        The path written.
    """
    reward = reward or RewardConfig()
    fig = plt.figure(figsize=(11, 5.5), constrained_layout=True)
    gs = fig.add_gridspec(2, 2, width_ratios=[1.25, 1])
    ax_traj = fig.add_subplot(gs[:, 0])
    ax_rho = fig.add_subplot(gs[0, 1])
    ax_gap = fig.add_subplot(gs[1, 1])
    s, act = flight.states, flight.active
    ax_traj.plot(s[:, 0, 0], s[:, 0, 1], "k-", lw=2, label="leader")
    ax_traj.plot(s[-1, 0, 0], s[-1, 0, 1], "k^", ms=8)
    cmap = plt.get_cmap("tab10")
    rho = flight.rho()
    steps = range(s.shape[0])
    # One line per follower slot: a plot, not a hot path.
    for i in range(act.shape[1]):
        if not act[:, i].any():
            continue
        c = cmap(i % 10)
        xs = [x if a else float("nan") for x, a in zip(s[:, i + 1, 0], act[:, i])]
        ys = [y if a else float("nan") for y, a in zip(s[:, i + 1, 1], act[:, i])]
        ax_traj.plot(xs, ys, "-", color=c, lw=1, label=f"follower #{i + 1}")
        last = max(t for t in steps if act[t, i])
        ax_traj.plot(s[last, i + 1, 0], s[last, i + 1, 1], "o", color=c, ms=5)
        ax_rho.plot(list(steps), rho[:, i], color=c, lw=1)
    if flight.shielded is not None and flight.shielded.any():
        t, i = flight.shielded.nonzero()  # the shield's interventions, where the follower was
        ax_traj.plot(s[t, i + 1, 0], s[t, i + 1, 1], "rx", ms=5, mew=1.2, label=f"shield ({t.size} steps)")
        ax_gap.plot(t, np.nan_to_num(flight.min_gap()[t], nan=1.0), "rx", ms=4, label="shield active")
    ax_traj.set_xlabel("x [m]")
    ax_traj.set_ylabel("y [m]")
    ax_traj.set_aspect("equal", adjustable="datalim")
    ax_traj.legend(fontsize=7, loc="best")
    ax_traj.set_title("trajectories")
    ax_rho.axhspan(reward.d1, reward.d2, color="g", alpha=0.15, label=f"[d1, d2] = [{reward.d1:g}, {reward.d2:g}] m")
    ax_rho.set_ylabel("rho to leader [m]")
    ax_rho.legend(fontsize=7, loc="upper right")
    ax_gap.plot(list(steps), flight.min_gap(), "k-", lw=1)
    ax_gap.axhline(
        reward.collision_distance, color="r", ls="--", lw=1, label=f"collision ({reward.collision_distance:g} m)"
    )
    ax_gap.set_ylabel("min distance [m]")
    ax_gap.set_xlabel("step [s]")
    ax_gap.set_yscale("log")
    ax_gap.legend(fontsize=7, loc="upper right")
    if title:
        fig.suptitle(title)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def animate_flight(
    flight: Flight, path: str | Path, reward: RewardConfig | None = None, every: int = 2, fps: int = 15
) -> Path:
    """Write an animated GIF of the flight: the leader, the followers and the annulus [d1, d2].

    Args:
        flight: the recorded flight.
        path: output ``.gif``.
        reward: for the annulus drawn around the leader.
        every: draw one frame per ``every`` steps.
        fps: frames per second of the GIF.
    """
    from matplotlib.animation import FuncAnimation, PillowWriter
    from matplotlib.patches import Circle

    reward = reward or RewardConfig()
    s, act = flight.states, flight.active
    fig, ax = plt.subplots(figsize=(5, 5), constrained_layout=True)
    xy = s[..., :2][np.concatenate([np.ones((s.shape[0], 1), bool), act], 1)]
    pad = reward.d2 + 10
    ax.set_xlim(xy[:, 0].min() - pad, xy[:, 0].max() + pad)
    ax.set_ylim(xy[:, 1].min() - pad, xy[:, 1].max() + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    (trail,) = ax.plot([], [], "k-", lw=1, alpha=0.5)
    (lead,) = ax.plot([], [], "k^", ms=8, label="leader")
    (fol,) = ax.plot([], [], "o", color="tab:blue", ms=4, label="followers")
    inner = ax.add_patch(Circle((0, 0), reward.d1, fill=False, ls="--", color="g"))
    outer = ax.add_patch(Circle((0, 0), reward.d2, fill=False, ls="--", color="g"))
    title = ax.set_title("")
    ax.legend(loc="upper right", fontsize=7)
    frames = list(range(0, s.shape[0], every))

    def draw(t: int):
        trail.set_data(s[: t + 1, 0, 0], s[: t + 1, 0, 1])
        lead.set_data([s[t, 0, 0]], [s[t, 0, 1]])
        on = act[t]
        fol.set_data(s[t, 1:, 0][on], s[t, 1:, 1][on])
        inner.center = outer.center = (s[t, 0, 0], s[t, 0, 1])
        title.set_text(f"t = {t} s, {int(on.sum())} followers")
        return trail, lead, fol, inner, outer, title

    anim = FuncAnimation(fig, draw, frames=frames, blit=False)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    anim.save(str(path), writer=PillowWriter(fps=fps))
    plt.close(fig)
    return path
