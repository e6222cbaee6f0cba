"""Reward terms come back in infos and sum to the reward exactly."""

import math

import numpy as np
import pytest

import transport_env
from transport_env.task import REWARD_TERMS, info_reward_terms


def test_reward_terms_sum_to_the_reward():
    # action_rate and grasp_force are off by default; switched on so that every term is
    # exercised.
    env = transport_env.parallel_env(n_robots=4, payload_mass=1.0,
                                     reward=transport_env.RewardWeights(action_rate=0.5, grasp_force=1.0))
    env.reset(seed=0)
    rng = np.random.default_rng(1)
    nonzero = dict.fromkeys(REWARD_TERMS, False)
    for _ in range(200):
        _, rew, _, _, info = env.step({a: rng.uniform(-1, 1, 3) for a in env.agents})
        terms = info_reward_terms(info["robot_0"])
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
    # progress weight: v.u / (progress_saturation v_des), full from half of v_des on (v1 default)
    quarter = reward_terms(PayloadMotion(0.05 * u, 0.0), 0.2, gamma, np.zeros((3, 3)), np.zeros(3), 1.4, w)
    assert math.isclose(quarter["direction"], 0.5 * w.direction)
    assert math.isclose(sideways["yaw_rate"], -w.yaw_rate * 0.09)
    assert math.isclose(sideways["effort"], -w.effort)
    assert math.isclose(sideways["arm_limit"], -w.arm_limit)


def test_action_rate_prices_the_change_of_the_clipped_actions_from_the_last_step():
    env = transport_env.parallel_env(n_robots=2, payload_mass=0.5,
                                     reward=transport_env.RewardWeights(action_rate=2.0))
    rng = np.random.default_rng(3)
    for seed in (0, 1):  # the second reset must forget the first episode's last action
        env.reset(seed=seed)
        previous = None
        for _ in range(5):
            raw = rng.uniform(-1.5, 1.5, (2, 3))  # partly out of range: the env clips
            _, _, _, _, info = env.step({a: raw[i] for i, a in enumerate(env.agents)})
            clipped = np.clip(raw, -1.0, 1.0)
            expected = 0.0 if previous is None else -2.0 * np.mean((clipped - previous) ** 2)
            assert math.isclose(info["robot_0"]["reward_action_rate"], expected,
                                rel_tol=1e-12, abs_tol=0.0)
            previous = clipped
    default = transport_env.parallel_env(n_robots=2, payload_mass=0.5)
    default.reset(seed=0)
    for _ in range(3):
        _, _, _, _, info = default.step({a: rng.uniform(-1, 1, 3) for a in default.agents})
        assert info["robot_0"]["reward_action_rate"] == 0.0  # v0's reward is unchanged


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


def test_progress_saturation_makes_the_tracking_terms_symmetric_about_the_target_speed():
    from transport_env.config import RewardWeights
    from transport_env.errors import ConfigError
    from transport_env.task import PayloadMotion, reward_terms

    gamma = math.radians(-40)
    u = np.array([math.cos(gamma), math.sin(gamma)])

    def tracking(weights, speed):
        terms = reward_terms(PayloadMotion(speed * u, 0.0), 0.2, gamma, np.zeros((3, 3)),
                             np.zeros(3), 1.4, weights)
        return terms["speed"] + terms["direction"]

    v0, saturated = RewardWeights(progress_saturation=1.0), RewardWeights(progress_saturation=0.5)
    for e in (0.01, 0.05, 0.2):
        slow, fast = 0.2 * (1 - e), 0.2 * (1 + e)
        # v0: running slow costs e more than running fast, which biases learners fast.
        assert math.isclose(tracking(v0, fast) - tracking(v0, slow), e, rel_tol=1e-9)
        assert math.isclose(tracking(saturated, fast), tracking(saturated, slow), rel_tol=1e-12)
    assert math.isclose(tracking(saturated, 0.2), 2.0)
    # A payload at rest still earns no direction reward; at 40% of v_des it earns 80%.
    at_rest = reward_terms(PayloadMotion(np.zeros(2), 0.0), 0.2, gamma, np.zeros((3, 3)),
                           np.zeros(3), 1.4, saturated)
    assert at_rest["direction"] == 0.0
    slow = reward_terms(PayloadMotion(0.08 * u, 0.0), 0.2, gamma, np.zeros((3, 3)), np.zeros(3),
                        1.4, saturated)
    assert math.isclose(slow["direction"], 0.8)
    for bad in (0.0, 1.5, float("nan")):
        with pytest.raises(ConfigError, match=r"reward.progress_saturation must be"):
            RewardWeights(progress_saturation=bad)


