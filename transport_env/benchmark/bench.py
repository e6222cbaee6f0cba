"""Throughput of the serial and vector envs against raw physics on the same model, in one run.

Shared machines are noisy, so the number that means something is the ratio, measured
back to back: env simulated-seconds per wall-second over raw physics simulated-seconds
per wall-second, both from the same state with the same random controls. The serial
env is measured against ``mj_step`` on one ``MjData``, the vector env
(``transport_env.vector``) against ``mujoco.batch.Batch.step`` on the same models and
threads, its warp backend (``bench_warp``) against ``mjw.step`` on the same mjw Model.
``bench_controller`` prices the reference controller against the env step.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import mujoco
import numpy as np

from transport_env.benchmark.registry import load_policy
from transport_env.benchmark.scenarios import paper_config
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
    """One row: ``backend`` "serial" (one ``TransportEnv``), "vector" (``num_envs``
    copies on ``nthread`` threads) or "warp" (``num_envs`` copies on the Warp ``device``);
    ``physics_steps_per_s`` counts raw ``mj_step``s (``mjw.step`` world-steps for "warp";
    all copies); ``ratio`` = env throughput / raw physics throughput."""

    n_robots: int
    env_steps_per_s: float
    agent_steps_per_s: float
    physics_steps_per_s: float
    ratio: float
    backend: str = "serial"
    num_envs: int = 1
    nthread: int = 1
    device: str | None = None  # the Warp device of a "warp" row

    def as_dict(self) -> dict:
        row = {
            "backend": self.backend,
            "n_robots": self.n_robots,
            "num_envs": self.num_envs,
            "nthread": self.nthread,
            "env_steps_per_s": self.env_steps_per_s,
            "agent_steps_per_s": self.agent_steps_per_s,
            "physics_steps_per_s": self.physics_steps_per_s,
            "ratio": self.ratio,
        }
        if self.device is not None:
            row["device"] = self.device
        return row


@dataclass(frozen=True)
class ControllerCost:
    """An ``adaptive`` row: the reference controller's ``act`` against the env's step,
    per control step of one team of ``n_robots``, from one closed-loop run. With
    ``num_envs`` 1 the serial env and ``act`` on one team; with K > 1 the vector env and
    one ``act_rows`` over all K teams, both divided by K."""

    n_robots: int
    us_per_step: float
    env_us_per_step: float
    num_envs: int = 1
    backend: str = "adaptive"

    def as_dict(self) -> dict:
        return {"backend": self.backend, "n_robots": self.n_robots, "num_envs": self.num_envs,
                "us_per_step": self.us_per_step, "env_us_per_step": self.env_us_per_step,
                "ratio": self.us_per_step / self.env_us_per_step}


class _Timings:
    """Accumulates chunks of (env time, raw physics time) into one ``BenchResult``."""

    def __init__(self, n_robots: int, copies: int, skip: int, backend: str, nthread: int,
                 device: str | None = None):
        self.n, self.copies, self.skip, self.backend, self.nthread = n_robots, copies, skip, backend, nthread
        self.device = device
        self.env_time = self.raw_time = 0.0
        self.steps = 0
        self.ratios: list[float] = []

    def add(self, steps: int, t_env: float, t_raw: float) -> None:
        self.env_time += t_env
        self.raw_time += t_raw
        self.steps += steps
        self.ratios.append(t_raw / t_env)

    def result(self) -> BenchResult:
        env_rate = self.steps * self.copies / self.env_time
        return BenchResult(n_robots=self.n, env_steps_per_s=env_rate, agent_steps_per_s=env_rate * self.n,
                           physics_steps_per_s=self.steps * self.copies * self.skip / self.raw_time,
                           ratio=float(np.median(self.ratios)), backend=self.backend,
                           num_envs=self.copies, nthread=self.nthread, device=self.device)


class _SerialBench:
    """One ``TransportEnv`` against ``mj_step`` on a copy of its data."""

    def __init__(self, n_robots: int, seed: int):
        config = bench_config(n_robots)
        self.env = TransportEnv(config)
        self.env.reset(seed=seed)
        self.raw = mujoco.MjData(self.env.model)
        self.timings = _Timings(n_robots, 1, config.frame_skip, "serial", 1)

    def chunk(self, rng: np.random.Generator, steps: int, count: bool = True) -> None:
        env, model, raw = self.env, self.env.model, self.raw
        controls = rng.uniform(-1.0, 1.0, (steps, env.config.n_robots, 3)).astype(np.float32)
        actions = [dict(zip(env.possible_agents, c, strict=True)) for c in controls]
        mujoco.mj_copyData(raw, model, env.data)
        start = time.perf_counter()
        for a in actions:
            env.step(a)
        t_env = time.perf_counter() - start
        ended = not env.agents
        actuators, skip = env.physics.actuators, self.timings.skip
        start = time.perf_counter()
        for c in controls:
            raw.ctrl[actuators] = c
            mujoco.mj_step(model, raw, skip)
        t_raw = time.perf_counter() - start
        if ended:  # the episode ended inside the chunk; its timing is not comparable
            env.reset()
        elif count:
            self.timings.add(steps, t_env, t_raw)


class _VectorBench:
    """A ``TransportBatch`` against ``Batch.step`` on a second batch of the same models
    and threads, started from a copy of its state."""

    def __init__(self, n_robots: int, num_envs: int, nthread: int | None, seed: int):
        import mujoco.batch

        from transport_env.vector import TransportBatch

        self.env = TransportBatch(bench_config(n_robots), n_robots, num_envs, seed=seed, nthread=nthread)
        self.env.reset()
        (self.layout,) = self.env._layouts.values()
        self.raw = mujoco.batch.Batch(self.layout.idle_model, num_envs, self.env.nthread)
        self.raw.set_models(self.layout.models)
        self.raw_ctrl = self.raw.bind("ctrl")
        self.timings = _Timings(n_robots, num_envs, self.env.frame_skip, "vector", self.env.nthread)

    def chunk(self, rng: np.random.Generator, steps: int, count: bool = True) -> None:
        env, raw, k = self.env, self.raw, self.env.num_envs
        controls = rng.uniform(-1.0, 1.0, (steps, k, env.n, 3))
        raw.state[:] = self.layout.batch.state
        start = time.perf_counter()
        ended = False
        for a in controls:
            _, _, terminated, truncated, _ = env.step(a)
            ended |= bool(terminated.any() or truncated.any())
        t_env = time.perf_counter() - start
        idx, skip = env._action_idx, env.frame_skip
        start = time.perf_counter()
        for a in controls:
            self.raw_ctrl[:, idx] = a.reshape(k, -1)
            raw.step(nstep=skip)
        t_raw = time.perf_counter() - start
        if count and not ended:  # a reset inside the chunk makes its timing incomparable
            self.timings.add(steps, t_env, t_raw)


class _WarpBench:
    """A ``WarpBatch`` against ``mjw.step`` on a second mjw Data of the
    same mjw Model, started from a copy of its worlds' state."""

    def __init__(self, n_robots: int, num_envs: int, device: str | None, seed: int):
        import mujoco_warp as mjw
        import warp as wp

        from transport_env.warp_backend import STATE_FIELDS, WarpBatch

        self.mjw, self.wp, self.fields = mjw, wp, STATE_FIELDS
        self.env = WarpBatch(bench_config(n_robots), n_robots, num_envs, seed=seed, device=device)
        self.env.reset()
        (self.group,) = self.env._groups.values()
        ref, sizes = self.group.reference, self.env.sizes
        with wp.ScopedDevice(self.env.device):
            self.raw = mjw.put_data(ref, mujoco.MjData(ref), nworld=num_envs, nconmax=sizes.nconmax,
                                    njmax=sizes.njmax)
        self.graph = None
        self.timings = _Timings(n_robots, num_envs, self.env.frame_skip, "warp", 1, str(self.env.device))

    def _raw_step(self) -> None:
        mjw, wp, g = self.mjw, self.wp, self.group
        if self.graph is not None:
            wp.capture_launch(self.graph)
        elif self.env.device.is_cuda:  # as the env does: kernels are compiled, replay a graph
            with wp.ScopedCapture() as capture:
                for _ in range(self.env.frame_skip):
                    mjw.step(g.model, self.raw)
            self.graph = capture.graph
            wp.capture_launch(self.graph)
        else:
            for _ in range(self.env.frame_skip):
                mjw.step(g.model, self.raw)

    def chunk(self, rng: np.random.Generator, steps: int, count: bool = True) -> None:
        env, wp, k = self.env, self.wp, self.env.num_envs
        controls = rng.uniform(-1.0, 1.0, (steps, k, env.n, 3))
        with wp.ScopedDevice(env.device):
            for name in self.fields:
                wp.copy(getattr(self.raw, name), getattr(self.group.data, name))
            ctrl = self.raw.ctrl.numpy()
            idx = env._action_idx
            wp.synchronize_device()
            start = time.perf_counter()
            ended = False
            for a in controls:
                _, _, terminated, truncated, _ = env.step(a)
                ended |= bool(terminated.any() or truncated.any())
            wp.synchronize_device()
            t_env = time.perf_counter() - start
            start = time.perf_counter()
            for a in controls:
                # The host-side control write, as the env's numpy API makes (an alias on the CPU).
                ctrl[:, idx] = a.reshape(k, -1)
                if not env.device.is_cpu:
                    self.raw.ctrl.assign(ctrl)
                self._raw_step()
            wp.synchronize_device()
            t_raw = time.perf_counter() - start
        if count and not ended:
            self.timings.add(steps, t_env, t_raw)


