"""Write one ``transport compare`` results folder from several runs of it, one per policy.

Every (policy, seed) episode is independent and deterministic (``transport_env.compare``),
so per-policy runs concatenated in policy order give the rows a single run gives (only
``wall_time_s`` differs). Used on a shared machine where one run of every policy did not
fit in the time left (docs/v1.md says which folders).

Run: ``PYTHONPATH=. python scripts/merge_results.py SUITE SEED OUT COMMAND FOLDER...``
(``COMMAND``: the single ``transport compare`` command the merged folder stands for).
The trajectory plot is redrawn from a fresh run of seed ``SEED`` for each policy.
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path

from transport_env.compare import EpisodeRow, write_report
from transport_env.evaluation import run_episode
from transport_env.metrics import EpisodeMetrics
from transport_env.policies import load_policy
from transport_env.scenarios import get_scenario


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


def main(suite: str, seed: int, out: str, command: str, folders: list[str]) -> None:
    rows = []
    for folder in folders:
        with (Path(folder) / "results.csv").open() as f:
            for row in csv.DictReader(f):
                rows.append(EpisodeRow(row["policy"], int(row["n_robots"]), _metrics(row),
                                       float(row["wall_time_s"])))
    config = get_scenario(suite).config(seed)
    trajectories = {}
    for policy in dict.fromkeys(r.policy for r in rows):
        trajectories[policy] = run_episode(load_policy(policy), config, seed).trajectory
    write_report(rows, trajectories, suite, seed, Path(out), command)


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]), sys.argv[3], sys.argv[4], sys.argv[5:])
