"""Throughput of the env against raw ``mj_step`` on the same model, in one run.

Shared machines are noisy, so the number that means something is the ratio, measured
back to back: env simulated-seconds per wall-second over raw physics simulated-seconds
per wall-second, both from the same state with the same random controls.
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


def bench_one(n_robots: int, control_steps: int = 2000, seed: int = 0, chunk: int = 100) -> BenchResult:
    """Time ``control_steps`` env steps against raw ``mj_step`` over the same simulated time.

    The run is cut into chunks of ``chunk`` control steps. Each chunk is run twice from
    the same state with the same random controls: once through ``env.step``, once as
    raw ``mj_step`` on a copy of the data. The ratio reported is the median over
    chunks of raw time / env time, so a burst of load from another process skews one
    chunk, not the answer.
    """
    config = bench_config(n_robots)
    env = TransportEnv(config)
    rng = np.random.default_rng(seed)
    skip = config.frame_skip
    model = env.model
    raw = mujoco.MjData(model)
    actuators = env.physics.actuators
    env.reset(seed=seed)
    env_time = raw_time = 0.0
    ratios = []
    for _ in range(max(1, control_steps // chunk)):
        controls = rng.uniform(-1.0, 1.0, (chunk, n_robots, 3)).astype(np.float32)
        actions = [dict(zip(env.possible_agents, c, strict=True)) for c in controls]
        mujoco.mj_copyData(raw, model, env.data)
        start = time.perf_counter()
        for a in actions:
            env.step(a)
        t_env = time.perf_counter() - start
        ended = not env.agents
        start = time.perf_counter()
        for c in controls:
            raw.ctrl[actuators] = c
            mujoco.mj_step(model, raw, skip)
        t_raw = time.perf_counter() - start
        if ended:  # the episode ended inside the chunk; its timing is not comparable
            env.reset()
            continue
        env_time += t_env
        raw_time += t_raw
        ratios.append(t_raw / t_env)
    env.close()
    steps = chunk * len(ratios)
    env_rate = steps / env_time
    return BenchResult(
        n_robots=n_robots,
        env_steps_per_s=env_rate,
        agent_steps_per_s=env_rate * n_robots,
        physics_steps_per_s=steps * skip / raw_time,
        ratio=float(np.median(ratios)),
    )


def run_bench(robots=BENCH_ROBOTS, control_steps: int = 2000) -> list[BenchResult]:
    return [bench_one(n, control_steps) for n in robots]
