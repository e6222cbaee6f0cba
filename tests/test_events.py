"""Schedules, motor failures and mass changes are config fields the env applies."""

import math

import numpy as np
import pytest

import transport_env
from transport_env import ConfigError, TransportConfig
from transport_env.config import EVENT_TIME_TOLERANCE_S, MassChange, MotorFailure, event_step
from transport_env.vector import TransportBatch


def test_schedule_changes_the_observed_target():
    config = TransportConfig.with_schedule(
        [{"start_s": 0.0, "target_speed": 0.2, "target_heading_deg": 0.0},
         {"start_s": 0.5, "target_speed": 0.1, "target_heading_deg": 90.0}],
        n_robots=3, payload_mass=0.6, layout="explicit",
        placements=[{"grasp_point": [0.5 * math.cos(a), 0.5 * math.sin(a)], "arm_angle_deg": 0.0,
                     "heading_deg": math.degrees(a) + 180.0} for a in (0.0, 2.1, 4.2)],
    )
    env = transport_env.parallel_env(config=config)
    obs, _ = env.reset(seed=0)
    idx = transport_env.OBS_INDEX
    assert obs["robot_0"][idx["target_speed"]] == np.float32(0.2)
    # robot_0 faces 180 deg: relative to a 0 deg target its heading is 180 deg
    assert math.isclose(obs["robot_0"][idx["cos_heading"]], -1.0, abs_tol=1e-6)
    for _ in range(50):
        obs, *_ = env.step({a: np.zeros(3) for a in env.agents})
    assert obs["robot_0"][idx["target_speed"]] == np.float32(0.1)
    # against a 90 deg target, a robot facing 180 deg sits at +90 deg
    assert math.isclose(obs["robot_0"][idx["sin_heading"]], 1.0, abs_tol=1e-3)
    assert math.isclose(env.target_heading, math.pi / 2)


def test_schedule_must_start_at_zero_and_match_the_target():
    with pytest.raises(ConfigError, match=r"schedule\[0\].start_s must be 0"):
        TransportConfig.with_schedule([{"start_s": 1.0, "target_speed": 0.2, "target_heading_deg": 0}])
    with pytest.raises(ConfigError, match="must equal schedule"):
        TransportConfig(schedule=[{"start_s": 0.0, "target_speed": 0.1, "target_heading_deg": 0}])


def test_failed_motors_apply_no_torque_after_the_failure():
    env = transport_env.parallel_env(n_robots=3, payload_mass=0.6,
                                     motor_failures=(MotorFailure(robot=1, time_s=0.05),))
    env.reset(seed=0)
    full = {a: np.ones(3) for a in env.agents}
    env.step(full)
    assert np.all(env.data.ctrl[env.physics.actuators[1]] == 1.0)
    for _ in range(5):
        env.step(full)
    assert np.all(env.data.ctrl[env.physics.actuators[1]] == 0.0)
    assert np.all(env.data.ctrl[env.physics.actuators[0]] == 1.0)
    assert env.physics.grasp_residuals()[1] < 2e-3  # still holding on


def test_mass_change_scales_the_payload_and_is_undone_at_reset():
    env = transport_env.parallel_env(n_robots=4, payload_mass=0.6, layout="even",
                                     mass_change=MassChange(time_s=0.1, factor=2.0))
    body = env.physics.payload_body
    env.reset(seed=0)
    for _ in range(30):
        env.step({a: np.zeros(3) for a in env.agents})
    assert math.isclose(env.model.body_mass[body], 1.2)
    for _ in range(100):
        env.step({a: np.zeros(3) for a in env.agents})
    assert math.isclose(env.global_state().grasp_forces[:, 2].sum(), 1.2 * 9.81, rel_tol=2e-3)
    env.reset(seed=0)
    assert math.isclose(env.model.body_mass[body], 0.6)


def test_mass_change_beyond_capacity_is_refused():
    with pytest.raises(ConfigError, match="mass_change.factor"):
        TransportConfig(n_robots=2, payload_mass=0.6, mass_change={"time_s": 1.0, "factor": 2.0})


def test_motor_failure_of_a_missing_robot_is_refused():
    with pytest.raises(ConfigError, match=r"motor_failures\[\].robot must be in \[0, 2\]"):
        TransportConfig(n_robots=3, payload_mass=0.6, motor_failures=[{"robot": 5, "time_s": 1.0}])


