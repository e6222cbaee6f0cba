"""Every figure the package draws: episode paths and time series (the paper's Figs. 4
and 5), per-episode metric box plots, and success rates by suite.

matplotlib's backend is chosen once, here: ``Agg``, files only, never a display.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from transport_env.benchmark.metrics import METRICS, Trajectory

TIME_SERIES_WINDOW_S = 30.0
"""Like the paper's Fig. 5, the time series show the transient at the start."""


START_WINDOW_S = 8.0
"""The right-hand panel of the trajectory figure zooms on the first seconds."""


def pyplot():
    """``matplotlib.pyplot`` on the ``Agg`` backend (the one backend choice of the project)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_trajectories(trajectories: Mapping[str, Trajectory], path: str | Path, title: str = "") -> None:
    """Payload CoM paths of one seeded episode under each policy, and the commanded path
    (paper Fig. 4): the whole run on the left, the first ``START_WINDOW_S`` seconds on the
    right. With a single trajectory the robots' paths are drawn as well."""
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(13, 6))
    first = next(iter(trajectories.values()))
    for ax, window in ((axes[0], math.inf), (axes[1], START_WINDOW_S)):
        keep = first.time <= first.time[0] + window
        if len(trajectories) == 1:
            _draw_robots(plt, ax, first, keep)
        for policy, traj in trajectories.items():
            p = traj.payload_position[traj.time <= traj.time[0] + window]
            style = {"color": "k", "lw": 2.2} if len(trajectories) == 1 else {"lw": 1.8}
            ax.plot(p[:, 0], p[:, 1], label=f"payload CoM: {policy}", **style)
        ax.plot(*first.payload_position[0, :2], "ks", ms=6)
        commanded = _commanded_path(first)[keep]
        ax.plot(commanded[:, 0], commanded[:, 1], "--", color="tab:blue", lw=1.2, label="commanded path")
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    axes[0].set_title(title or "Payload and robot trajectories")
    axes[1].set_title(f"first {START_WINDOW_S:g} s")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _commanded_path(traj: Trajectory) -> np.ndarray:
    """Where a payload moving at the commanded velocity from t = 0 would be. Along a
    schedule it turns where the legs change, so a per-leg heading error shows as a gap."""
    dt = np.diff(traj.time, prepend=0.0)
    velocity = traj.target_speeds[:, None] * np.stack(
        [np.cos(traj.target_headings), np.sin(traj.target_headings)], axis=1)
    return traj.payload_position[0, :2] + np.cumsum(velocity * dt[:, None], axis=0)


def _draw_robots(plt, ax, traj: Trajectory, keep: np.ndarray) -> None:
    robots = traj.robot_positions[keep]
    n = robots.shape[1]
    colours = plt.cm.tab10(np.linspace(0, 1, max(n, 2)))
    for i in range(n):
        ax.plot(robots[:, i, 0], robots[:, i, 1], lw=0.9, color=colours[i % 10], alpha=0.8,
                label="robots" if i == 0 else None)
        ax.plot(*robots[0, i], "o", ms=4, color=colours[i % 10])


def plot_metrics(rows, path: Path) -> None:
    """Box plots by policy of every metric marked for plotting (``MetricInfo.plot_log``);
    ``rows`` are ``compare.EpisodeRow``s."""
    plt = pyplot()
    policies = list(dict.fromkeys(r.policy for r in rows))
    plotted = [(name, info) for name, info in METRICS.items() if info.plot_log is not None]
    n_rows = math.ceil(len(plotted) / 3)
    fig, axes = plt.subplots(n_rows, 3, figsize=(13, 3.5 * n_rows), squeeze=False)
    for ax, (name, info) in zip(axes.ravel(), plotted, strict=False):
        data = []
        for p in policies:
            vals = [getattr(r.metrics, name) for r in rows if r.policy == p]
            data.append([v for v in vals if v is not None and math.isfinite(v)] or [math.nan])
        ax.boxplot(data, tick_labels=[p for p in policies], showfliers=True)
        ax.tick_params(axis="x", labelrotation=20, labelsize=8)
        ax.set_title(info.title, fontsize=10)
        ax.grid(alpha=0.3, axis="y")
        if info.plot_log:
            ax.set_yscale("log")
    for ax in axes.ravel()[len(plotted):]:
        ax.set_visible(False)
    fig.suptitle("Per-episode metrics by policy (same seeds)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_success(rates: Mapping[str, Mapping[str, float]], policies: list[str], path: Path) -> None:
    """Bars of ``rates[suite][policy]``, the share of episodes converged."""
    plt = pyplot()
    suites = list(rates)
    width = 0.8 / max(len(policies), 1)
    x = np.arange(len(suites))
    fig, ax = plt.subplots(figsize=(max(7.0, 1.1 * len(suites) + 2), 4.5))
    for k, p in enumerate(policies):
        ax.bar(x + (k - (len(policies) - 1) / 2) * width, [rates[s][p] for s in suites], width,
               label=p)
    ax.set_xticks(x, suites, rotation=30, ha="right")
    ax.set_ylabel("episodes converged")
    ax.set_ylim(0, 1.3)  # headroom for the legend above the bars
    ax.set_yticks(np.linspace(0, 1, 6))
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=8, loc="upper center", ncol=min(len(policies), 3))
    ax.set_title("Success rate by suite (same seeds for every policy)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_time_series(traj: Trajectory, path: str | Path, window_s: float = TIME_SERIES_WINDOW_S) -> None:
    """s_xi, s_theta, s_phi (if the policy reports them) beside xi_dot, theta and phi per
    robot (paper Fig. 5)."""
    plt = pyplot()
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
    shown = "the whole episode" if keep.all() else f"the first {window_s:g} s of {traj.time[-1]:.4g} s"
    fig.suptitle(("Manifold errors (left) and robot states (right), one line per robot"
                  if has_s else "Robot states, one line per robot") + f"; {shown}")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
