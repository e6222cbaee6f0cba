"""Throughput of the env against raw ``mj_step`` on the same model, in one run.

Shared machines are noisy, so the number that means something is the ratio, measured
back to back: env simulated-seconds per wall-second over raw physics simulated-seconds
per wall-second, both from the same initial state with the same random controls.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import mujoco
import numpy as np

from transport_env.config import TransportConfig
from transport_env.env import TransportEnv

BENCH_ROBOTS = (2, 4, 8, 16)


def bench_config(n_robots: int) -> TransportConfig:
    """An even layout on a disk large enough for ``n_robots``, a light payload."""
    return TransportConfig(
        n_robots=n_robots,
        layout="even",
        payload_size=max(0.5, 0.05 * n_robots),
        payload_mass=0.2 * n_robots,
        duration_s=1e4,
    )


@dataclass(frozen=True)
class BenchResult:
    n_robots: int
    env_steps_per_s: float
    agent_steps_per_s: float
    physics_steps_per_s: float
    ratio: float

    def as_dict(self) -> dict:
        return {
            "n_robots": self.n_robots,
            "env_steps_per_s": self.env_steps_per_s,
            "agent_steps_per_s": self.agent_steps_per_s,
            "physics_steps_per_s": self.physics_steps_per_s,
            "ratio": self.ratio,
        }


def bench_one(n_robots: int, control_steps: int = 2000, seed: int = 0, repeats: int = 3) -> BenchResult:
    """Time ``control_steps`` env steps and the same simulated time of raw ``mj_step``.

    Env and raw runs alternate ``repeats`` times and the fastest of each is kept, so a
    burst of load from another process penalises neither side.
    """
    config = bench_config(n_robots)
    env = TransportEnv(config)
    rng = np.random.default_rng(seed)
    controls = rng.uniform(-1.0, 1.0, (control_steps, n_robots, 3)).astype(np.float32)
    action_dicts = [{a: c[i] for i, a in enumerate(env.possible_agents)} for c in controls]
    skip = config.frame_skip

    raw_model = env.model
    raw_data = mujoco.MjData(raw_model)
    actuators = env.physics.actuators

    best_env = best_raw = float("inf")
    for _ in range(repeats):
        env.reset(seed=seed)
        start = time.perf_counter()
        for actions in action_dicts:
            env.step(actions)
        best_env = min(best_env, time.perf_counter() - start)

        env.reset(seed=seed)
        mujoco.mj_copyData(raw_data, raw_model, env.data)
        start = time.perf_counter()
        for c in controls:
            raw_data.ctrl[actuators] = c
            mujoco.mj_step(raw_model, raw_data, skip)
        best_raw = min(best_raw, time.perf_counter() - start)

    env.close()
    sim_time = control_steps * config.control_dt
    env_rate = control_steps / best_env
    return BenchResult(
        n_robots=n_robots,
        env_steps_per_s=env_rate,
        agent_steps_per_s=env_rate * n_robots,
        physics_steps_per_s=control_steps * skip / best_raw,
        ratio=(sim_time / best_env) / (sim_time / best_raw),
    )


def run_bench(robots=BENCH_ROBOTS, control_steps: int = 2000) -> list[BenchResult]:
    return [bench_one(n, control_steps) for n in robots]
