"""Figures of one episode, in the style of the paper's Figs. 4 and 5."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only; never needs a display
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from transport_env.metrics import Trajectory  # noqa: E402

TIME_SERIES_WINDOW_S = 30.0
"""Like the paper's Fig. 5, the time series show the transient at the start."""


START_WINDOW_S = 8.0
"""The right-hand panel of the trajectory figure zooms on the first seconds."""


def plot_trajectories(traj: Trajectory, path: str | Path, title: str = "") -> None:
    """Payload and robot paths with the desired line (paper Fig. 4): the whole run on the
    left, the first ``START_WINDOW_S`` seconds on the right."""
    fig, axes = plt.subplots(1, 2, figsize=(13, 6))
    _draw_paths(axes[0], traj, np.ones(len(traj.time), dtype=bool))
    axes[0].set_title(title or "Payload and robot trajectories")
    _draw_paths(axes[1], traj, traj.time <= traj.time[0] + START_WINDOW_S)
    axes[1].set_title(f"first {START_WINDOW_S:g} s")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _draw_paths(ax, traj: Trajectory, keep: np.ndarray) -> None:
    robots = traj.robot_positions[keep]
    n = robots.shape[1]
    colours = plt.cm.tab10(np.linspace(0, 1, max(n, 2)))
    for i in range(n):
        ax.plot(robots[:, i, 0], robots[:, i, 1], lw=0.9, color=colours[i % 10], alpha=0.8,
                label="robots" if i == 0 else None)
        ax.plot(*robots[0, i], "o", ms=4, color=colours[i % 10])
    p = traj.payload_position[keep]
    ax.plot(p[:, 0], p[:, 1], "k-", lw=2.2, label="payload CoM")
    ax.plot(p[0, 0], p[0, 1], "ks", ms=6)
    u = np.array([math.cos(traj.target_heading), math.sin(traj.target_heading)])
    length = max(float(np.linalg.norm(p[-1, :2] - p[0, :2])), 0.5) * 1.1
    line = p[0, :2] + np.outer(np.linspace(0, length, 2), u)
    ax.plot(line[:, 0], line[:, 1], "--", color="tab:blue", lw=1.5,
            label=f"desired line ({math.degrees(traj.target_heading):.0f} deg)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)


def plot_time_series(traj: Trajectory, path: str | Path, window_s: float = TIME_SERIES_WINDOW_S) -> None:
    """s_xi, s_theta, s_phi (if the policy reports them) beside xi_dot, theta and phi per
    robot (paper Fig. 5)."""
    keep = traj.time <= traj.time[0] + window_s
    t = traj.time[keep]
    # Unwrapped in time, so a robot crossing +-180 deg draws a curve, not a jump, and
    # shifted by whole turns so each robot ends inside (-180, 180] (pullers at -150, not 210).
    heading_deg = np.degrees(np.unwrap(traj.robot_headings[keep], axis=0))
    heading_deg -= 360.0 * np.round(heading_deg[-1] / 360.0)
    right = [
        ("speed xi_dot [m/s]", traj.forward_speeds[keep]),
        ("heading theta [deg]", heading_deg),
        ("arm angle phi [deg]", np.degrees(traj.arm_angles[keep])),
    ]
    left_names = [("s_xi", "s_xi [m/s]"), ("s_theta", "s_theta [rad/s]"), ("s_phi", "s_phi [rad/s]")]
    has_s = all(name in traj.diagnostics for name, _ in left_names)
    cols = 2 if has_s else 1
    fig, axes = plt.subplots(3, cols, figsize=(6 * cols, 7.5), sharex=True, squeeze=False)
    for row, (label, values) in enumerate(right):
        ax = axes[row, cols - 1]
        ax.plot(t, values, lw=0.9)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    if has_s:
        for row, (name, label) in enumerate(left_names):
            ax = axes[row, 0]
            ax.plot(t, traj.diagnostics[name][keep], lw=0.9)
            ax.set_ylabel(label)
            ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    fig.suptitle("Manifold errors (left) and robot states (right), one line per robot"
                 if has_s else "Robot states, one line per robot")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
