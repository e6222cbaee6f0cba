"""Rolling resistance of the drive wheels (``RobotSpec.wheel_rolling_resistance``).

A free robot (grasp disabled) driven by equal wheel torques settles where the motor
force ``2 tau / r`` balances the viscous drag ``f_xi v`` of ``baselines.dynamics`` plus
the rolling drag ``C_rr F_n`` of its two wheels; ``F_n`` is read from MuJoCo's contacts.
"""

import math

import mujoco
import numpy as np
import pytest

from baselines.dynamics import RobotParams
from transport_env.config import TransportConfig
from transport_env.errors import ConfigError
from transport_env.physics import TransportPhysics
from transport_env.robot import GRAVITY, RobotSpec

WHEEL_COMMAND = -0.5  # the even layout faces both robots inwards; reversing parts them
SETTLE_STEPS = 1500  # 3 s at 2 ms: ten drag time constants m_t / f_xi


def _steady_speed(c_rr: float, command: float = WHEEL_COMMAND) -> tuple[float, float, RobotSpec]:
    spec = RobotSpec(wheel_rolling_resistance=c_rr)
    physics = TransportPhysics(TransportConfig(n_robots=2, layout="even", grasp_enabled=False,
                                               payload_mass=0.5, robot=spec))
    physics.reset(_layout(physics))
    controls = np.zeros((2, 3))
    controls[:, :2] = command
    physics.set_controls(controls)
    physics.step(SETTLE_STEPS)
    speed = physics.proprioception().forward_speed
    load = physics.wheel_normal_forces()[0].sum()
    return abs(float(speed[0])), float(load), spec


def _layout(physics):
    from transport_env.layout import make_layout
    return make_layout(physics.config, np.random.default_rng(0))


def test_wheel_loads_are_the_floor_contacts_normal_forces():
    physics = TransportPhysics(TransportConfig(n_robots=2, layout="even", grasp_enabled=False,
                                               payload_mass=0.5))
    physics.reset(_layout(physics))
    physics.step(500)
    d, total, force = physics.data, 0.0, np.zeros(6)
    for k in range(d.ncon):
        mujoco.mj_contactForce(physics.model, d, k, force)
        total += force[0]
    weight = 2 * physics.config.robot.total_mass * GRAVITY
    assert math.isclose(total, weight, rel_tol=1e-3)
    wheels = physics.wheel_normal_forces()
    # Two wheels and four casters share each robot's weight (the wheels about 16%);
    # a symmetric robot loads its wheels alike.
    assert 0.0 < wheels.sum() < weight
    assert np.allclose(wheels, wheels[0, 0])


@pytest.mark.parametrize("c_rr", [0.05, 0.1])
def test_rolling_drag_is_c_rr_times_the_wheel_load(c_rr):
    free_speed, _, spec = _steady_speed(0.0)
    speed, load, spec = _steady_speed(c_rr)
    params = RobotParams.from_spec(spec)
    drive = 2 * abs(WHEEL_COMMAND) * spec.wheel_torque_limit / spec.wheel_radius
    assert math.isclose(free_speed, drive / params.f_xi, rel_tol=0.01)
    assert math.isclose(speed, (drive - c_rr * load) / params.f_xi, rel_tol=0.01)
    assert speed < free_speed


DRAG_TOLERANCE = 1e-3
"""Relative; measured 6e-5 to 6e-4 over these speeds (the fade below 5 mm/s of rim speed
and the cap at rest are far from them)."""


@pytest.mark.parametrize("command", [-0.2, -0.4, -0.6])  # 0.08, 0.20, 0.32 m/s at C_rr 0.1
def test_steady_drag_is_c_rr_f_n_over_mass_change_speeds(command):
    # mass-change carries at 0.2 m/s on C_rr 0.1; the drag a steady robot feels is what its
    # motors push beyond the viscous drag f_xi v.
    speed, load, spec = _steady_speed(0.1, command)
    params = RobotParams.from_spec(spec)
    drive = 2 * abs(command) * spec.wheel_torque_limit / spec.wheel_radius
    drag = drive - params.f_xi * speed
    assert 0.05 < speed < 0.4
    assert abs(drag / (0.1 * load) - 1.0) < DRAG_TOLERANCE


def test_a_parked_robot_stays_parked():
    physics = TransportPhysics(TransportConfig(n_robots=2, layout="even", grasp_enabled=False,
                                               payload_mass=0.5,
                                               robot=RobotSpec(wheel_rolling_resistance=0.2)))
    physics.reset(_layout(physics))
    physics.step(500)
    speed = physics.proprioception().forward_speed
    assert np.abs(speed).max() < 1e-4


@pytest.mark.parametrize("bad", [-0.01, 0.5, math.nan])
def test_rolling_resistance_out_of_range_is_refused(bad):
    with pytest.raises(ConfigError, match=r"robot.wheel_rolling_resistance must be (in \[0.0, 0.2\]|finite)"):
        RobotSpec(wheel_rolling_resistance=bad)
