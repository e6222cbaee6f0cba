"""The metrics on synthetic trajectories whose answers are known."""

import dataclasses
import math

import numpy as np
import pytest

from transport_env.benchmark.metrics import (
    ARM_AT_LIMIT,
    NOT_CONVERGED,
    Trajectory,
    convergence_time,
    episode_metrics,
    internal_force,
    recovery_time,
)

DT = 0.01


def _traj(speed, heading_deg, gamma_deg=30.0, v_des=0.2, arm_deg=10.0, events=(), reason=None):
    t = np.arange(1, len(speed) + 1) * DT
    ang = np.radians(heading_deg)
    vel = np.stack([speed * np.cos(ang), speed * np.sin(ang)], axis=1)
    pos = np.concatenate([np.cumsum(vel * DT, axis=0), np.zeros((len(t), 1))], axis=1)
    n = 2
    return Trajectory(
        time=t, payload_position=pos, payload_velocity=vel, payload_yaw=np.zeros(len(t)),
        payload_yaw_rate=np.full(len(t), 0.01), robot_positions=np.zeros((len(t), n, 2)),
        robot_headings=np.zeros((len(t), n)), forward_speeds=np.zeros((len(t), n)),
        arm_angles=np.full((len(t), n), math.radians(arm_deg)), grasp_forces=np.ones((len(t), n, 3)),
        actions=np.full((len(t), n, 3), 0.5), diagnostics={},
        target_speeds=np.full(len(t), v_des), target_headings=np.full(len(t), math.radians(gamma_deg)),
        termination_reason=reason, arm_limit=math.radians(81.0), event_times=tuple(events),
    )


def test_convergence_time_is_when_the_payload_enters_the_band_for_good():
    speed = np.full(1000, 0.2)
    speed[:300] = 0.1  # slow for 3 s
    speed[500] = 0.15  # one excursion at 5.01 s
    traj = _traj(speed, np.full(1000, 30.0))
    assert math.isclose(convergence_time(traj), 5.02)
    m = episode_metrics(traj, seed=3)
    assert m.converged and m.failure is None and m.seed == 3
    assert m.speed_error_rel == pytest.approx(0.0, abs=1e-12)
    assert m.heading_error_deg == pytest.approx(0.0, abs=1e-9)
    assert m.yaw_rate_rms == pytest.approx(0.01)
    assert m.effort == pytest.approx(0.75)
    assert m.max_grasp_force_N == pytest.approx(math.sqrt(3))


def test_in_band_fraction_separates_settled_from_hovering():
    settled = episode_metrics(_traj(np.full(1000, 0.2), np.full(1000, 30.0)), seed=0)
    assert settled.in_band_fraction == 1.0
    # Hovering at the tolerance: the direction swings 30 +- 3 deg, inside 2 deg 47% of
    # the time, and the last excursion ends 0.5 s before the end, so it still "converges".
    t = np.arange(1000)
    heading = 30.0 + 3.0 * np.sin(2 * np.pi * t / 100.0)
    heading[-50:] = 30.0
    hovering = episode_metrics(_traj(np.full(1000, 0.2), heading), seed=0)
    assert hovering.converged and hovering.convergence_time_s > 9.0
    window = heading[750:]
    assert hovering.in_band_fraction == pytest.approx(np.mean(np.abs(window - 30.0) <= 2.0), abs=1e-9)
    assert 0.4 < hovering.in_band_fraction < 0.6


def test_arm_at_stop_fraction_counts_robot_samples_on_the_stop_in_the_steady_window():
    traj = _traj(np.full(1000, 0.2), np.full(1000, 30.0))
    assert episode_metrics(traj, seed=0).arm_at_stop_fraction == 0.0  # arms at 10 deg
    arms = np.full((1000, 2), math.radians(10.0))
    arms[750::5, 0] = math.radians(80.5)  # robot 0 on its stop every 5th steady sample
    arms[:750, 1] = math.radians(-80.9)   # robot 1 on its stop only before the window
    traj.arm_angles = arms
    assert episode_metrics(traj, seed=0).arm_at_stop_fraction == pytest.approx(0.5 * 0.2)


