"""Per training run: agent-steps and training wall time until validation success first
reaches a threshold (the adaptive controller's), from the run's ``evaluations.jsonl``.

A run of several launches (``--resume``) restarts its clock at each launch; the launches
are joined here (a launch's ``train_wall_s`` counts on from the last one's end).
Evaluation time is excluded throughout (``agents.sb3.callbacks.EvaluationCallback``).

    python scripts/time_to_threshold.py runs/ppo_seed0 runs/ppo_seed100 --threshold 0.9
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def evaluations(run: Path) -> list[dict]:
    """The run's PPO evaluations in order, with ``wall_s`` on one clock for all launches."""
    rows = [json.loads(line) for line in (run / "evaluations.jsonl").read_text().splitlines()]
    rows = [r for r in rows if r["policy"] == "ppo"]
    offset, last = 0.0, 0.0
    for row in rows:
        if row["train_wall_s"] < last:  # a new launch: its clock starts at 0
            offset += last
        last = row["train_wall_s"]
        row["wall_s"] = offset + row["train_wall_s"]
    return rows


def first_reaching(rows: list[dict], threshold: float) -> dict | None:
    return next((r for r in rows if r["summary"]["success_rate"] >= threshold - 1e-9), None)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--threshold", type=float, required=True, help="validation success to reach")
    args = parser.parse_args()
    print("| run | agent-steps to threshold | training wall to threshold [min] | whole run [min] | "
          "success at each evaluation |")
    print("|---|---|---|---|---|")
    for run in args.runs:
        rows = evaluations(run)
        hit = first_reaching(rows, args.threshold)
        steps = f"{hit['timesteps'] / 1e6:.1f}M" if hit else "not reached"
        wall = f"{hit['wall_s'] / 60:.1f}" if hit else "-"
        trail = ", ".join(f"{r['summary']['success_rate']:.0%}" for r in rows)
        print(f"| {run.name} | {steps} | {wall} | {rows[-1]['wall_s'] / 60:.1f} | {trail} |")


if __name__ == "__main__":
    main()
