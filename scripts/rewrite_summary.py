"""Rewrite a results folder's summary.md from its results.csv with the current table code
(the rows are the run's; only the table layout is today's). Used after a merge changed
the table columns. Run: ``PYTHONPATH=. python scripts/rewrite_summary.py FOLDER SUITE COMMAND``."""

from __future__ import annotations

import csv
import sys
from pathlib import Path

from transport_env.benchmark.compare import EpisodeRow, summary_table
from transport_env.benchmark.metrics import EpisodeMetrics


def _metrics(row: dict) -> EpisodeMetrics:
    values = {}
    for key in EpisodeMetrics.__dataclass_fields__:
        text = row[key]
        if key == "seed":
            values[key] = int(text)
        elif key == "converged":
            values[key] = text == "True"
        elif key == "failure":
            values[key] = text or None
        else:
            values[key] = float(text) if text not in ("", "None") else None
    return EpisodeMetrics(**values)


def main(folder: str, suite: str, command: str) -> None:
    with (Path(folder) / "results.csv").open() as f:
        rows = [EpisodeRow(r["policy"], int(r["n_robots"]), _metrics(r), float(r["wall_time_s"]))
                for r in csv.DictReader(f)]
    text = (f"# {suite}: {len(rows)} episodes\n\nRegenerate with:\n\n```\n{command}\n```\n\n"
            + summary_table(rows))
    (Path(folder) / "summary.md").write_text(text)


if __name__ == "__main__":
    main(*sys.argv[1:4])
