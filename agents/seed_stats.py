"""Success and speed error across training seeds, with 95% stratified-bootstrap intervals.

A learned policy is a distribution over training seeds, so one seed's figure says little.
This reads the ``results.csv`` of every suite of a ``transport report`` folder and gives,
per suite, each policy's success rate and median speed error with rliable's 95%
percentile-bootstrap confidence intervals (Agarwal et al., 2021): the score matrix of a
suite is (training seeds x evaluation episodes), and the bootstrap resamples the seeds
within each episode and the episodes themselves (``task_bootstrap``). A policy with one
seed (the controllers) then gets an interval over its episodes alone.

    python -m agents.seed_stats results/report results/seeds/ppo_seed*/report \
        --group "ppo (5 seeds)=ppo:results/models/ppo_seed0.zip,ppo:results/models/ppo_seed100.zip,..." \
        --group adaptive=adaptive --out results/seeds/intervals.md
"""

from __future__ import annotations

import argparse
import csv
import shlex
import sys
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from rliable import library as rly
from rliable import metrics

from transport_env.benchmark.report import REPORT_SUITES
from transport_env.errors import ConfigError

CONFIDENCE = 0.95
BOOTSTRAP_REPS = 20_000
"""Resamples per interval. On ``paper``'s three-seed matrix, four random states gave the same
success interval and median-error ends within 5e-7 at this count."""


@dataclass(frozen=True)
class Interval:
    value: float
    low: float
    high: float

    def format(self, fmt: str, scale: float = 1.0) -> str:
        value, low, high = (fmt.format(scale * x) for x in (self.value, self.low, self.high))
        return f"{value} [{low}, {high}]"


def read_suite(path: Path) -> dict[str, dict[int, dict[str, str]]]:
    """policy -> episode seed -> the CSV row, of one suite's ``results.csv``."""
    rows: dict[str, dict[int, dict[str, str]]] = {}
    with path.open(newline="") as f:
        for row in csv.DictReader(f):
            rows.setdefault(row["policy"], {})[int(row["seed"])] = row
    return rows


def score_matrix(rows: dict[str, dict[int, dict[str, str]]], specs: list[str], column: str) -> np.ndarray:
    """(seeds, episodes) of ``column``, one row per policy spec, over the episodes all share."""
    missing = [s for s in specs if s not in rows]
    if missing:
        raise ConfigError(f"policies {missing} have no rows in this suite; it has {sorted(rows)}")
    episodes = sorted(set.intersection(*(set(rows[s]) for s in specs)))
    if not episodes:
        seen = {s: sorted(rows[s]) for s in specs}
        raise ConfigError(f"policies {specs} share no episode seed in this suite, so no score matrix; "
                          f"their seeds: {seen}")
    return np.array([[_value(rows[s][e][column]) for e in episodes] for s in specs])


def _value(text: str) -> float:
    if text in ("True", "False"):
        return float(text == "True")
    return float(text) if text else np.nan


def interval(scores: np.ndarray, statistic, seed: int = 0) -> Interval:
    # rliable's StratifiedBootstrap draws its resamples from NumPy's global generator
    # (np.random.choice), not from the random_state it is given: seed that one for the
    # call, and put it back.
    saved = np.random.get_state()  # noqa: NPY002 - the legacy global generator is the one rliable uses
    np.random.seed(seed)  # noqa: NPY002 - ditto
    try:
        return _interval(scores, statistic, seed)
    finally:
        np.random.set_state(saved)  # noqa: NPY002 - ditto


def _interval(scores: np.ndarray, statistic, seed: int) -> Interval:
    with warnings.catch_warnings():
        # rliable hands arch a RandomState, which arch 7 deprecates in favour of a Generator.
        warnings.filterwarnings("ignore", "random_state is deprecated", FutureWarning)
        point, bounds = rly.get_interval_estimates(
            {"x": scores}, lambda x: np.array([statistic(x)]), task_bootstrap=True, reps=BOOTSTRAP_REPS,
            confidence_interval_size=CONFIDENCE, random_state=np.random.RandomState(seed))
    return Interval(float(point["x"][0]), float(bounds["x"][0, 0]), float(bounds["x"][1, 0]))


