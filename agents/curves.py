"""Training curves of a ``transport train`` run directory, as one PNG.

    python -m agents.curves RUN_DIR [RUN_DIR ...] OUT.png

Several run directories are stages of one run, in order (each resumed from a checkpoint
of the one before): a later stage's points replace an earlier stage's from the later
stage's first timestep on, so a stage that went on past the checkpoint the next one
resumed from is cut there.

Reads the TensorBoard scalars SB3 and ``agents.callbacks`` wrote (``RUN_DIR/tb``) and the
evaluations (``RUN_DIR/evaluations.jsonl``, with the reference policy's scores on the same
episodes), and draws: the per-step reward and its named terms, the evaluation's success rate and
mean speed error beside the reference's, and throughput.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from transport_env.task import REWARD_TERMS


def read_scalars(run_dir: Path) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """tag -> (steps, values), merged over every TensorBoard run under ``run_dir/tb``
    (a resumed run writes a new one), sorted by step."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    merged: dict[str, dict[int, float]] = {}
    for events in sorted((run_dir / "tb").glob("*/events.out.tfevents.*")):
        acc = EventAccumulator(str(events), size_guidance={"scalars": 0})
        acc.Reload()
        for tag in acc.Tags()["scalars"]:
            merged.setdefault(tag, {}).update({e.step: e.value for e in acc.Scalars(tag)})
    return {tag: (np.array(sorted(d)), np.array([d[k] for k in sorted(d)])) for tag, d in merged.items()}


def read_evaluations(run_dir: Path) -> dict[str, list[tuple[int, dict]]]:
    """policy ("ppo" or "reference") -> [(timesteps, summary), ...]."""
    out: dict[str, list[tuple[int, dict]]] = {}
    path = run_dir / "evaluations.jsonl"
    if path.exists():
        for line in path.read_text().splitlines():
            record = json.loads(line)
            out.setdefault(record["policy"], []).append((record["timesteps"], record["summary"]))
    return out


def _stitch(stages: list[dict], first_step) -> dict:
    merged: dict = {}
    for k, stage in enumerate(stages):
        cut = first_step(stages[k + 1]) if k + 1 < len(stages) else None
        for key, value in stage.items():
            merged.setdefault(key, []).append(value if cut is None else _before(value, cut))
    return merged


def _before(value, cut: int):
    if isinstance(value, tuple):  # (steps, values) arrays
        keep = value[0] < cut
        return value[0][keep], value[1][keep]
    return [p for p in value if p[0] < cut]


def _scalar_start(stage: dict) -> int:
    return min((int(steps[0]) for steps, _ in stage.values() if len(steps)), default=2**62)


def _eval_start(stage: dict) -> int:
    return min((points[0][0] for points in stage.values() if points), default=2**62)


def plot_training(run_dirs, path: str | Path, title: str | None = None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    run_dirs = [Path(run_dirs)] if isinstance(run_dirs, str | Path) else [Path(d) for d in run_dirs]
    scalars = {tag: (np.concatenate([s for s, _ in parts]), np.concatenate([v for _, v in parts]))
               for tag, parts in _stitch([read_scalars(d) for d in run_dirs], _scalar_start).items()}
    evals = {policy: [p for part in parts for p in part]
             for policy, parts in _stitch([read_evaluations(d) for d in run_dirs], _eval_start).items()}
    fig, axes = plt.subplots(2, 2, figsize=(12, 8))

    ax = axes[0, 0]
    if "episode_terms_per_step/speed" in scalars:
        for name in REWARD_TERMS:
            s, v = scalars[f"episode_terms_per_step/{name}"]
            ax.plot(s / 1e6, v, lw=1.0, label=name)
        total = sum(scalars[f"episode_terms_per_step/{name}"][1] for name in REWARD_TERMS)
        ax.plot(s / 1e6, total, lw=2.0, label="total")
    elif "rollout/ep_len_mean" in scalars:  # runs logged before the per-step terms existed
        steps, length = scalars["rollout/ep_len_mean"]
        for name in REWARD_TERMS:
            if f"episode_terms/{name}" in scalars:
                s, v = scalars[f"episode_terms/{name}"]
                ax.plot(s / 1e6, v / np.interp(s, steps, length), lw=1.0, label=name)
    ax.set_title("training reward per step (episode means)")
    ax.set_xlabel("timesteps [M]")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)

    for ax, key, label, log in ((axes[0, 1], "success_rate", "evaluation: episodes converged", False),
                                (axes[1, 0], "speed_error_rel", "evaluation: mean speed error (rel.)", True)):
        for policy, style in (("ppo", "o-"), ("reference", "s--")):
            points = evals.get(policy, [])
            if not points:
                continue
            ax.plot([p[0] / 1e6 for p in points], [p[1][key] for p in points], style,
                    label=policy if policy == "ppo" else "reference (same episodes, scored per stage)")
        ax.set_title(label)
        ax.set_xlabel("timesteps [M]")
        if log:
            ax.set_yscale("log")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)

    ax = axes[1, 1]
    if "time/agent_steps_per_s" in scalars:
        s, v = scalars["time/agent_steps_per_s"]
        ax.plot(s / 1e6, v, label="agent steps/s")
    ax.set_title("throughput (real agent steps, padding excluded)")
    ax.set_xlabel("timesteps [M]")
    ax.grid(alpha=0.3)
    if "time/env_over_learn" in scalars:
        twin = ax.twinx()
        s, v = scalars["time/env_over_learn"]
        keep = v < 1e3  # runs logged before the callback skipped it: a ratio over ~0 learning time
        s, v = s[keep], v[keep]
        twin.plot(s / 1e6, v, color="tab:red", lw=1, label="env time / learning time")
        twin.set_ylabel("env time / learning time", color="tab:red")
    fig.suptitle(title or "transport train: " + ", ".join(str(d) for d in run_dirs))
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m agents.curves", description=__doc__.splitlines()[0])
    parser.add_argument("run_dirs", nargs="+", metavar="RUN_DIR")
    parser.add_argument("out")
    parser.add_argument("--title")
    args = parser.parse_args(argv)
    plot_training(args.run_dirs, args.out, args.title)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
