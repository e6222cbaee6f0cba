"""Comparison harness: a parallel run equals a serial run; the report files exist."""

import csv
import json
import math
import re

import numpy as np
import pytest

from transport_env.benchmark.compare import run_comparison
from transport_env.benchmark.metrics import METRICS
from transport_env.cli import main


def _scenario(tmp_path):
    path = tmp_path / "short.json"
    path.write_text(json.dumps({"n_robots": 3, "payload_mass": 0.6, "duration_s": 2.0,
                                "target_heading_deg": -60.0}))
    return str(path)


def test_parallel_run_equals_serial_run(tmp_path):
    scenario = _scenario(tmp_path)
    seeds = [0, 1, 2]
    serial, _ = run_comparison(["naive", "random"], scenario, seeds, workers=1, progress=False)
    parallel, _ = run_comparison(["naive", "random"], scenario, seeds, workers=2, progress=False)
    assert [r.metrics for r in serial] == [r.metrics for r in parallel]
    assert [(r.policy, r.metrics.seed) for r in serial] == [
        (p, s) for p in ("naive", "random") for s in seeds
    ]


def test_compare_writes_csv_summary_and_plots(tmp_path):
    out = tmp_path / "out"
    assert main(["compare", "--policies", "zero,naive", "--scenario", _scenario(tmp_path),
                 "--episodes", "2", "--out", str(out), "--no-progress"]) == 0
    rows = list(csv.DictReader((out / "results.csv").open()))
    assert [(r["policy"], r["seed"]) for r in rows] == [("zero", "0"), ("zero", "1"),
                                                        ("naive", "0"), ("naive", "1")]
    summary = (out / "summary.md").read_text()
    assert "| zero | 2 |" in summary and "transport compare --policies zero,naive" in summary
    _check_grasp_force_columns(rows, summary)
    assert (out / "metrics.png").stat().st_size > 10_000
    assert (out / "trajectories.png").stat().st_size > 10_000


FORCE_COLUMNS = {  # CSV column -> summary.md head; the 3D magnitudes are in the CSV only
    "max_grasp_force_xy_N": "median peak horiz. grasp force [N]",
    "mean_grasp_force_xy_N": "median horiz. grasp force [N]",
    "internal_force_N": "median internal force [N]",
    "max_internal_force_N": "median peak internal force [N]",
}


def _check_grasp_force_columns(rows, summary):
    """Every force metric is a number in results.csv, and summary.md's cell for each
    horizontal one is the median of its CSV column."""
    for name in ("max_grasp_force_N", "mean_grasp_force_N", *FORCE_COLUMNS):
        assert all(math.isfinite(float(r[name])) and float(r[name]) >= 0.0 for r in rows), name
    lines = summary.splitlines()
    heads = [h.strip() for h in next(x for x in lines if x.startswith("| policy | episodes |")).split("|")]
    cells = [c.strip() for c in next(x for x in lines if x.startswith("| zero |")).split("|")]
    for name, head in FORCE_COLUMNS.items():
        median = np.median([float(r[name]) for r in rows if r["policy"] == "zero"])
        assert cells[heads.index(head)] == METRICS[name].column_fmt.format(median), name
    assert "median peak grasp force [N]" not in heads  # the 3D peak's former column


def test_report_runs_every_suite_and_gathers_the_tables(tmp_path):
    scenario = _scenario(tmp_path)
    out = tmp_path / "report"
    assert main(["report", "--policies", "zero,naive", "--suites", f"random-small:1,{scenario}:2",
                 "--out", str(out), "--no-progress"]) == 0
    report = (out / "report.md").read_text()
    assert "| suite | zero | naive |" in report
    assert "| random-small | 0/1 | 0/1 |" in report and "| " + scenario + " | 0/2 | 0/2 |" in report
    assert "| zero | 1 |" in report and "| zero | 2 |" in report  # a summary table per suite
    arm_stops = report.split("(`arm_at_stop_fraction`):")[1]
    assert re.search(r"^\| random-small \| \d+\.\d% \| \d+\.\d% \|$", arm_stops, flags=re.M)
    internal = report.split("(`internal_force_N`):")[1].split("## ")[0]
    short = list(csv.DictReader((out / "short" / "results.csv").open()))
    cells = [f"{np.median([float(r['internal_force_N']) for r in short if r['policy'] == p]):.3f}"
             for p in ("zero", "naive")]
    assert f"| {scenario} | {cells[0]} | {cells[1]} |" in internal
    assert (out / "success.png").stat().st_size > 10_000
    assert len(list(csv.DictReader((out / "short" / "results.csv").open()))) == 4
    assert (out / "random-small" / "summary.md").exists()


def test_report_rejects_bad_suites():
    import pytest

    from transport_env.benchmark.report import parse_suites
    from transport_env.errors import ConfigError

    assert [s.episodes for s in parse_suites("paper:3,heavy:1")] == [3, 1]
    for bad, match in (("paper", "SCENARIO:EPISODES"), ("paper:0", "episodes"), ("paper:x", "episodes"),
                       ("nowhere:2", "nowhere"), ("paper:2,heavy:1,paper:3", "second time"),
                       ("missing.json:1", "does not exist")):
        with pytest.raises(ConfigError, match=match):
            parse_suites(bad)


def test_the_former_flags_suite_and_suites_still_work():
    from transport_env.cli import build_parser

    parser = build_parser()
    assert parser.parse_args(["compare", "--policies", "zero", "--suite", "paper"]).scenario == "paper"
    assert parser.parse_args(["report", "--policies", "zero", "--suites", "paper:1"]).scenarios == "paper:1"


def test_a_seed_twice_is_refused():
    """A seed's episode is deterministic: a repeat would count one episode twice."""
    from transport_env.errors import ConfigError

    with pytest.raises(ConfigError, match=r"seeds: \[0\] listed more than once"):
        run_comparison(["zero"], "paper", [0, 1, 0], progress=False)
