"""TransportVecEnv: time-limit bootstrapping, terminal observations, seeding, padding, workers."""

import json

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from agents.batched_vec_env import ScaledReward  # noqa: E402
from agents.env_copies import ConfigSource, episode_seed  # noqa: E402
from agents.vec_env import TransportVecEnv  # noqa: E402
from transport_env.task import REWARD_TERMS  # noqa: E402


@pytest.fixture
def scenario_file(tmp_path, small_disk):
    """A fixed scenario as a JSON file (what ConfigSource takes besides suites)."""

    def write(n: int, **extra) -> str:
        path = tmp_path / f"n{n}.json"
        path.write_text(json.dumps(small_disk(n, layout="even", **extra)))
        return str(path)

    return write


def rollout(venv, steps: int, seed: int = 0):
    """Random actions from a fixed stream; returns stacked obs, rewards, dones, infos."""
    rng = np.random.default_rng(seed)
    obs = [venv.reset()]
    rewards, dones, infos = [], [], []
    for _ in range(steps):
        o, r, d, i = venv.step(rng.uniform(-1, 1, (venv.num_envs, 3)).astype(np.float32))
        obs.append(o)
        rewards.append(r)
        dones.append(d)
        infos.append(i)
    return np.stack(obs), np.stack(rewards), np.stack(dones), infos


def test_time_limit_end_is_marked_truncated_with_terminal_observation(scenario_file):
    source = ConfigSource(scenario_file(3), n_range=(2, 3), duration_s=0.05)  # 5 control steps
    venv = TransportVecEnv(source, n_copies=1, seed=0)
    obs, rewards, dones, infos = rollout(venv, 5)
    assert not dones[:4].any()
    assert dones[4].all()
    for slot in range(3):
        info = infos[4][slot]
        assert info["TimeLimit.truncated"] is True
        assert info["terminal_observation"].shape == (7,)
        # The returned observation already belongs to the next episode.
        assert not np.array_equal(info["terminal_observation"], obs[5][slot])
    episode = infos[4][0]["episode"]
    assert episode["l"] == 5
    assert episode["r"] == pytest.approx(rewards[:, 0].sum(), rel=1e-5)
    assert sum(infos[4][0]["episode_reward_terms"].values()) == pytest.approx(episode["r"], rel=1e-6)
    assert set(infos[4][0]["episode_reward_terms"]) == set(REWARD_TERMS)
    assert "episode" not in infos[4][1]  # one entry per episode, not one per robot
    venv.close()


def test_termination_is_not_marked_truncated(scenario_file):
    source = ConfigSource(scenario_file(3, payload_mass=0.6), n_range=(2, 3), duration_s=5.0)
    venv = TransportVecEnv(source, n_copies=1, seed=0)
    venv.reset()
    env = venv.envs[0]
    qadr = env.physics.root_qpos[1]
    # Let go of robot 1 (a teleported arm tip would jerk the stiff grasp), lift it clear of
    # the floor (the stiff contacts would fling it out) and lay it on its side, as
    # tests/test_robustness.py does; the next step sees it.
    env.data.eq_active[env.physics.grasp_eq[1]] = 0
    env.data.qpos[qadr + 2 : qadr + 7] = [0.1, np.cos(np.pi / 4), np.sin(np.pi / 4), 0, 0]
    _, _, dones, infos = venv.step(np.zeros((venv.num_envs, 3), dtype=np.float32))
    assert dones.all()
    assert infos[0]["termination_reason"] == "tip_over"
    for slot in range(3):
        assert infos[slot]["TimeLimit.truncated"] is False
        assert infos[slot]["terminal_observation"].shape == (7,)
    venv.close()


def test_copies_are_seeded_distinctly():
    venv = TransportVecEnv(ConfigSource(n_range=(2, 8)), n_copies=4, seed=3)
    obs = venv.reset().reshape(4, 8, 7)
    configs = venv.get_attr("config", indices=[k * 8 for k in range(4)])
    assert len({(c.n_robots, c.payload_shape, c.target_heading_deg) for c in configs}) == 4
    for a in range(4):
        for b in range(a + 1, 4):
            assert not np.array_equal(obs[a], obs[b])
    seeds = {episode_seed(3 + k, j) for k in range(4) for j in range(50)}
    assert len(seeds) == 200  # no two copies or episodes share a seed
    venv.close()


def test_same_seed_gives_the_same_first_rollout_bit_for_bit():
    source = ConfigSource(n_range=(2, 5), duration_s=0.2)  # several episodes in 60 steps
    a = rollout(TransportVecEnv(source, n_copies=3, seed=11), 60)
    b = rollout(TransportVecEnv(source, n_copies=3, seed=11), 60)
    c = rollout(TransportVecEnv(source, n_copies=3, seed=12), 60)
    for x, y in zip(a[:3], b[:3], strict=True):
        assert np.array_equal(x, y)
    assert not np.array_equal(a[0], c[0])


def test_seed_then_reset_restarts_the_streams():
    source = ConfigSource(n_range=(2, 4), duration_s=0.1)
    venv = TransportVecEnv(source, n_copies=2, seed=0)
    first = rollout(venv, 25)
    venv.seed(5)
    again = rollout(venv, 25)
    fresh = rollout(TransportVecEnv(source, n_copies=2, seed=5), 25)
    assert np.array_equal(again[0], fresh[0]) and np.array_equal(again[1], fresh[1])
    assert not np.array_equal(first[0], again[0])


