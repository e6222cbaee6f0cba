"""Compare policies on identical seeded episodes: the CSV, the summary tables, the plots.

Every (policy, seed) episode is independent and deterministic, so episodes can run in
worker processes in any order and the results equal a serial run's exactly, provided
torch runs one thread in both: the workers call ``single_threaded_inference``, and so does
the CLI before a serial run. A library caller's serial run on torch's default threads
can differ in a learned policy's last bits (a relative 8e-8 of a speed error, seen).
"""

from __future__ import annotations

import csv
import math
import multiprocessing
import os
import sys
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from transport_env.benchmark.evaluation import run_episode
from transport_env.benchmark.metrics import METRICS, EpisodeMetrics, Trajectory
from transport_env.benchmark.plots import plot_metrics, plot_trajectories
from transport_env.benchmark.registry import checked_policy, load_policy
from transport_env.benchmark.scenarios import get_scenario
from transport_env.errors import ConfigError

CSV_FIELDS = ("policy", "seed", "n_robots", *(name for name in METRICS if name != "seed"), "wall_time_s")
"""The columns of ``results.csv``: the episode's policy, seed and N, every metric, the wall time."""
TABLE_COLUMNS = sorted((name for name, info in METRICS.items() if info.column is not None),
                       key=lambda name: METRICS[name].column)
"""The metrics of ``summary_table``, in column order."""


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


def single_threaded_inference() -> None:
    """One intra-op thread for torch in this process, now or whenever it loads torch,
    unless ``OMP_NUM_THREADS`` says otherwise. A learned policy's forward pass over one
    team is far too small to split, and on a busy machine threads that wait for each
    other cost more than the pass: ``compare --workers 2`` with ``ppo`` ran 2.7-2.9x
    slower on torch's default of a thread per core (two workers on an idle 2-core machine).

    Process-wide, and for good: it sets ``OMP_NUM_THREADS`` in ``os.environ``, which
    child processes inherit. The CLI's evaluation commands and ``compare``'s workers
    call it; library code that only evaluates may too, training code should not."""
    if "OMP_NUM_THREADS" in os.environ:
        return
    os.environ["OMP_NUM_THREADS"] = "1"
    torch = sys.modules.get("torch")
    if torch is not None:
        torch.set_num_threads(1)


def _run(task: tuple[str, str, int, bool]) -> tuple[EpisodeRow, Trajectory | None]:
    policy, scenario_name, seed, record = task
    config = get_scenario(scenario_name).config(seed)
    result = run_episode(load_policy(policy), config, seed, record=record)
    return EpisodeRow(policy, config.n_robots, result.metrics, result.wall_time_s), result.trajectory


def run_comparison(policies: list[str], scenario: str, seeds: list[int], workers: int = 1,
                   progress: bool = True, trajectory_seed: int | None = None):
    """Rows for every policy x seed (in that order) and the trajectories of ``trajectory_seed``."""
    if not policies:
        raise ConfigError("policies: give at least one policy spec")
    if not seeds:
        raise ConfigError("seeds: give at least one episode seed")
    # An episode is deterministic: a repeat would count one sample twice.
    for name, values in (("policies", policies), ("seeds", seeds)):
        twice = sorted({v for v in values if values.count(v) > 1})
        if twice:
            raise ConfigError(f"{name}: {twice} listed more than once")
    first = get_scenario(scenario).config(seeds[0])
    for spec in policies:  # fail fast, on the first episode's config, before any worker starts
        checked_policy(spec, first)
    tasks = [(p, scenario, s, s == trajectory_seed) for p in policies for s in seeds]
    bar = tqdm(total=len(tasks), unit="episode", desc="compare", disable=not progress)
    outputs = []
    if workers <= 1:
        for task in tasks:
            outputs.append(_run(task))
            bar.update(1)
    else:
        # forkserver: workers do not inherit a parent's MuJoCo or GL state.
        ctx = multiprocessing.get_context("forkserver")
        with ProcessPoolExecutor(max_workers=workers, mp_context=ctx,
                                 initializer=single_threaded_inference) as pool:
            for out in pool.map(_run, tasks, chunksize=1):
                outputs.append(out)
                bar.update(1)
    bar.close()
    rows = [row for row, _ in outputs]
    trajectories = {row.policy: traj for row, traj in outputs if traj is not None}
    return rows, trajectories


