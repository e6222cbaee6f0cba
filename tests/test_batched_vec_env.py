"""BatchedVecEnv: the SB3 adapter on the vector env: no padding, episode infos, memory."""

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from agents.batched_vec_env import BatchedVecEnv  # noqa: E402
from agents.env_copies import ConfigSource  # noqa: E402
from agents.memory import MemorySpec  # noqa: E402
from transport_env.env import TransportEnv  # noqa: E402
from transport_env.errors import ConfigError  # noqa: E402
from transport_env.task import REWARD_TERMS  # noqa: E402


def test_slots_are_real_robots_and_episode_infos_add_up():
    source = ConfigSource("random", n_range=(2, 4), duration_s=0.1)
    venv = BatchedVecEnv(source, n_copies=6, seed=4, stagger=False, nthread=1)
    assert venv.num_envs == int(venv.n_robots.sum())  # no padding
    obs = venv.reset()
    assert np.allclose(obs[:, 0] ** 2 + obs[:, 1] ** 2, 1.0, atol=1e-6)
    rng = np.random.default_rng(0)
    first = np.concatenate([[0], np.cumsum(venv.n_robots)[:-1]])
    returns = np.zeros(venv.n_copies)
    episodes = 0
    for _ in range(25):  # 10 control steps per episode: every copy ends twice
        obs, rewards, dones, infos = venv.step(rng.uniform(-1, 1, (venv.num_envs, 3)).astype(np.float32))
        returns += rewards[first]
        for c, slot in enumerate(first):
            if not dones[slot]:
                continue
            episodes += 1
            ep = infos[slot]
            assert ep["episode"]["l"] == 10 and ep["n_robots"] == venv.n_robots[c]
            assert ep["episode"]["r"] == pytest.approx(returns[c], abs=1e-4)
            terms = sum(ep["episode_reward_terms"][t] for t in REWARD_TERMS)
            assert terms == pytest.approx(ep["episode"]["r"])
            assert all(dones[slot:slot + venv.n_robots[c]])
            for s in range(slot, slot + venv.n_robots[c]):
                assert infos[s]["TimeLimit.truncated"] and infos[s]["terminal_observation"].shape == (7,)
            # The episode is the scenario's episode of that seed.
            assert TransportEnv(source(ep["episode_seed"])).config.n_robots == venv.n_robots[c]
            returns[c] = 0.0
    assert episodes == 2 * venv.n_copies


def test_memory_is_appended_and_restarts_with_each_episode():
    source = ConfigSource("random", n_range=(3, 3), duration_s=0.05)
    venv = BatchedVecEnv(source, n_copies=2, seed=0, memory=MemorySpec(), stagger=False, nthread=1)
    obs = venv.reset()
    assert obs.shape == (6, 9) and venv.observation_space.shape == (9,)
    zero = np.zeros((6, 3), dtype=np.float32)
    for _ in range(4):
        obs, _, dones, infos = venv.step(zero)
    assert not dones.any()
    obs, _, dones, infos = venv.step(zero)
    assert dones.all()
    assert infos[0]["terminal_observation"].shape == (9,)
    # The new episode's memory holds one step of integration at most.
    assert np.abs(obs[:, 7:]).max() <= MemorySpec().control_dt * MemorySpec().band


def test_a_memory_spec_for_another_control_step_is_refused():
    source = ConfigSource(n_range=(2, 3), duration_s=0.2)
    venv = BatchedVecEnv(source, n_copies=2, memory=MemorySpec(control_dt=0.02), nthread=1)
    with pytest.raises(ConfigError, match="memory.control_dt=0.02 must equal the env's control_dt=0.01"):
        venv.reset()


def test_the_process_adapter_still_trains(tmp_path):
    """``--vec-env process`` (the worker adapter the shipped recipes pin) keeps working."""
    import json

    from transport_env.cli import main

    assert main(["train", "--smoke", "--vec-env", "process", "--out", str(tmp_path)]) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert 0 < summary["throughput"]["agent_steps"] < summary["throughput"]["slot_steps"] == 384  # padding