def bench_warp(n_robots: int, num_envs: int = 8, device: str | None = None, control_steps: int = 20,
               seed: int = 0, chunk: int = 5) -> BenchResult:
    """``bench_vector`` for ``WarpBatch`` on ``device``, against raw
    ``mjw.step`` on the same mjw Model: chunks of ``chunk`` control steps, each run twice
    from the same world states with the same random controls; the first chunk (which
    compiles the kernels on a cold Warp cache) is not counted."""
    bench = _WarpBench(n_robots, num_envs, device, seed)
    rng = np.random.default_rng(seed)
    bench.chunk(rng, 1, count=False)
    for _ in range(max(1, control_steps // chunk)):
        bench.chunk(rng, chunk)
    return bench.timings.result()


def bench_one(n_robots: int, control_steps: int = 2000, seed: int = 0, chunk: int = 100) -> BenchResult:
    """Time ``control_steps`` env steps against raw ``mj_step`` over the same simulated time.

    The run is cut into chunks of ``chunk`` control steps. Each chunk is run twice from
    the same state with the same random controls: once through ``env.step``, once as
    raw ``mj_step`` on a copy of the data. The ratio reported is the median over
    chunks of raw time / env time, so a burst of load from another process skews one
    chunk, not the answer.
    """
    bench = _SerialBench(n_robots, seed)
    rng = np.random.default_rng(seed)
    for _ in range(max(1, control_steps // chunk)):
        bench.chunk(rng, chunk)
    bench.env.close()
    return bench.timings.result()


def bench_vector(n_robots: int, num_envs: int = 32, nthread: int | None = None, control_steps: int = 200,
                 seed: int = 0, chunk: int = 20) -> BenchResult:
    """``TransportBatch`` of ``num_envs`` copies against raw ``Batch.step``, as ``bench_one``:
    chunks of ``chunk`` control steps, each run twice from the same batch state with the
    same random controls, once through ``TransportBatch.step`` and once as ``Batch.step``
    on a second batch of the same models and threads; the median chunk ratio. The first
    chunk warms up and is not counted."""
    bench = _VectorBench(n_robots, num_envs, nthread, seed)
    rng = np.random.default_rng(seed)
    bench.chunk(rng, chunk, count=False)
    for _ in range(max(1, control_steps // chunk)):
        bench.chunk(rng, chunk)
    return bench.timings.result()


def bench_pair(n_robots: int, control_steps: int = 2000, num_envs: int = 32, nthread: int | None = None,
               seed: int = 0, rounds: int = 10) -> tuple[BenchResult, BenchResult]:
    """Serial and vector rows at one N, their chunks interleaved (serial, vector, serial,
    ...) so that a change of the machine's load between them hits both alike. Each
    round runs ``control_steps / rounds`` serial control steps and as many vector copy
    steps divided among the ``num_envs`` copies."""
    serial = _SerialBench(n_robots, seed)
    vector = _VectorBench(n_robots, num_envs, nthread, seed)
    rng = np.random.default_rng(seed)
    per_round = max(1, control_steps // rounds)
    vector_steps = max(2, per_round // num_envs * 4)  # vector copies are cheaper: more steps per chunk
    vector.chunk(rng, vector_steps, count=False)
    for _ in range(rounds):
        serial.chunk(rng, per_round)
        vector.chunk(rng, vector_steps)
    serial.env.close()
    return serial.timings.result(), vector.timings.result()


def bench_controller(n_robots: int = 8, control_steps: int = 500, seed: int = 0) -> ControllerCost:
    """The adaptive controller driving the paper's task (random layout, seed ``seed``):
    wall time of ``act`` and of ``env.step`` per control step, timed in one loop."""
    env = TransportEnv(paper_config().replace(n_robots=n_robots))
    policy = load_policy("adaptive")(env)
    obs, _ = env.reset(seed=seed)
    policy.reset(seed)
    t_act = t_env = 0.0
    for _ in range(control_steps):
        start = time.perf_counter()
        actions = policy.act(obs)
        t_act += time.perf_counter() - start
        start = time.perf_counter()
        obs, *_ = env.step(actions)
        t_env += time.perf_counter() - start
        if not env.agents:
            obs, _ = env.reset()
            policy.reset()
    env.close()
    return ControllerCost(n_robots, 1e6 * t_act / control_steps, 1e6 * t_env / control_steps)


def bench_controller_vector(n_robots: int = 8, num_envs: int = 32, nthread: int | None = None,
                            control_steps: int = 50, seed: int = 0) -> ControllerCost:
    """``bench_controller`` on ``num_envs`` copies of the paper's task: one ``act_rows``
    over all robots of all copies against one ``TransportBatch.step``, per team."""
    from transport_env.vector import TransportBatch

    config = paper_config().replace(n_robots=n_robots)
    env = TransportBatch(config, n_robots, num_envs, seed=seed, nthread=nthread)
    obs = env.reset()
    # for_env reads a copy's robot and control step, which every copy shares.
    policy = load_policy("adaptive")(env.shells[0])
    t_act = t_env = 0.0
    for _ in range(control_steps):
        start = time.perf_counter()
        actions = policy.act_rows(obs.reshape(-1, obs.shape[-1]))
        t_act += time.perf_counter() - start
        start = time.perf_counter()
        obs, _, terminated, truncated, _ = env.step(actions.reshape(num_envs, n_robots, 3))
        t_env += time.perf_counter() - start
        policy.forget(np.flatnonzero(np.repeat(terminated | truncated, n_robots)))
    per_team = 1e6 / (control_steps * num_envs)
    return ControllerCost(n_robots, t_act * per_team, t_env * per_team, num_envs)


def run_bench(robots=BENCH_ROBOTS, control_steps: int = 2000, num_envs: int = 32,
              nthread: int | None = None, vector: bool = True) -> list:
    """Serial and vector rows for each N, then the controller's row at N = 8."""
    rows: list = []
    for n in robots:
        if vector:
            rows.extend(bench_pair(n, control_steps, num_envs, nthread))
        else:
            rows.append(bench_one(n, control_steps))
    rows.append(bench_controller(8, max(100, control_steps // 4)))
    if vector:
        rows.append(bench_controller_vector(8, num_envs, nthread, max(10, control_steps // 40)))
    return rows
