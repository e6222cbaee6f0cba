"""Training curves of a ``transport train`` run, as one PNG.

    python -m agents.curves RUN_DIR [RUN_DIR ...] OUT.png

Reads the TensorBoard scalars SB3 and ``agents.sb3.callbacks`` wrote (``RUN_DIR/tb``) and the
evaluations (``RUN_DIR/evaluations.jsonl``, with the reference policy's scores on the same
episodes), and draws: the per-step reward and its named terms, the evaluation's success
rate and mean speed error beside the reference's, and throughput.

A run is a sequence of launches: the first, then each ``--resume`` (a new events file in
the same TensorBoard folder, a new block of evaluations), in the same directory or in the
next one given. A launch resumed from an earlier checkpoint than the last launch reached
replaces the last launch's points from its own first timestep on.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from transport_env.errors import ConfigError
from transport_env.task import REWARD_TERMS

Series = tuple[np.ndarray, np.ndarray]  # (timesteps, values)


def read_scalar_launches(run_dir: Path) -> list[dict[str, Series]]:
    """tag -> (timesteps, values), one dict per launch (events file), oldest first."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    launches = []
    # Events files are named events.out.tfevents.<unix time>.<host>...: sorted = started.
    for events in sorted((run_dir / "tb").glob("*/events.out.tfevents.*")):
        acc = EventAccumulator(str(events), size_guidance={"scalars": 0})
        acc.Reload()
        launches.append({tag: (np.array([e.step for e in acc.Scalars(tag)]),
                               np.array([e.value for e in acc.Scalars(tag)]))
                         for tag in acc.Tags()["scalars"]})
    return launches


def read_evaluation_launches(run_dir: Path) -> list[dict[str, list[tuple[int, dict]]]]:
    """policy ("ppo", "rllib" or "reference") -> [(timesteps, summary), ...], one dict per launch.
    A launch starts where the timesteps go back, or where the reference (scored once
    per launch, first) appears again."""
    launches: list[dict[str, list[tuple[int, dict]]]] = []
    path = run_dir / "evaluations.jsonl"
    last = None
    for line in path.read_text().splitlines() if path.exists() else []:
        record = json.loads(line)
        t, policy = record["timesteps"], record["policy"]
        if not launches or (last is not None and t < last) or (policy == "reference" and launches[-1]):
            launches.append({})
        launches[-1].setdefault(policy, []).append((t, record["summary"]))
        last = t
    return launches


def reward_per_step(scalars: dict[str, Series]) -> dict[str, Series]:
    """Each reward term per step: logged as such (``episode_terms_per_step/``), or for runs
    logged before that, the episode sums over the mean episode length."""
    out = {}
    # RLlib runs (agents.rllib.train) logged the episode length under RLlib's own name.
    length_tag = next((t for t in ("rollout/ep_len_mean", "rollout/episode_len_mean") if t in scalars), None)
    for name in REWARD_TERMS:
        if f"episode_terms_per_step/{name}" in scalars:
            out[f"reward/{name}"] = scalars[f"episode_terms_per_step/{name}"]
        elif f"episode_terms/{name}" in scalars and length_tag is not None:
            steps, values = scalars[f"episode_terms/{name}"]
            length = np.interp(steps, *scalars[length_tag])
            out[f"reward/{name}"] = (steps, values / length)
    return out


def _steps(value) -> np.ndarray:
    """The timesteps of a Series, or of a list of (timesteps, summary) points."""
    return value[0] if isinstance(value, tuple) else np.array([p[0] for p in value], dtype=np.int64)


def _select(value, keep: np.ndarray):
    """``value`` (a Series or a list of points) at the timesteps where ``keep`` holds."""
    if isinstance(value, tuple):
        return value[0][keep], value[1][keep]
    return [p for p, k in zip(value, keep, strict=True) if k]


def _start(launch: dict) -> int:
    firsts = [int(_steps(value)[0]) for value in launch.values() if len(_steps(value))]
    return min(firsts) if firsts else 2**62


