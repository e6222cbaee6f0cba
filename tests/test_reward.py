"""Reward terms come back in infos and sum to the reward exactly."""

import math

import numpy as np

import transport_env
from transport_env.task import REWARD_TERMS


def test_reward_terms_sum_to_the_reward():
    env = transport_env.parallel_env(n_robots=4, payload_mass=1.0)
    env.reset(seed=0)
    rng = np.random.default_rng(1)
    nonzero = dict.fromkeys(REWARD_TERMS, False)
    for _ in range(200):
        _, rew, _, _, info = env.step({a: rng.uniform(-1, 1, 3) for a in env.agents})
        terms = info["robot_0"]["reward_terms"]
        assert tuple(terms) == REWARD_TERMS
        total = 0.0
        for name in REWARD_TERMS:
            total += terms[name]
            nonzero[name] |= terms[name] != 0.0
        assert all(r == total for r in rew.values())  # exact, shared team reward
    assert all(nonzero.values()), nonzero


def test_tracking_terms_peak_at_the_target_velocity():
    from transport_env.config import RewardWeights
    from transport_env.task import PayloadMotion, reward_terms

    w = RewardWeights()
    gamma = math.radians(30)
    u = np.array([math.cos(gamma), math.sin(gamma)])
    at_target = reward_terms(PayloadMotion(0.2 * u, 0.0), 0.2, gamma, np.zeros((3, 3)), np.zeros(3),
                             1.4, w)
    assert math.isclose(at_target["speed"], w.speed) and math.isclose(at_target["direction"], w.direction)
    sideways = reward_terms(PayloadMotion(0.2 * np.array([-u[1], u[0]]), 0.3), 0.2, gamma,
                            np.ones((3, 3)), np.full(3, 1.4), 1.4, w)
    assert sideways["speed"] < 0.01 and sideways["direction"] < 0.01
    at_rest = reward_terms(PayloadMotion(np.zeros(2), 0.0), 0.2, gamma, np.zeros((3, 3)), np.zeros(3),
                           1.4, w)
    assert at_rest["direction"] == 0.0 and at_rest["speed"] < 1e-6  # holding still earns nothing
    half = reward_terms(PayloadMotion(0.1 * u, 0.0), 0.2, gamma, np.zeros((3, 3)), np.zeros(3), 1.4, w)
    assert math.isclose(half["direction"], 0.5 * w.direction)
    assert math.isclose(sideways["yaw_rate"], -w.yaw_rate * 0.09)
    assert math.isclose(sideways["effort"], -w.effort)
    assert math.isclose(sideways["arm_limit"], -w.arm_limit)


def test_state_holds_the_global_quantities():
    env = transport_env.parallel_env(n_robots=3, payload_mass=0.9, layout="even")
    env.reset(seed=0)
    for _ in range(50):
        env.step({a: np.zeros(3) for a in env.agents})
    state = env.state()
    names = transport_env.state_fields(3)
    assert state.shape == env.state_space.shape == (len(names),)
    gs = env.global_state()
    z = dict(zip(names, state, strict=True))
    assert math.isclose(z["payload_z"], gs.payload_position[2], rel_tol=1e-6)
    assert math.isclose(sum(z[f"grasp_{i}_fz"] for i in range(3)), 0.9 * 9.81, rel_tol=1e-3)
