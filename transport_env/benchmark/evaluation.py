"""Run any policy on seeded episodes and score it; every policy is treated alike."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np

from transport_env.benchmark.metrics import METRICS, EpisodeMetrics, Trajectory, episode_metrics
from transport_env.config import TransportConfig
from transport_env.env import TransportEnv
from transport_env.policy import Policy

PolicyFactory = Callable[[TransportEnv], Policy]


@dataclass(frozen=True)
class EpisodeResult:
    metrics: EpisodeMetrics
    trajectory: Trajectory | None
    wall_time_s: float


def run_episode(
    make_policy: PolicyFactory,
    config: TransportConfig,
    seed: int,
    record: bool = True,
    frame_callback: Callable[[TransportEnv], None] | None = None,
) -> EpisodeResult:
    """One episode of ``config`` under the policy ``make_policy(env)``, seeded by ``seed``.

    The policy sees observations only. Global quantities for the metrics are read
    here, from ``env.global_state()``, after each step.
    """
    env = TransportEnv(config, render_mode="rgb_array" if frame_callback else None)
    policy = make_policy(env)
    start = time.perf_counter()
    obs, _ = env.reset(seed=seed)
    policy.reset(seed)
    diagnose = getattr(policy, "diagnostics", None)
    rec: dict[str, list] = {k: [] for k in (
        "time", "payload_position", "payload_velocity", "payload_yaw", "payload_yaw_rate",
        "robot_positions", "robot_headings", "forward_speeds", "arm_angles", "grasp_forces", "actions",
        "target_speeds", "target_headings",
    )}
    diag: dict[str, list] = {}
    reason = None
    steps = grounded = 0
    while env.agents:
        actions = policy.act(obs)
        obs, _, term, _, info = env.step(actions)
        reason = env.termination_reason
        steps += 1
        # Counted before the break: the step that ends the episode may be the contact.
        grounded += env.physics.payload_floor_contact()
        if reason is not None:
            break
        gs = env.global_state()
        own = env.physics.proprioception()
        for key, value in (
            ("time", gs.time_s), ("payload_position", gs.payload_position),
            ("payload_velocity", gs.payload_velocity), ("payload_yaw", gs.payload_yaw),
            ("payload_yaw_rate", gs.payload_yaw_rate), ("robot_positions", gs.robot_positions),
            ("robot_headings", gs.robot_headings), ("forward_speeds", own.forward_speed.copy()),
            ("arm_angles", own.arm_angle.copy()), ("grasp_forces", gs.grasp_forces),
            # As the env applies them: clipped to [-1, 1].
            ("actions", np.clip(np.stack([np.asarray(actions[a], dtype=float) for a in env.possible_agents]),
                                -1.0, 1.0)),
            ("target_speeds", env.target_speed), ("target_headings", env.target_heading),
        ):
            rec[key].append(value)
        if record and callable(diagnose):
            for name, values in diagnose().items():
                diag.setdefault(name, []).append(np.asarray(values, dtype=float))
        if frame_callback is not None:
            frame_callback(env)
    env.close()
    if not rec["time"]:  # ended on the first step: keep the metrics well defined
        gs = env.global_state()
        rec = {k: [v] for k, v in zip(rec, _state_row(env, gs), strict=True)}
    traj = Trajectory(
        **{k: np.asarray(v) for k, v in rec.items()},
        diagnostics={k: np.asarray(v) for k, v in diag.items()},
        termination_reason=reason,
        arm_limit=config.robot.arm_limit,
        event_times=event_times(config),
        payload_grounded_fraction=grounded / max(steps, 1),
        control_dt=config.control_dt,
    )
    metrics = episode_metrics(traj, seed)
    return EpisodeResult(metrics, traj if record else None, time.perf_counter() - start)


def event_times(config: TransportConfig) -> tuple[float, ...]:
    """Times at which the task changes under the robots: the metrics' recovery events."""
    times = [f.time_s for f in config.motor_failures]
    if config.mass_change is not None:
        times.append(config.mass_change.time_s)
    if config.schedule is not None:
        times += [leg.start_s for leg in config.schedule[1:]]
    return tuple(sorted(set(times)))


def _state_row(env: TransportEnv, gs) -> tuple:
    n = env.config.n_robots
    return (gs.time_s, gs.payload_position, gs.payload_velocity, gs.payload_yaw, gs.payload_yaw_rate,
            gs.robot_positions, gs.robot_headings, np.zeros(n), env.physics.arm_angles(),
            gs.grasp_forces, np.zeros((n, 3)), env.target_speed, env.target_heading)


def evaluate(
    make_policy: PolicyFactory,
    configs: Iterable[tuple[int, TransportConfig]],
    record: bool = False,
) -> list[EpisodeResult]:
    """Run ``make_policy`` on each (seed, config) in order."""
    return [run_episode(make_policy, config, seed, record=record) for seed, config in configs]


def summary(results: list[EpisodeResult]) -> dict:
    """Success rate and episode count, then mean errors and the share of each failure."""
    n = len(results)
    out: dict = {"success_rate": 0.0, "episodes": n}
    if not n:
        return out
    metrics = [r.metrics for r in results]
    out["success_rate"] = float(np.mean([m.converged for m in metrics]))
    for key, info in METRICS.items():
        if info.mean_in_summary:
            out[key] = float(np.mean([getattr(m, key) for m in metrics]))
    for failure in sorted({m.failure for m in metrics if m.failure is not None}):
        out[f"failure_{failure}"] = float(np.mean([m.failure == failure for m in metrics]))
    return out