def write_csv(rows: list[EpisodeRow], path: Path) -> None:
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=CSV_FIELDS)
        writer.writeheader()
        for row in rows:
            writer.writerow(row.as_csv())


def _median(values: list[float]) -> float:
    return float(np.median(values)) if values else math.nan


def _is_flag(name: str) -> bool:
    return EpisodeMetrics.__dataclass_fields__[name].type == "bool"


def _head(name: str) -> str:
    info = METRICS[name]
    if info.count_column:
        return f"{info.count_column} | median {info.short} [{info.unit}]"
    if info.column_stat == "nonzero_mean" or _is_flag(name):
        return info.short
    return f"median {info.short}" + (f" [{info.unit}]" if info.unit else "")


def _cells(name: str, ms: list[EpisodeMetrics]) -> str:
    """The table cell(s) of one metric for one policy's episodes: the share of episodes
    for a bool, else the median over the episodes where it is defined (or, by its
    ``column_stat``, the episodes above zero and the mean)."""
    info = METRICS[name]
    values = [getattr(m, name) for m in ms]
    if info.column_stat == "nonzero_mean":
        return f"{sum(v > 0 for v in values)}/{len(values)}, {info.column_fmt.format(np.mean(values))}"
    if _is_flag(name):
        return info.column_fmt.format(sum(values) / len(values))
    defined = [v for v in values if v is not None]
    cell = info.column_fmt.format(_median(defined))
    return f"{len(defined)}/{len(values)} | {cell}" if info.count_column else cell


def summary_table(rows: list[EpisodeRow]) -> str:
    """A markdown table, one line per policy, then the failure breakdown. A metric that is
    defined in only some episodes and counts them (recovery after events) gets its columns
    only when some episode defines it."""
    policies = list(dict.fromkeys(r.policy for r in rows))
    columns = [name for name in TABLE_COLUMNS if not METRICS[name].count_column
               or any(getattr(r.metrics, name) is not None for r in rows)]
    heads = ["policy", "episodes", *(_head(name) for name in columns)]
    n_cells = sum(2 if METRICS[name].count_column else 1 for name in columns) + 2
    lines = ["| " + " | ".join(heads) + " |", "|" + "---|" * n_cells]
    failures: dict[str, dict[str, int]] = {}
    for p in policies:
        ms = [r.metrics for r in rows if r.policy == p]
        cells = " | ".join(_cells(name, ms) for name in columns)
        lines.append(f"| {p} | {len(ms)} | {cells} |")
        counts: dict[str, int] = {}
        for m in ms:
            if m.failure is not None:
                counts[m.failure] = counts.get(m.failure, 0) + 1
        failures[p] = counts
    lines += ["", "| policy | failures |", "|---|---|"]
    for p in policies:
        text = ", ".join(f"{k}: {v}" for k, v in sorted(failures[p].items())) or "none"
        lines.append(f"| {p} | {text} |")
    return "\n".join(lines) + "\n"


def write_report(rows, trajectories, scenario: str, seed: int, out: Path, command: str) -> None:
    out.mkdir(parents=True, exist_ok=True)
    write_csv(rows, out / "results.csv")
    policies = len({row.policy for row in rows})
    episodes = len(rows) // policies
    text = (f"# {scenario}: {episodes} episode{'s' * (episodes != 1)} of each of {policies} "
            f"polic{'ies' if policies != 1 else 'y'}\n\n"
            f"Regenerate with:\n\n```\n{command}\n```\n\n"
            + summary_table(rows))
    (out / "summary.md").write_text(text)
    plot_metrics(rows, out / "metrics.png")
    if trajectories:
        plot_trajectories(trajectories, out / "trajectories.png", title=f"Payload CoM paths, seed {seed}")
