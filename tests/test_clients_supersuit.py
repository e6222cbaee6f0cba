"""SuperSuit + stable-baselines3 as clients, with the real packages (docs/frameworks.md)."""

import numpy as np
import pytest

ss = pytest.importorskip("supersuit", reason="SuperSuit is not installed (pip install -e '.[clients]')")
sb3 = pytest.importorskip("stable_baselines3", reason="stable-baselines3 is not installed")

import transport_env  # noqa: E402
from transport_env.wrappers.supersuit import supersuit_sb3_vec_env  # noqa: E402

N = 4
FIELDS = {"n_robots": N, "payload_size": 0.46, "payload_mass": 1.0, "max_cycles": 12}


def _plain_chain(**extra):
    """The tutorial's two calls, nothing of ours in between."""
    vec = ss.pettingzoo_env_to_vec_env_v1(transport_env.parallel_env(**FIELDS, **extra))
    return ss.concat_vec_envs_v1(vec, 1, num_cpus=0, base_class="stable_baselines3")


def _actions(steps, n_envs, seed=0):
    return np.random.default_rng(seed).uniform(-1, 1, (steps, n_envs, 3)).astype(np.float32)


def test_each_agent_gets_its_own_terminal_observation():
    """Through SuperSuit's own chain, every agent's terminal_observation is that robot's last
    observation (v0's shared info dict gave every agent the last robot's)."""
    vec = _plain_chain()
    vec.venv.reset(seed=3)  # SB3VecEnvWrapper.reset(seed) would call the missing seed()
    reference = transport_env.parallel_env(**FIELDS)
    reference.reset(seed=3)
    for k, a in enumerate(_actions(12, N)):
        last_obs, *_ = reference.step(dict(zip(reference.agents, a, strict=True)))
        _, _, dones, infos = vec.step(a)
        assert dones.all() == (k == 11)
    terminal = np.stack([info["terminal_observation"] for info in infos])
    assert np.array_equal(terminal, np.stack(list(last_obs.values())))
    distinct = {tuple(row) for row in terminal.round(6)}
    assert len(distinct) == N, terminal


def test_supersuit_alone_has_no_seed_and_drops_truncation_and_last_infos():
    """The three faults of SuperSuit's SB3 chain that ``supersuit_sb3_vec_env`` fixes; when a
    SuperSuit release fixes them this test fails, and the wrapper can go."""
    vec = _plain_chain()
    with pytest.raises(AttributeError, match="seed"):
        vec.seed(0)
    vec.reset()
    for a in _actions(12, N):
        _, rewards, dones, infos = vec.step(a)
    assert dones.all() and not any("TimeLimit.truncated" in info for info in infos)
    # The last step's infos are the automatic reset's: every reward term reads 0, though
    # the step's reward (its effort term, at least) is not.
    assert all(info[f"reward_{t}"] == 0.0 for info in infos for t in transport_env.REWARD_TERMS)
    assert (rewards != 0.0).all()


def _reward_sum(info):
    return sum(info[f"reward_{t}"] for t in transport_env.REWARD_TERMS)


def test_wrapper_marks_the_time_limit_as_truncation_and_seeds():
    vec = supersuit_sb3_vec_env(transport_env.parallel_env(**FIELDS), num_vec_envs=2)
    assert vec.num_envs == 2 * N
    vec.seed(5)
    first = vec.reset()
    vec.seed(5)
    assert np.array_equal(vec.reset(), first)  # seeded: the same layouts again
    assert not np.array_equal(first[:N], first[N:])  # copy i is seeded 5 + i
    for k, a in enumerate(_actions(12, 2 * N)):
        _, rewards, dones, infos = vec.step(a)
        assert dones.all() == (k == 11)
    assert all(info["TimeLimit.truncated"] is True for info in infos)
    assert all(info["termination_code"] == 0 for info in infos)
    # The last step's own infos: its reward terms, adding up to its reward.
    for info, reward in zip(infos, rewards, strict=True):
        assert info["reward_effort"] < 0.0
        assert _reward_sum(info) == pytest.approx(reward, rel=1e-5)


def test_unseeded_copies_draw_different_episodes():
    """SuperSuit cloudpickles one env into every copy, generator state and all: unseeded
    (PPO(seed=None) never calls seed()), every copy drew the same layouts, every episode."""
    vec = supersuit_sb3_vec_env(transport_env.parallel_env(**FIELDS), num_vec_envs=3)
    first = vec.reset().reshape(3, N, -1)
    assert not np.array_equal(first[0], first[1]) and not np.array_equal(first[1], first[2])
    for a in _actions(12, 3 * N):  # through the automatic reset at the time limit
        obs, _, dones, _ = vec.step(a)
    assert dones.all()
    after = obs.reshape(3, N, -1)
    assert not np.array_equal(after[0], after[1]) and not np.array_equal(after[1], after[2])


def test_wrapper_keeps_a_termination_a_termination(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # MuJoCo writes MUJOCO_LOG.TXT on the blow-up below
    vec = supersuit_sb3_vec_env(transport_env.parallel_env(**FIELDS))
    vec.seed(0)
    vec.reset()
    for a in _actions(3, N):
        _, _, dones, _ = vec.step(a)
        assert not dones.any()
    # What a diverged integrator leaves behind: the env ends the episode as "unstable".
    vec.venv.vec_envs[0].par_env.data.qvel[:] = np.nan
    _, _, dones, infos = vec.step(_actions(1, N)[0])
    assert dones.all()
    assert all(info["TimeLimit.truncated"] is False for info in infos)
    code = transport_env.TERMINATION_CODES["unstable"]
    assert all(info["termination_code"] == code for info in infos)


def test_ppo_learns_on_n4_through_supersuit():
    """PPO.learn on N = 4 through SuperSuit: the wrapper (seeded) and the plain chain."""
    from stable_baselines3 import PPO

    vec = supersuit_sb3_vec_env(transport_env.parallel_env(**{**FIELDS, "max_cycles": 50}))
    model = PPO("MlpPolicy", vec, n_steps=64, batch_size=128, n_epochs=2, seed=0, device="cpu")
    model.learn(total_timesteps=2 * 64 * N)
    assert model.num_timesteps == 2 * 64 * N
    plain = PPO("MlpPolicy", _plain_chain(), n_steps=32, batch_size=64, n_epochs=1, device="cpu")
    plain.learn(total_timesteps=32 * N)
    assert plain.num_timesteps == 32 * N