# 0.003 s physics steps, three a control step: MuJoCo's accumulated time is 1e-9 s short
# of 42,712 control steps there (384.408 s) by 1.2e-9 s, past EVENT_TIME_TOLERANCE_S.
DRIFT_PHYSICS_DT, DRIFT_CONTROL_DT, DRIFT_STEP = 0.003, 0.009, 42_712


@pytest.mark.parametrize("drift_s", [-1e-8, 1e-8])
def test_events_fire_by_step_count_whatever_the_accumulated_time(drift_s):
    """The serial and the vector env: a motor failure and a schedule leg at 0.05 s (step
    5) fire after 5 steps although data.time is made to read 1e-8 s off there, as the
    accumulated time drifts in long episodes (the slow test below has the real drift)."""
    legs = [{"start_s": 0.0, "target_speed": 0.2, "target_heading_deg": 0.0},
            {"start_s": 0.05, "target_speed": 0.1, "target_heading_deg": 0.0}]
    config = TransportConfig.with_schedule(legs, n_robots=2, grasp_enabled=False, duration_s=0.2,
                                           motor_failures=[{"robot": 1, "time_s": 0.05}])
    assert config.event_step(0.05) == 5
    env = transport_env.TransportEnv(config)
    env.reset(seed=0)
    batch = TransportBatch(config, n_robots=2, num_envs=1, nthread=1)
    batch.reset(seed=0)
    full = {a: np.ones(3) for a in env.agents}
    for _ in range(4):
        env.step(full)
        batch.step(np.ones((1, 2, 3)))
    env.data.time += drift_s
    batch._layouts[batch._layout_of[0]].fields["time"][0] += drift_s
    env.step(full)
    batch.step(np.ones((1, 2, 3)))
    assert env.target_speed == batch.target_speed[0] == 0.1  # the leg, from the observation after step 5
    assert np.all(env.data.ctrl[env.physics.actuators[1]] == 1.0)
    env.step(full)  # the step taken after 5: robot 1 is limp
    batch.step(np.ones((1, 2, 3)))
    ctrl = batch._layouts[batch._layout_of[0]].fields["ctrl"][0]
    for data_ctrl in (env.data.ctrl, ctrl):
        assert np.all(data_ctrl[env.physics.actuators[1]] == 0.0)
        assert np.all(data_ctrl[env.physics.actuators[0]] == 1.0)


def test_event_steps_are_the_first_step_at_or_after_the_time():
    assert [event_step(t, 0.01) for t in (0.0, 0.05, 0.051, 25.0, 30.0, math.inf)] == [0, 5, 6, 2500, 3000,
                                                                                       math.inf]


@pytest.mark.slow
def test_events_fire_at_their_control_step_where_the_accumulated_time_has_drifted():
    """A motor failure and a schedule leg at 384.408 s fire at control step 42,712,
    though data.time is short of 384.408 s by more than the tolerance there: the time
    comparison fired both a step late (17 s of stepping)."""
    at = DRIFT_STEP * DRIFT_CONTROL_DT
    assert event_step(at, DRIFT_CONTROL_DT) == DRIFT_STEP
    legs = [{"start_s": 0.0, "target_speed": 0.2, "target_heading_deg": 0.0},
            {"start_s": at, "target_speed": 0.1, "target_heading_deg": 0.0}]
    config = TransportConfig.with_schedule(
        legs, n_robots=2, grasp_enabled=False, physics_dt=DRIFT_PHYSICS_DT, control_dt=DRIFT_CONTROL_DT,
        duration_s=at + 1.0, motor_failures=[{"robot": 1, "time_s": at}])
    env = transport_env.TransportEnv(config)
    env.reset(seed=0)
    full = {a: np.ones(3) for a in env.agents}
    for _ in range(DRIFT_STEP):
        env.step(full)
    assert env.data.time < at - EVENT_TIME_TOLERANCE_S  # the drift this test is about
    assert env.target_speed == 0.1  # the leg is in force from the observation after step 42,712
    assert np.all(env.data.ctrl[env.physics.actuators[1]] == 1.0)
    env.step(full)  # the step taken after 42,712: robot 1's motors are limp
    assert np.all(env.data.ctrl[env.physics.actuators[1]] == 0.0)
    assert np.all(env.data.ctrl[env.physics.actuators[0]] == 1.0)
