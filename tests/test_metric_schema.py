"""One metrics schema: every metric's label, unit and formats live on its EpisodeMetrics
field, and the CSV, the tables, the plots, the demo printout and the summaries follow."""

import dataclasses
import math
import re
from pathlib import Path

from transport_env.benchmark.compare import CSV_FIELDS, TABLE_COLUMNS, EpisodeRow, summary_table
from transport_env.benchmark.evaluation import EpisodeResult, summary
from transport_env.benchmark.metrics import METRICS, EpisodeMetrics
from transport_env.cli import _format_metrics

ROOT = Path(__file__).resolve().parents[1]


def _metrics(seed: int, converged: bool, recovery=None) -> EpisodeMetrics:
    return EpisodeMetrics(seed=seed, converged=converged, convergence_time_s=2.5 if converged else None,
                          speed_error_rel=0.01 * (seed + 1), heading_error_deg=0.5, yaw_rate_rms=0.001,
                          lateral_drift_m=0.02, max_grasp_force_N=4.0, mean_grasp_force_N=1.0,
                          max_grasp_force_xy_N=2.0, mean_grasp_force_xy_N=0.3, internal_force_N=0.5,
                          max_internal_force_N=3.0, effort=0.2,
                          max_abs_arm_deg=40.0, failure=None if converged else "not_converged",
                          recovery_time_s=recovery, in_band_fraction=1.0, arm_at_stop_fraction=0.0)


def test_every_field_has_its_metric_info_and_reaches_the_csv_json_and_demo():
    assert list(METRICS) == [f.name for f in dataclasses.fields(EpisodeMetrics)]
    assert set(METRICS) - {"seed"} <= set(CSV_FIELDS)
    m = _metrics(0, True)
    printed = _format_metrics(m.as_dict())
    for name, info in METRICS.items():
        if name != "seed":
            assert info.title in printed
    assert set(m.as_dict()) == set(METRICS)  # transport evaluate writes as_dict()


def test_summary_table_columns_and_evaluation_summary_come_from_the_schema():
    rows = [EpisodeRow("p", 3, _metrics(s, s < 2, recovery=1.0 if s == 0 else None), 0.1) for s in range(3)]
    table = summary_table(rows)
    head = table.splitlines()[0]
    assert head.startswith("| policy | episodes | success | median conv. time [s] | median in band |")
    assert head.endswith("| recovered | median recovery [s] |")
    assert len(head.split("|")) == len(table.splitlines()[1].split("|"))
    assert "| p | 3 | 67% | 2.5 | 100% | 2.00% |" in table and "| 1/3 | 1.0 |" in table
    assert [METRICS[n].column for n in TABLE_COLUMNS] == sorted(METRICS[n].column for n in TABLE_COLUMNS)
    out = summary([EpisodeResult(r.metrics, None, 0.1) for r in rows])
    assert {k for k, i in METRICS.items() if i.mean_in_summary} <= set(out)
    assert math.isclose(out["speed_error_rel"], 0.02) and math.isclose(out["success_rate"], 2 / 3)


def test_each_metric_label_is_written_once_in_the_code():
    sources = {p: p.read_text() for d in ("transport_env", "baselines", "agents")
               for p in (ROOT / d).rglob("*.py")}
    common_words = {"", "effort", "seed", "converged", "failure", "success"}
    for info in METRICS.values():
        for label in {info.label, info.short} - common_words:
            where = [str(p.relative_to(ROOT)) for p, text in sources.items()
                     if re.search(re.escape(f'"{label}'), text)]
            assert where == ["transport_env/benchmark/metrics.py"], (label, where)
