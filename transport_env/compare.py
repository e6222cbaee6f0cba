"""Compare policies on identical seeded episodes: the CSV, the summary tables, the plots.

Every (policy, seed) episode is independent and deterministic, so episodes can run in
worker processes in any order and the results equal a serial run's exactly.
"""

from __future__ import annotations

import csv
import math
import multiprocessing
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from transport_env.evaluation import run_episode
from transport_env.metrics import EpisodeMetrics, Trajectory
from transport_env.policies import load_policy
from transport_env.scenarios import get_scenario

CSV_FIELDS = ("policy", "seed", "n_robots", "converged", "convergence_time_s", "speed_error_rel",
              "heading_error_deg", "yaw_rate_rms", "lateral_drift_m", "max_grasp_force_N",
              "mean_grasp_force_N", "effort", "max_abs_arm_deg", "failure", "recovery_time_s",
              "in_band_fraction", "arm_at_stop_fraction", "payload_grounded_fraction", "wall_time_s")
V0_MODELS = ("ppo_r1", "ppo_r2", "ppo_r3", "ppo_r4", "ppo_r5", "ppo_r6")
"""PPO models trained on ``transport_v0`` (``agents/models``); until they are retrained on
v1 every table and plot labels their rows ``(v0 model)``: they were trained on v0's ball
grasp and reward and are evaluated here on v1."""


def policy_label(spec: str) -> str:
    """How tables and plots name the policy ``spec``: the spec, marked if it is a v0 model."""
    if spec.startswith("ppo:") and Path(spec[4:]).stem in V0_MODELS:
        return f"{spec} (v0 model)"
    return spec


PLOTTED_METRICS = (
    ("convergence_time_s", "convergence time [s]"),
    ("speed_error_rel", "speed error (rel.)"),
    ("heading_error_deg", "direction error [deg]"),
    ("yaw_rate_rms", "payload yaw-rate RMS [rad/s]"),
    ("max_grasp_force_N", "peak grasp force [N]"),
    ("effort", "effort"),
)


@dataclass(frozen=True)
class EpisodeRow:
    policy: str
    n_robots: int
    metrics: EpisodeMetrics
    wall_time_s: float

    def as_csv(self) -> dict:
        m = self.metrics.as_dict()
        return {"policy": self.policy, "n_robots": self.n_robots, "wall_time_s": self.wall_time_s,
                **{k: m[k] for k in CSV_FIELDS if k in m}}


def _run(task: tuple[str, str, int, bool]) -> tuple[EpisodeRow, Trajectory | None]:
    policy, scenario_name, seed, record = task
    config = get_scenario(scenario_name).config(seed)
    result = run_episode(load_policy(policy), config, seed, record=record)
    return EpisodeRow(policy, config.n_robots, result.metrics, result.wall_time_s), result.trajectory


def run_comparison(policies: list[str], scenario: str, seeds: list[int], workers: int = 1,
                   progress: bool = True, trajectory_seed: int | None = None):
    """Rows for every policy x seed (in that order) and the trajectories of ``trajectory_seed``."""
    for spec in policies:  # fail fast, before any worker starts
        load_policy(spec)
    get_scenario(scenario)
    tasks = [(p, scenario, s, s == trajectory_seed) for p in policies for s in seeds]
    bar = _progress(len(tasks), progress)
    outputs = []
    if workers <= 1:
        for task in tasks:
            outputs.append(_run(task))
            bar.update(1)
    else:
        # forkserver: workers do not inherit a parent's MuJoCo or GL state.
        ctx = multiprocessing.get_context("forkserver")
        with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
            for out in pool.map(_run, tasks, chunksize=1):
                outputs.append(out)
                bar.update(1)
    bar.close()
    rows = [row for row, _ in outputs]
    trajectories = {row.policy: traj for row, traj in outputs if traj is not None}
    return rows, trajectories


class _NoBar:
    def update(self, n: int) -> None:
        pass

    def close(self) -> None:
        pass


def _progress(total: int, enabled: bool):
    if not enabled:
        return _NoBar()
    from tqdm import tqdm

    return tqdm(total=total, unit="episode", desc="compare")


def write_csv(rows: list[EpisodeRow], path: Path) -> None:
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=CSV_FIELDS)
        writer.writeheader()
        for row in rows:
            writer.writerow(row.as_csv())


def _median(values: list[float]) -> float:
    return float(np.median(values)) if values else math.nan


