"""PettingZoo API conformance, seeding and the AEC form."""

import numpy as np
import pytest
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test

import transport_env
from transport_env import OBS_FIELDS


@pytest.mark.parametrize("n", [2, 5, 16])
def test_parallel_api(n, small_disk):
    env = transport_env.parallel_env(**small_disk(n, duration_s=1.0))
    parallel_api_test(env, num_cycles=150)
    assert env.metadata["name"] == "transport_v3"
    assert env.possible_agents == [f"robot_{i}" for i in range(n)]


@pytest.mark.parametrize("n", [2, 5, 16])
def test_parallel_seed(n, small_disk):
    parallel_seed_test(lambda: transport_env.parallel_env(**small_disk(n, duration_s=0.5)), num_cycles=60)


@pytest.mark.parametrize("n", [2, 5, 16])
def test_same_seed_same_actions_is_bit_identical(n, small_disk):
    """reset(seed) plus the same actions reproduces the trajectory to the last bit."""
    rng = np.random.default_rng(7)
    actions = rng.uniform(-1, 1, (60, n, 3)).astype(np.float32)

    def rollout():
        env = transport_env.parallel_env(**small_disk(n, obs_noise=1.0))
        obs, _ = env.reset(seed=123)
        trace = [np.stack(list(obs.values()))]
        for a in actions:
            obs, *_ = env.step(dict(zip(env.agents, a, strict=True)))
            trace.append(np.stack(list(obs.values())))
        return np.array(trace), env.data.qpos.copy(), env.data.qvel.copy()

    (o1, q1, v1), (o2, q2, v2) = rollout(), rollout()
    assert np.array_equal(o1, o2)
    assert np.array_equal(q1, q2) and np.array_equal(v1, v2)


def test_different_seeds_give_different_random_layouts(small_disk):
    env = transport_env.parallel_env(**small_disk(4))
    env.reset(seed=1)
    a = env.layout.core_positions.copy()
    env.reset(seed=2)
    assert not np.allclose(a, env.layout.core_positions)


def test_aec_form_passes_api_test(small_disk):
    api_test(transport_env.env(**small_disk(3, duration_s=0.3)), num_cycles=40)


def test_spaces_are_cached_and_sized_independently_of_n(small_disk):
    for n in (2, 7, 16):
        env = transport_env.parallel_env(**small_disk(n))
        agent = env.possible_agents[-1]
        assert env.observation_space(agent) is env.observation_space(agent)
        assert env.action_space(agent) is env.action_space(agent)
        assert env.observation_space(agent).shape == (len(OBS_FIELDS),)
        assert env.action_space(agent).shape == (3,)


def test_model_and_named_bodies_are_exposed(small_disk):
    import mujoco

    env = transport_env.parallel_env(**small_disk(3))
    assert mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_BODY, "payload") >= 0
    for i in range(3):
        assert mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_BODY, f"robot_{i}") >= 0
    assert isinstance(env.data, mujoco.MjData)


def test_truncation_at_duration(small_disk):
    env = transport_env.parallel_env(**small_disk(2, duration_s=0.05))
    env.reset(seed=0)
    for k in range(5):
        _, _, term, trunc, _ = env.step({a: np.zeros(3) for a in env.agents})
        assert not any(term.values())
        assert all(trunc.values()) == (k == 4)
    assert env.agents == []
    with pytest.raises(RuntimeError, match="reset"):
        env.step({})