def test_direction_error_and_lateral_drift():
    traj = _traj(np.full(1000, 0.2), np.full(1000, 33.0))  # 3 deg off, for 10 s at 0.2 m/s
    m = episode_metrics(traj, seed=0)
    assert not m.converged and m.failure == NOT_CONVERGED
    assert m.heading_error_deg == pytest.approx(3.0)
    travelled = 0.2 * 999 * DT  # from the first recorded sample to the last
    assert m.lateral_drift_m == pytest.approx(travelled * math.sin(math.radians(3.0)), rel=1e-9)


def test_failures_are_named():
    at_limit = _traj(np.full(100, 0.05), np.full(100, 30.0), arm_deg=80.5)
    assert episode_metrics(at_limit, 0).failure == ARM_AT_LIMIT
    tipped = _traj(np.full(100, 0.2), np.full(100, 30.0), reason="tip_over")
    assert episode_metrics(tipped, 0).failure == "tip_over"


def test_recovery_time_after_an_event():
    speed = np.full(2000, 0.2)
    speed[1000:1400] = 0.17  # 15% slow for 4 s after an event at 10 s
    traj = _traj(speed, np.full(2000, 30.0), events=(10.0,))
    assert recovery_time(traj) == pytest.approx(4.0, abs=DT)
    speed[1990] = 0.1  # a late excursion: recovered only after it
    assert recovery_time(_traj(speed, np.full(2000, 30.0), events=(10.0,))) == pytest.approx(9.92)
    speed[-1] = 0.1  # out of band at the very end: never recovered
    assert recovery_time(_traj(speed, np.full(2000, 30.0), events=(10.0,))) is None
    assert recovery_time(_traj(speed, np.full(2000, 30.0))) is None


def test_an_event_window_starts_at_the_sample_the_env_runs_under_its_leg():
    """Two legs at 1.5 s and 2.5 s, a payload one control step behind the target: each
    leg is recovered one step after it starts. MuJoCo's accumulated time puts the step
    that reaches 2.5 s at 2.4999999999999..., a sample the env already runs under the new
    leg (``EVENT_TIME_TOLERANCE_S``); a window without the tolerance scores it under the
    old leg, which then ends out of band and is never recovered."""
    n = 300
    t = np.cumsum(np.full(n, DT))  # accumulated as MuJoCo does
    assert t[249] < 2.5  # the sample that reaches 2.5 s, under the third leg
    v_des = np.where(t >= 2.5 - 1e-9, 0.2, np.where(t >= 1.5 - 1e-9, 0.15, 0.2))
    gamma = np.where(t >= 2.5 - 1e-9, -30.0, np.where(t >= 1.5 - 1e-9, 90.0, 30.0))
    lagged = np.concatenate([[0], np.arange(n - 1)])  # one control step late
    traj = _traj(v_des[lagged], gamma[lagged], events=(1.5, 2.5))
    traj = dataclasses.replace(traj, time=t, target_speeds=v_des, target_headings=np.radians(gamma))
    assert recovery_time(traj) == pytest.approx(DT, abs=1e-9)


class _Constant:
    """A policy that commands ``value`` on every motor of every robot."""

    def __init__(self, value, env):
        self.value, self.agents = value, env.possible_agents

    def reset(self, seed=None):
        pass

    def act(self, observations):
        return {a: np.full(3, self.value) for a in observations}


WEIGHT_SHARE_N = 1.2  # a vertical grasp force of the size each arm holds on `paper`


def _forces(*xy):
    """One sample of grasp forces (1, N, 3): the given horizontal parts, each arm holding
    ``WEIGHT_SHARE_N`` vertically."""
    return np.array([[[x, y, WEIGHT_SHARE_N] for x, y in xy]])


def test_internal_force_is_the_horizontal_force_that_cancels():
    # Equal and opposite: 2|F| internal, no net force.
    assert internal_force(_forces((3.0, 4.0), (-3.0, -4.0))) == pytest.approx([10.0], abs=1e-12)
    # All parallel: nothing cancels, whatever the magnitudes.
    assert internal_force(_forces((1.0, 2.0), (2.0, 4.0), (0.5, 1.0))) == pytest.approx([0.0], abs=1e-12)
    # At right angles: |F_0| + |F_1| - |F_0 + F_1|.
    assert internal_force(_forces((1.0, 0.0), (0.0, 1.0))) == pytest.approx([2.0 - math.sqrt(2.0)], abs=1e-12)
    # The vertical parts (the weight each arm holds) never count.
    assert internal_force(np.array([[[0.0, 0.0, 5.0], [0.0, 0.0, -2.0]]])) == pytest.approx([0.0], abs=1e-12)


