"""An agent observes only itself: nothing about the payload, the others or N."""

import mujoco
import numpy as np

import transport_env
from transport_env import Placement

ROBOT_0 = Placement(grasp_point=(0.5, 0.0), arm_angle_deg=25.0, heading_deg=150.0)


def _env(n, shape, size, mass):
    others = [
        Placement(grasp_point=(0.5 * np.cos(a), 0.5 * np.sin(a)), arm_angle_deg=0.0,
                  heading_deg=float(np.degrees(a + np.pi)))
        for a in np.linspace(0, 2 * np.pi, n, endpoint=False)[1:]
    ]
    if shape == "rectangle":  # grasp points on the rectangle's edges instead
        others = [
            Placement(grasp_point=(x, y), arm_angle_deg=0.0, heading_deg=-90.0 if y > 0 else 90.0)
            for x, y in [(-0.35, 0.3), (0.0, 0.3), (0.35, 0.3), (-0.3, -0.3), (0.2, -0.3)][: n - 1]
        ]
    return transport_env.parallel_env(n_robots=n, payload_shape=shape, payload_size=size,
                                      payload_mass=mass, layout="explicit",
                                      placements=(ROBOT_0, *others))


def test_same_robot_state_gives_same_observation_whatever_the_payload_and_n():
    env_a = _env(3, "disk", 0.5, 0.4)
    env_b = _env(6, "rectangle", (1.0, 0.6), 2.0)
    rng = np.random.default_rng(0)
    for env in (env_a, env_b):
        env.reset(seed=0)
    for _ in range(5):
        vel = rng.normal(size=6) * 0.3
        arm_rate = rng.normal()
        for env in (env_a, env_b):
            p = env.physics
            env.data.qvel[p.root_dof[0] : p.root_dof[0] + 6] = vel
            env.data.qvel[p.arm_dof[0]] = arm_rate
            mujoco.mj_forward(env.model, env.data)
        obs_a, obs_b = env_a.observe()["robot_0"], env_b.observe()["robot_0"]
        assert np.array_equal(obs_a, obs_b)
        assert obs_a.shape == obs_b.shape == (len(transport_env.OBS_FIELDS),)


def test_payload_is_not_in_the_observation():
    """Changing only the payload's state leaves every observation unchanged."""
    env = _env(4, "disk", 0.5, 1.0)
    env.reset(seed=0)
    before = env.observe()
    p = env.physics
    env.data.qvel[p.payload_dof : p.payload_dof + 6] = [0.3, -0.2, 0.1, 0.5, 0.2, 1.0]
    mujoco.mj_forward(env.model, env.data)
    after = env.observe()
    for a in before:
        assert np.array_equal(before[a], after[a])