def summary_table(rows: list[EpisodeRow]) -> str:
    """A markdown table, one line per policy, then the failure breakdown."""
    policies = list(dict.fromkeys(r.policy for r in rows))
    events = any(r.metrics.recovery_time_s is not None for r in rows)
    lines = [
        "| policy | episodes | success | median conv. time [s] | median in band | median speed err. | "
        "median dir. err. [deg] | median yaw-rate RMS [rad/s] | median peak grasp force [N] | "
        "median effort | grounded (episodes, mean share of steps) |"
        + (" recovered | median recovery [s] |" if events else ""),
        "|---|---|---|---|---|---|---|---|---|---|---|" + ("---|---|" if events else ""),
    ]
    failures: dict[str, dict[str, int]] = {}
    for p in policies:
        ms = [r.metrics for r in rows if r.policy == p]
        conv = [m.convergence_time_s for m in ms if m.convergence_time_s is not None]
        lines.append(
            f"| {policy_label(p)} | {len(ms)} | {sum(m.converged for m in ms) / len(ms):.0%} | "
            f"{_median(conv):.1f} | {_median([m.in_band_fraction for m in ms]):.0%} | "
            f"{_median([m.speed_error_rel for m in ms]):.2%} | "
            f"{_median([m.heading_error_deg for m in ms]):.2f} | "
            f"{_median([m.yaw_rate_rms for m in ms]):.4f} | "
            f"{_median([m.max_grasp_force_N for m in ms]):.2f} | "
            f"{_median([m.effort for m in ms]):.3f} | "
            f"{sum(m.payload_grounded_fraction > 0 for m in ms)}/{len(ms)}, "
            f"{np.mean([m.payload_grounded_fraction for m in ms]):.1%} |"
            + (_recovery_cells(ms) if events else "")
        )
        counts: dict[str, int] = {}
        for m in ms:
            if m.failure is not None:
                counts[m.failure] = counts.get(m.failure, 0) + 1
        failures[p] = counts
    lines += ["", "| policy | failures |", "|---|---|"]
    for p in policies:
        text = ", ".join(f"{k}: {v}" for k, v in sorted(failures[p].items())) or "none"
        lines.append(f"| {policy_label(p)} | {text} |")
    return "\n".join(lines) + "\n"


def _recovery_cells(ms: list[EpisodeMetrics]) -> str:
    rec = [m.recovery_time_s for m in ms if m.recovery_time_s is not None]
    return f" {len(rec)}/{len(ms)} | {_median(rec):.1f} |"


def plot_metrics(rows: list[EpisodeRow], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    policies = list(dict.fromkeys(r.policy for r in rows))
    fig, axes = plt.subplots(2, 3, figsize=(13, 7))
    for ax, (key, label) in zip(axes.ravel(), PLOTTED_METRICS, strict=True):
        data = []
        for p in policies:
            vals = [getattr(r.metrics, key) for r in rows if r.policy == p]
            data.append([v for v in vals if v is not None and math.isfinite(v)] or [math.nan])
        ax.boxplot(data, tick_labels=[policy_label(p) for p in policies], showfliers=True)
        ax.tick_params(axis="x", labelrotation=20, labelsize=8)
        ax.set_title(label, fontsize=10)
        ax.grid(alpha=0.3, axis="y")
        if key in ("speed_error_rel", "heading_error_deg", "yaw_rate_rms"):
            ax.set_yscale("log")
    fig.suptitle("Per-episode metrics by policy (same seeds)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_trajectories(trajectories: dict[str, Trajectory], seed: int, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 6))
    for policy, traj in trajectories.items():
        p = traj.payload_position
        ax.plot(p[:, 0], p[:, 1], lw=1.8, label=policy_label(policy))
    if trajectories:
        # Same seed, same start and targets for every policy: draw once the path of a
        # payload that moved at the commanded velocity from t = 0. Along a schedule it
        # turns where the legs change, so a per-leg heading error shows as a kink gap.
        first = next(iter(trajectories.values()))
        dt = np.diff(first.time, prepend=0.0)
        velocity = first.target_speeds[:, None] * np.stack(
            [np.cos(first.target_headings), np.sin(first.target_headings)], axis=1)
        commanded = first.payload_position[0, :2] + np.cumsum(velocity * dt[:, None], axis=0)
        ax.plot(commanded[:, 0], commanded[:, 1], "k--", lw=1, label="commanded path")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"Payload CoM paths, seed {seed}")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def write_report(rows, trajectories, scenario: str, seed: int, out: Path, command: str) -> None:
    out.mkdir(parents=True, exist_ok=True)
    write_csv(rows, out / "results.csv")
    text = (f"# {scenario}: {len(rows)} episodes\n\nRegenerate with:\n\n```\n{command}\n```\n\n"
            + summary_table(rows))
    (out / "summary.md").write_text(text)
    plot_metrics(rows, out / "metrics.png")
    if trajectories:
        plot_trajectories(trajectories, seed, out / "trajectories.png")