def test_grasp_force_metrics_split_horizontal_from_vertical_and_use_the_steady_window():
    """Two robots squeeze at 4 N before the steady window (one 10 N spike); in the window
    they squeeze with 0.5 N for its first half and push side by side for the second."""
    n = 1000
    xy = np.zeros((n, 2, 2))
    xy[:750, 0], xy[:750, 1] = (4.0, 0.0), (-4.0, 0.0)
    xy[100, 0], xy[100, 1] = (6.0, 8.0), (-6.0, -8.0)  # the spike: |F_xy| = 10 N each
    xy[750:875, 0], xy[750:875, 1] = (0.3, 0.4), (-0.3, -0.4)
    xy[875:, 0] = xy[875:, 1] = (0.3, 0.4)
    forces = np.concatenate([xy, np.full((n, 2, 1), WEIGHT_SHARE_N)], axis=-1)
    traj = dataclasses.replace(_traj(np.full(n, 0.2), np.full(n, 30.0)), grasp_forces=forces)
    m = episode_metrics(traj, seed=0)
    assert m.max_grasp_force_xy_N == pytest.approx(10.0, abs=1e-12)
    assert m.mean_grasp_force_xy_N == pytest.approx(0.5, abs=1e-12)  # both robots, the window only
    assert m.max_internal_force_N == pytest.approx(20.0, abs=1e-12)  # 2 x 10 N at the spike
    assert m.internal_force_N == pytest.approx(0.5 * 1.0 + 0.5 * 0.0, abs=1e-12)
    # The 3D magnitudes keep the vertical part, over the whole episode.
    assert m.max_grasp_force_N == pytest.approx(math.hypot(10.0, WEIGHT_SHARE_N), abs=1e-12)
    horizontal = np.linalg.norm(xy, axis=-1)
    assert m.mean_grasp_force_N == pytest.approx(np.mean(np.hypot(horizontal, WEIGHT_SHARE_N)), abs=1e-12)


GRASP_FORCE_FIELDS = ("max_grasp_force_N", "mean_grasp_force_N", "max_grasp_force_xy_N",
                      "mean_grasp_force_xy_N", "internal_force_N", "max_internal_force_N")


def test_the_harness_records_the_grasp_forces_of_every_control_step():
    """What ``run_episode`` records is, step for step, what the env reports after each
    step (the episode is deterministic, so a second run by hand gives the same forces)."""
    from transport_env.benchmark.evaluation import run_episode
    from transport_env.config import TransportConfig
    from transport_env.env import TransportEnv

    config = TransportConfig(n_robots=3, duration_s=0.2)
    result = run_episode(lambda env: _Constant(0.3, env), config, 4)
    env = TransportEnv(config)
    env.reset(seed=4)
    by_hand = []
    while env.agents:
        env.step({a: np.full(3, 0.3) for a in env.agents})
        by_hand.append(env.global_state().grasp_forces)
    env.close()
    assert len(by_hand) == round(config.duration_s / config.control_dt)
    by_hand = np.stack(by_hand)
    np.testing.assert_array_equal(result.trajectory.grasp_forces, by_hand)
    assert result.metrics.max_grasp_force_xy_N == float(np.linalg.norm(by_hand[..., :2], axis=-1).max())


def test_without_a_grasp_every_grasp_force_metric_is_zero_and_no_metric_is_nan():
    from transport_env.benchmark.evaluation import run_episode
    from transport_env.config import TransportConfig

    config = TransportConfig(n_robots=2, duration_s=0.1, grasp_enabled=False)
    m = run_episode(lambda env: _Constant(0.5, env), config, 0).metrics
    assert all(getattr(m, name) == 0.0 for name in GRASP_FORCE_FIELDS)
    floats = [v for v in m.as_dict().values() if isinstance(v, float)]
    assert floats and all(math.isfinite(v) for v in floats)


def test_effort_counts_actions_as_the_env_applies_them():
    """A command of 5 on every motor is applied as 1: effort is 3, the scale's top."""
    from transport_env.benchmark.evaluation import run_episode
    from transport_env.config import TransportConfig

    config = TransportConfig(n_robots=2, duration_s=0.05)
    loud = run_episode(lambda env: _Constant(5.0, env), config, 0).metrics.effort
    full = run_episode(lambda env: _Constant(1.0, env), config, 0).metrics.effort
    assert loud == full == pytest.approx(3.0)
