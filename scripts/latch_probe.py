"""Where a PPO model with memory settles, and whether its memory still integrates there.

For each model and each memory mode (``MemorySpec.outside_band``: the model's own, and
the other), runs episodes of a scenario and prints, per episode: success, the steady
speed error, the share of steady-window steps on which the memory integrated the robots'
errors at all (both inside the band, the only samples the "hold" memory takes), and
the memory's along-track integral at the end (team mean). The weights are the same in
both modes; only what the memory adds outside the band differs. docs/training.md
("The latch") quotes its output:

    python scripts/latch_probe.py results/models/ppo_v2_seed1.zip \
        --scenario random-medium --seeds 0 1 2
"""

from __future__ import annotations

import argparse
import dataclasses
import json

import numpy as np

from agents.sb3.policy import PPOPolicy
from transport_env.benchmark.evaluation import run_episode
from transport_env.benchmark.metrics import steady_window
from transport_env.benchmark.scenarios import get_scenario


class _Probed(PPOPolicy):
    """``PPOPolicy`` with another ``outside_band``, and its memory as diagnostics."""

    def diagnostics(self) -> dict[str, np.ndarray]:
        errors = self._memory.errors(self._last_obs)
        inside = np.all(np.abs(errors) < self.memory_spec.band, axis=1)
        return {"memory_along": self._memory.state[:, 0].copy(), "inside_band": inside.astype(float)}

    def act(self, observations):
        self._last_obs = np.stack([observations[a] for a in observations])
        return super().act(observations)


def probe(path: str, mode: str | None, scenario: str, seeds: list[int]) -> list[dict]:
    def make(env):
        policy = _Probed.for_env(env, path)
        if mode is not None:
            policy.memory_spec = dataclasses.replace(policy.memory_spec, outside_band=mode)
        return policy

    rows = []
    for seed in seeds:
        result = run_episode(make, get_scenario(scenario).config(seed), seed)
        traj, m = result.trajectory, result.metrics
        steady = steady_window(len(traj.time))
        inside = traj.diagnostics["inside_band"][steady]
        rows.append({"seed": seed, "converged": bool(m.converged),
                     "speed_error": float(m.speed_error_rel),
                     "integrating": float(inside.mean()),
                     "memory_along_end_s": float(traj.diagnostics["memory_along"][-1].mean())})
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("models", nargs="+")
    parser.add_argument("--scenario", default="random-medium")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    args = parser.parse_args()
    for path in args.models:
        for mode in ("hold", "clip"):
            for row in probe(path, mode, args.scenario, args.seeds):
                print(json.dumps({"model": path, "outside_band": mode, **row}))


if __name__ == "__main__":
    main()