def stitch(launches: list[dict]) -> dict:
    """One series per key: each launch's points before the next launch's first timestep.
    Evaluations at that timestep are kept: a resumed launch's first record is the
    reference at its resume step, and the PPO score there is the earlier launch's."""
    merged: dict = {}
    for k, launch in enumerate(launches):
        cut = _start(launches[k + 1]) if k + 1 < len(launches) else 2**62
        for key, value in launch.items():
            steps = _steps(value)
            part = _select(value, steps < cut if isinstance(value, tuple) else steps <= cut)
            if isinstance(value, tuple):
                old = merged.get(key, (np.array([], dtype=np.int64), np.array([])))
                merged[key] = (np.concatenate([old[0], part[0]]), np.concatenate([old[1], part[1]]))
            else:
                merged.setdefault(key, []).extend(part)
    return merged


def _until(series: dict, last: int) -> dict:
    return {key: _select(value, _steps(value) <= last) for key, value in series.items()}


def plot_training(run_dirs, path: str | Path, title: str | None = None, until: int | None = None) -> None:
    from transport_env.benchmark.plots import pyplot

    plt = pyplot()
    run_dirs = [Path(run_dirs)] if isinstance(run_dirs, str | Path) else [Path(d) for d in run_dirs]
    scalar_launches, eval_launches = [], []
    for d in run_dirs:
        if not d.is_dir():
            raise ConfigError(f"run_dirs: {str(d)!r} is not a folder (the --out of a transport train run)")
        scalars_here, evals_here = read_scalar_launches(d), read_evaluation_launches(d)
        if not scalars_here and not evals_here:
            raise ConfigError(f"run_dirs: {str(d)!r} holds no training logs (no tb/ events, no evaluations)")
        scalar_launches += scalars_here
        eval_launches += evals_here
    scalars = stitch([{**launch, **reward_per_step(launch)} for launch in scalar_launches])
    evals = stitch(eval_launches)
    # Where a launch resumed: a reward kernel or the evaluation episodes may change there.
    resumed = [_start(launch) for launch in eval_launches[1:]]
    if until is not None:  # e.g. the checkpoint that was kept, when the run went on past it
        scalars, evals = _until(scalars, until), _until(evals, until)
    fig, axes = plt.subplots(2, 2, figsize=(12, 8))

    ax = axes[0, 0]
    terms = [name for name in REWARD_TERMS if f"reward/{name}" in scalars]
    for name in terms:
        steps, values = scalars[f"reward/{name}"]
        ax.plot(steps / 1e6, values, lw=1.0, label=name)
    if terms and all(len(scalars[f"reward/{n}"][0]) == len(scalars[f"reward/{terms[0]}"][0]) for n in terms):
        ax.plot(scalars[f"reward/{terms[0]}"][0] / 1e6, sum(scalars[f"reward/{n}"][1] for n in terms),
                lw=2.0, label="total")
    ax.set_title("training reward per step (episode means)")
    ax.set_xlabel("timesteps [M]")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)

    for ax, key, label, log in ((axes[0, 1], "success_rate", "evaluation: episodes converged", False),
                                (axes[1, 0], "speed_error_rel", "evaluation: mean speed error (rel.)", True)):
        for policy, style in (("ppo", "o-"), ("rllib", "o-"), ("reference", "s--")):
            points = evals.get(policy, [])
            if not points:
                continue
            ax.plot([p[0] / 1e6 for p in points], [p[1][key] for p in points], style,
                    label=policy if policy != "reference" else "reference (same episodes, scored per stage)")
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
    for ax in axes.ravel():
        for t in resumed:
            if until is None or t <= until:
                ax.axvline(t / 1e6, color="0.5", ls=":", lw=1)
    fig.suptitle(title or "transport train: " + ", ".join(str(d) for d in run_dirs))
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m agents.curves", description=__doc__.splitlines()[0])
    parser.add_argument("run_dirs", nargs="+", metavar="RUN_DIR")
    parser.add_argument("out")
    parser.add_argument("--title")
    parser.add_argument("--until", type=int, metavar="TIMESTEPS", help="draw nothing after this timestep")
    args = parser.parse_args(argv)
    try:
        plot_training(args.run_dirs, args.out, args.title, args.until)
    except ConfigError as exc:
        print(f"agents.curves: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
