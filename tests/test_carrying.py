"""The robots really carry the payload: it hangs on their arm tips, they do not tip."""

import math

import numpy as np
import pytest

import transport_env
from transport_env.robot import RobotSpec

CAPACITY = RobotSpec().payload_capacity


def _max_tilt_deg(env):
    return math.degrees(math.acos(min(1.0, float(env.physics.uprightness().min()))))


# Two point grasps are two ball joints: the payload is free to swing about the line
# through them, and settles with its centre of mass below that line. Only the even
# layout puts that line through the centre, so N = 2 is tested there; N >= 3 grasps
# hold the payload in any layout.
@pytest.mark.parametrize("n, layout", [(2, "even"), (4, "random"), (8, "random")])
def test_zero_action_holds_the_payload_for_60_s(n, layout):
    env = transport_env.parallel_env(n_robots=n, payload_mass=0.8, layout=layout, duration_s=60.0)
    env.reset(seed=n)
    start = env.global_state().payload_position
    zero = {a: np.zeros(3) for a in env.agents}
    worst_tilt = 0.0
    while env.agents:
        _, _, term, _, info = env.step(zero)
        assert not any(term.values()), env.termination_reason
        worst_tilt = max(worst_tilt, _max_tilt_deg(env))
    end = env.global_state().payload_position
    sink = start[2] - end[2]
    drift = float(np.linalg.norm(end[:2] - start[:2]))
    assert sink < 0.005, sink
    assert drift < 0.01, drift
    assert worst_tilt < 5.0, worst_tilt
    assert math.isclose(env.data.time, 60.0, abs_tol=1e-6)


@pytest.mark.parametrize("n, layout", [(2, "even"), (4, "random")])
def test_full_torque_manoeuvres_at_capacity_do_not_tip(n, layout):
    """Bang-bang full torque on every motor, switching at random, with the payload at
    the documented capacity per robot."""
    env = transport_env.parallel_env(n_robots=n, payload_mass=CAPACITY * n, layout=layout,
                                     duration_s=20.0)
    env.reset(seed=10 + n)
    rng = np.random.default_rng(n)
    worst_tilt = 0.0
    action = {}
    k = 0
    while env.agents:
        if k % 50 == 0:  # a new full-torque command every 0.5 s
            action = {a: rng.choice([-1.0, 1.0], 3) for a in env.agents}
        _, _, term, _, info = env.step(action)
        assert not any(term.values()), env.termination_reason
        worst_tilt = max(worst_tilt, _max_tilt_deg(env))
        k += 1
    assert worst_tilt < 15.0, worst_tilt


def test_grasp_forces_carry_the_payload_weight():
    env = transport_env.parallel_env(n_robots=4, payload_mass=1.2, layout="random")
    env.reset(seed=3)
    for _ in range(100):
        env.step({a: np.zeros(3) for a in env.agents})
    forces = env.global_state().grasp_forces
    assert forces.shape == (4, 3)
    assert math.isclose(forces[:, 2].sum(), 1.2 * 9.81, rel_tol=1e-3)
    assert np.all(forces[:, 2] > 0)