def test_default_reward_is_symmetric_about_the_target_speed():
    """v1's default (progress_saturation 0.5): the reward at v_des (1 + e) equals the reward
    at v_des (1 - e) near v_des, and it peaks at v_des, for several targets and headings."""
    from transport_env.config import RewardWeights
    from transport_env.task import PayloadMotion, reward_terms, sum_terms

    weights = RewardWeights()
    assert weights.progress_saturation == 0.5
    for v_des, heading_deg in ((0.2, 30.0), (0.1, -120.0), (0.35, 75.0)):
        gamma = math.radians(heading_deg)
        u = np.array([math.cos(gamma), math.sin(gamma)])

        def reward(speed, v_des=v_des, gamma=gamma, u=u):
            terms = reward_terms(PayloadMotion(speed * u, 0.0), v_des, gamma, np.zeros((3, 3)),
                                 np.zeros(3), 1.4, weights)
            return sum_terms(terms)

        peak = reward(v_des)
        for e in (0.005, 0.02, 0.1, 0.3):
            fast, slow = reward(v_des * (1 + e)), reward(v_des * (1 - e))
            assert math.isclose(fast, slow, rel_tol=1e-12), (v_des, e, fast, slow)
            assert fast < peak
        # and the old default is not symmetric: the check can fail
        old = RewardWeights(progress_saturation=1.0)
        terms = [sum_terms(reward_terms(PayloadMotion(s * u, 0.0), v_des, gamma, np.zeros((3, 3)),
                                        np.zeros(3), 1.4, old)) for s in (1.02 * v_des, 0.98 * v_des)]
        assert terms[0] - terms[1] > 0.019


def test_grasp_force_term_is_the_peak_horizontal_grasp_force_over_the_even_weight_share():
    from transport_env.config import RewardWeights
    from transport_env.vector import TransportBatch

    weights = RewardWeights(grasp_force=2.0)
    config = transport_env.TransportConfig(n_robots=4, reward=weights, duration_s=5.0)
    env = transport_env.TransportEnv(config)
    env.reset(seed=3)
    rng = np.random.default_rng(0)
    mass = config.payload_mass
    seen = []
    for _ in range(60):  # random torques: the team squeezes and pulls the payload
        _, _, _, _, infos = env.step({a: rng.uniform(-1, 1, 3) for a in env.agents})
        forces = env.physics.grasp_forces()
        share = np.linalg.norm(forces[:, :2], axis=-1).max() / (mass * 9.81 / config.n_robots)
        assert infos["robot_0"]["reward_grasp_force"] == pytest.approx(-2.0 * share, rel=1e-12)
        seen.append(share)
    assert max(seen) > 0.05  # the check above saw real internal forces, not only zeros
    # Off by default: the term is 0 and the reward is what it was before the term existed.
    env0 = transport_env.TransportEnv(config.replace(reward=RewardWeights()))
    env0.reset(seed=3)
    _, rewards, _, _, infos = env0.step({a: np.full(3, 0.5) for a in env0.agents})
    assert infos["robot_0"]["reward_grasp_force"] == 0.0
    # The vector env reads the same forces from the batch's cfrc_ext: the same term.
    batch = TransportBatch(config, n_robots=4, num_envs=1, nthread=1)
    batch.reset(seed=3)
    env.reset(seed=int(batch.seeds[0]))  # the batch's copy 0 draws its episode seeds
    for _ in range(20):
        actions = rng.uniform(-1, 1, (1, 4, 3))
        _, _, _, _, info = batch.step(actions)
        _, _, _, _, infos = env.step(dict(zip(env.agents, actions[0], strict=True)))
        assert info["reward_terms"]["grasp_force"][0] == infos["robot_0"]["reward_grasp_force"] != 0.0
