"""Wheels roll on the floor through friction contacts: the measured motion of a free
robot follows the differential-drive kinematics r(wR+wL)/2 and r(wR-wL)/(2 half_track)."""

import numpy as np
import pytest

import transport_env

MODERATE = [(0.5, 0.5), (0.6, 0.2), (0.2, 0.7), (-0.4, -0.1), (0.5, -0.5)]


@pytest.mark.parametrize("right, left", MODERATE)
def test_free_robot_follows_wheel_kinematics(right, left):
    env = transport_env.parallel_env(n_robots=2, layout="even", grasp_enabled=False,
                                     payload_size=1.0, payload_mass=0.5, duration_s=10.0)
    env.reset(seed=0)
    spec = env.config.robot
    phys = env.physics
    action = {"robot_0": np.array([right, left, 0.0]), "robot_1": np.zeros(3)}
    speed, yaw, speed_model, yaw_model = [], [], [], []
    for k in range(300):
        env.step(action)
        if k >= 100:  # past the start-up transient
            own = phys.proprioception()
            yaw_rate, forward = own.yaw_rate, own.forward_speed
            w_r, w_l = phys.wheel_rates()[0]
            speed.append(forward[0])
            yaw.append(yaw_rate[0])
            speed_model.append(spec.wheel_radius * (w_r + w_l) / 2)
            yaw_model.append(spec.wheel_radius * (w_r - w_l) / (2 * spec.half_track))
    speed, yaw = np.array(speed), np.array(yaw)
    speed_model, yaw_model = np.array(speed_model), np.array(yaw_model)
    # Within 3% of the larger of the two motions, sample by sample.
    scale = max(np.abs(speed_model).max(), np.abs(yaw_model).max() * spec.half_track)
    assert scale > 0.02  # the robot really moves
    assert np.abs(speed - speed_model).max() <= 0.03 * max(np.abs(speed_model).max(), 1e-9) + 1e-4
    if np.abs(yaw_model).max() > 0.05:
        assert np.abs(yaw - yaw_model).max() <= 0.03 * np.abs(yaw_model).max()