COLUMNS = ("converged", "speed_error_rel", "internal_force_N", "max_grasp_force_xy_N")
"""The ``results.csv`` columns the table reads."""


def suite_table(rows: dict[str, dict[int, dict[str, str]]], groups: dict[str, list[str]]) -> str:
    """Per policy: success (mean and IQM), speed error (median and IQM), the steady
    internal force and the peak horizontal grasp force (medians), each with its interval."""
    lines = ["| policy | seeds | episodes | success (mean) | success (IQM) | speed error (median) "
             "| speed error (IQM) | internal force (N, median) | peak horizontal grasp force (N, median) |",
             "|---|---|---|---|---|---|---|---|---|"]
    for name, specs in groups.items():
        if not any(spec in rows for spec in specs):  # a group not run on this suite
            continue
        success, error, internal, peak = (score_matrix(rows, specs, c) for c in COLUMNS)
        # 3 significant digits: converged errors are 1e-5-1e-3, which a fixed number of
        # decimals would print as equal.
        lines.append(f"| {name} | {len(specs)} | {success.shape[1]} | "
                     f"{interval(success, np.mean).format('{:.0%}')} | "
                     f"{interval(success, iqm).format('{:.0%}')} | "
                     f"{interval(error, np.median).format('{:.3g}%', scale=100.0)} | "
                     f"{interval(error, iqm).format('{:.3g}%', scale=100.0)} | "
                     f"{interval(internal, np.median).format('{:.2f}')} | "
                     f"{interval(peak, np.median).format('{:.2f}')} |")
    return "\n".join(lines) + "\n"


def iqm(scores: np.ndarray) -> float:
    """Interquartile mean over every run (rliable's ``aggregate_iqm``)."""
    return float(metrics.aggregate_iqm(scores))


def seed_report(reports: list[Path], groups: dict[str, list[str]]) -> str:
    """One table per suite, from the ``results.csv`` of that suite in every report folder
    (one folder may hold all the policies, or each folder some of them)."""
    order = {suite.folder: i for i, suite in enumerate(REPORT_SUITES)}
    folders = sorted({p.parent.name for report in reports for p in report.glob("*/results.csv")},
                     key=lambda name: (order.get(name, len(order)), name))
    if not folders:
        names = ", ".join(map(str, reports))
        raise ConfigError(f"{names}: no <suite>/results.csv here; run transport report first")
    where = ", ".join(f"`{r}`" for r in reports)
    parts = [f"Per suite: success, speed error and grasp forces across seeds x episodes, with "
             f"{CONFIDENCE:.0%} stratified-bootstrap confidence intervals (rliable, {BOOTSTRAP_REPS} "
             f"resamples), from {where}.\n"]
    for name in folders:
        rows: dict[str, dict[int, dict[str, str]]] = {}
        for report in reports:
            if (report / name / "results.csv").is_file():
                for policy, by_seed in read_suite(report / name / "results.csv").items():
                    rows.setdefault(policy, {}).update(by_seed)
        parts.append(f"### {name}\n\n" + suite_table(rows, groups))
    return "\n".join(parts)


def parse_group(text: str) -> tuple[str, list[str]]:
    name, sep, specs = text.partition("=")
    if not sep or not name or not specs:
        raise ConfigError(f"--group must be NAME=SPEC[,SPEC...], got {text!r}")
    return name, [s.strip() for s in specs.split(",") if s.strip()]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m agents.seed_stats", description=__doc__.split("\n")[0])
    parser.add_argument("reports", type=Path, nargs="+", help="transport report folders")
    parser.add_argument("--group", action="append", required=True, help="NAME=SPEC[,SPEC...]: the "
                        "policy specs (as in results.csv) of one policy's training seeds")
    parser.add_argument("--out", type=Path, help="write the markdown here (default: print it)")
    args = parser.parse_args(argv)
    groups = dict(parse_group(g) for g in args.group)
    text = seed_report(args.reports, groups)
    if args.out:  # a results file names the command that wrote it, as transport compare's do
        command = shlex.join(["python", "-m", "agents.seed_stats", *(sys.argv[1:] if argv is None else argv)])
        args.out.write_text(f"Regenerate with:\n\n```\n{command}\n```\n\n{text}")
    else:
        print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