def test_mixed_n_pads_absent_robots_as_absorbing_states():
    source = ConfigSource(n_range=(2, 6), duration_s=0.1)  # 10 steps per episode
    venv = TransportVecEnv(source, n_copies=4, seed=1)
    obs = venv.reset()
    assert obs.shape == (24, 7) and obs.dtype == np.float32
    assert venv.observation_space.shape == (7,) and venv.action_space.shape == (3,)
    rng = np.random.default_rng(0)
    seen_n = set()
    for _ in range(40):
        n_now = venv.n_robots
        seen_n.update(n_now.tolist())
        obs, rewards, dones, infos = venv.step(rng.uniform(-1, 1, (24, 3)).astype(np.float32))
        assert obs.shape == (24, 7) and rewards.shape == (24,) and dones.shape == (24,)
        for k, n in enumerate(n_now):
            pad = slice(k * 6 + n, (k + 1) * 6)
            assert (rewards[pad] == 0).all() and dones[pad].all()
            for info in infos[pad]:
                assert not info["TimeLimit.truncated"]
                assert not info["terminal_observation"].any()
            real = rewards[k * 6 : k * 6 + n]
            assert (real == real[0]).all() and real[0] != 0  # the team reward, on every robot
        # Padding of the returned observations follows each copy's next episode.
        for k, n in enumerate(venv.n_robots):
            assert not obs[k * 6 + n : (k + 1) * 6].any()
            assert (np.abs(obs[k * 6 : k * 6 + n, :2]).sum(axis=1) > 0).all()
            assert all(venv.observation_space.contains(o) for o in obs[k * 6 : (k + 1) * 6])
    assert len(seen_n) >= 3  # N changed between copies and episodes
    venv.close()


def test_worker_processes_match_in_process():
    source = ConfigSource(n_range=(2, 5), duration_s=0.2)
    local = rollout(TransportVecEnv(source, n_copies=3, seed=4), 50)
    venv = TransportVecEnv(source, n_copies=3, seed=4, n_workers=2)
    try:
        remote = rollout(venv, 50)
        assert venv.get_attr("render_mode") == [None] * venv.num_envs
        # The copies rebuild their envs per config: a set attribute could not last.
        with pytest.raises(AttributeError, match="set_attr is not supported"):
            venv.set_attr("render_mode", "rgb_array")
    finally:
        venv.close()
    venv.close()  # a second close does nothing, as SB3's SubprocVecEnv's
    for x, y in zip(local[:3], remote[:3], strict=True):
        assert np.array_equal(x, y)
    episodes = [[i.get("episode", {}).get("r") for i in step] for step in local[3]]
    assert episodes == [[i.get("episode", {}).get("r") for i in step] for step in remote[3]]
    assert any(r is not None for step in episodes for r in step)


def test_worker_errors_surface_in_the_parent(tmp_path):
    path = tmp_path / "n8.json"
    path.write_text(json.dumps({"n_robots": 8}))
    with pytest.raises(RuntimeError, match="outside n_range"):
        TransportVecEnv(ConfigSource(str(path), n_range=(2, 4)), n_copies=1, n_workers=1)


def test_scaled_reward_keeps_episode_returns_raw(scenario_file):
    source = ConfigSource(scenario_file(2), n_range=(2, 2), duration_s=0.03)
    raw = rollout(TransportVecEnv(source, n_copies=1), 3)
    scaled = rollout(ScaledReward(TransportVecEnv(source, n_copies=1), 0.01), 3)
    assert np.allclose(scaled[1], 0.01 * raw[1])
    assert scaled[3][2][0]["episode"]["r"] == raw[3][2][0]["episode"]["r"]


def test_first_episodes_are_staggered_across_copies(scenario_file):
    source = ConfigSource(scenario_file(2), n_range=(2, 2), duration_s=0.08)  # 8 steps
    venv = TransportVecEnv(source, n_copies=4, seed=0)
    _, _, _, infos = rollout(venv, 16)
    ends = [[t + 1 for t, step in enumerate(infos) if "episode" in step[2 * k]] for k in range(4)]
    # Copy k's first episode lasts (k + 1) / 4 of 8 steps; then full episodes follow.
    assert ends == [[2, 10], [4, 12], [6, 14], [8, 16]]
    unstaggered = rollout(TransportVecEnv(source, n_copies=4, seed=0, stagger=False), 8)[2]
    assert unstaggered[-1].all() and not unstaggered[:-1].any()


def test_target_speed_range_draws_each_episode_s_speed_from_its_seed_alone():
    from transport_env.errors import ConfigError

    plain = ConfigSource(n_range=(2, 8))
    varied = ConfigSource(n_range=(2, 8), target_speed_range=[0.1, 0.3])
    assert varied.target_speed_range == (0.1, 0.3)
    speeds = []
    for seed in range(40):
        config = varied(seed)
        assert config == plain(seed).replace(target_speed=config.target_speed)  # the rest as before
        assert config.target_speed == varied(seed).target_speed  # reproducible
        speeds.append(config.target_speed)
    assert 0.1 <= min(speeds) < 0.13 and 0.27 < max(speeds) <= 0.3
    for bad, match in (((0.3, 0.1), "low <= high"),
                       ((0.1, 0.9), r"target_speed_range must be in \(0.0, 0.5\]"),
                       ((0.2,), r"must be \(low, high\)")):
        with pytest.raises(ConfigError, match=match):
            ConfigSource(target_speed_range=bad)
    with pytest.raises(ConfigError, match="schedule of legs"):
        ConfigSource("waypoints", n_range=(8, 8), target_speed_range=(0.1, 0.3))(0)
