"""``transport report``: every policy on every suite of the comparison report, one command.

The report is a list of (suite, episodes); each suite is a ``transport compare`` run
(same seeds for every policy, the same files in ``OUT/<suite>/``), and ``OUT/report.md``
gathers their tables under one heading per suite, after overview tables (success rates,
arms on their stops, the steady internal grasp force) and ``OUT/success.png``, the success
rates as a chart.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from transport_env.benchmark.compare import EpisodeRow, run_comparison, summary_table, write_report
from transport_env.benchmark.metrics import METRICS
from transport_env.benchmark.plots import plot_success
from transport_env.benchmark.scenarios import get_scenario
from transport_env.errors import ConfigError


@dataclass(frozen=True)
class ReportSuite:
    suite: str  # a registered name or a scenario JSON file
    episodes: int

    @property
    def folder(self) -> str:
        return Path(self.suite).stem if self.suite.endswith(".json") else self.suite


REPORT_SUITES: tuple[ReportSuite, ...] = (
    ReportSuite("paper", 10),
    ReportSuite("random-medium", 30),
    ReportSuite("heavy", 5),
    ReportSuite("noisy", 5),
    ReportSuite("robot-failure", 5),
    ReportSuite("mass-change", 5),
    ReportSuite("waypoints", 5),
    ReportSuite("random-n12", 10),
    ReportSuite("random-n16", 10),
    ReportSuite("random-n24", 10),
)
"""The default report: the paper, the medium random suite, the stress scenarios, two large
teams and one (N = 24) beyond the 2-16 that the shipped PPO model was trained on."""


def parse_suites(text: str) -> tuple[ReportSuite, ...]:
    """``"paper:10,heavy:5"`` -> suites; every name must be a known scenario."""
    suites = []
    for item in (part.strip() for part in text.split(",")):
        name, sep, count = item.rpartition(":")
        if not sep or not name:
            raise ConfigError(f"--scenarios entries are SCENARIO:EPISODES, got {item!r}")
        try:
            episodes = int(count)
        except ValueError:
            raise ConfigError(f"--scenarios {item!r}: episodes must be an integer >= 1") from None
        if episodes < 1:
            raise ConfigError(f"--scenarios {item!r}: episodes must be an integer >= 1")
        get_scenario(name)
        suite = ReportSuite(name, episodes)
        if any(other.folder == suite.folder for other in suites):
            raise ConfigError(f"--scenarios: {name!r} would write the folder {suite.folder!r} a second "
                              "time; give each suite once")
        suites.append(suite)
    return tuple(suites)


def run_report(policies: list[str], suites: tuple[ReportSuite, ...], out: Path, seed: int = 0,
               workers: int = 1, progress: bool = True, command: str = "") -> dict[str, list[EpisodeRow]]:
    results: dict[str, list[EpisodeRow]] = {}
    for item in suites:
        seeds = list(range(seed, seed + item.episodes))
        rows, trajectories = run_comparison(policies, item.suite, seeds, workers=workers,
                                            progress=progress, trajectory_seed=seed)
        suite_command = (f"transport compare --policies {','.join(policies)} --scenario {item.suite} "
                         f"--episodes {item.episodes} --seed {seed} --out {out / item.folder}")
        write_report(rows, trajectories, item.suite, seed, out / item.folder, suite_command)
        results[item.suite] = rows
    write_overview(results, policies, out, command)
    return results


def converged(rows: list[EpisodeRow], policy: str) -> tuple[int, int]:
    """(episodes converged, episodes) of ``policy`` among ``rows``."""
    ms = [r.metrics for r in rows if r.policy == policy]
    return sum(m.converged for m in ms), len(ms)


def _suite_table(results: dict[str, list[EpisodeRow]], policies: list[str],
                 cell: Callable[[list[EpisodeRow], str], str]) -> str:
    """A markdown table, one row per suite, one column per policy: ``cell(rows, policy)``."""
    header = " | ".join(p for p in policies)
    lines = [f"| suite | {header} |", "|---|" + "---|" * len(policies)]
    for suite, rows in results.items():
        lines.append(f"| {suite} | " + " | ".join(cell(rows, p) for p in policies) + " |")
    return "\n".join(lines) + "\n"


def success_table(results: dict[str, list[EpisodeRow]], policies: list[str]) -> str:
    return _suite_table(results, policies, lambda rows, p: "{}/{}".format(*converged(rows, p)))


def median_table(results: dict[str, list[EpisodeRow]], policies: list[str], name: str) -> str:
    """Median over episodes of the metric ``name``, per suite and policy, printed by its ``fmt``."""
    fmt = METRICS[name].fmt
    return _suite_table(results, policies, lambda rows, p: fmt.format(
        np.median([getattr(r.metrics, name) for r in rows if r.policy == p])))


def arm_stop_table(results: dict[str, list[EpisodeRow]], policies: list[str]) -> str:
    """Median over episodes of ``arm_at_stop_fraction``, per suite and policy."""
    return median_table(results, policies, "arm_at_stop_fraction")


def internal_force_table(results: dict[str, list[EpisodeRow]], policies: list[str]) -> str:
    """Median over episodes of ``internal_force_N``, per suite and policy: the squeeze a
    policy keeps up in the steady window, which the weight in the 3D forces hides."""
    return median_table(results, policies, "internal_force_N")


def write_overview(results: dict[str, list[EpisodeRow]], policies: list[str], out: Path,
                   command: str) -> None:
    out.mkdir(parents=True, exist_ok=True)
    parts = ["# Comparison report\n"]
    if command:
        parts.append(f"Regenerate with:\n\n```\n{command}\n```\n")
    parts.append("Episodes converged, per suite (same seeds for every policy):\n")
    parts.append(success_table(results, policies))
    parts.append("Median share of the steady window (last 25%) that arms spend on their joint "
                 "stops (`arm_at_stop_fraction`):\n")
    parts.append(arm_stop_table(results, policies))
    parts.append("Median internal (squeezing) grasp force over the steady window (last 25%), "
                 "N (`internal_force_N`):\n")
    parts.append(internal_force_table(results, policies))
    for suite, rows in results.items():
        parts.append(f"## {suite}\n\n{get_scenario(suite).description}\n")
        parts.append(summary_table(rows))
    (out / "report.md").write_text("\n".join(parts))
    rates = {suite: {p: k / n for p in policies for k, n in [converged(rows, p)]}
             for suite, rows in results.items()}
    plot_success(rates, policies, out / "success.png")
