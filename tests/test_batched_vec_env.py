"""BatchedVecEnv: no padding, episode infos, time-limit bootstrapping, terminal
observations, seeding, staggering, reward scaling, memory; and ConfigSource's draws."""

import json

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from agents.config_source import ConfigSource  # noqa: E402
from agents.memory import MemorySpec  # noqa: E402
from agents.sb3.vec_env import BatchedVecEnv, ScaledReward  # noqa: E402
from transport_env.env import TransportEnv  # noqa: E402
from transport_env.errors import ConfigError  # noqa: E402
from transport_env.task import REWARD_TERMS  # noqa: E402
from transport_env.vector import episode_seed  # noqa: E402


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


def test_slots_are_real_robots_and_episode_infos_add_up():
    source = ConfigSource("random", n_range=(2, 4), duration_s=0.1)
    venv = BatchedVecEnv(source, n_copies=6, seed=4, stagger=False, nthread=1)
    assert venv.num_envs == int(venv.n_robots.sum())  # no padding
    assert venv.observation_space.shape == (7,) and venv.action_space.shape == (3,)
    obs = venv.reset()
    assert obs.shape == (venv.num_envs, 7) and obs.dtype == np.float32
    assert np.allclose(obs[:, 0] ** 2 + obs[:, 1] ** 2, 1.0, atol=1e-6)
    rng = np.random.default_rng(0)
    first = np.concatenate([[0], np.cumsum(venv.n_robots)[:-1]])
    returns = np.zeros(venv.n_copies)
    episodes = 0
    for _ in range(25):  # 10 control steps per episode: every copy ends twice
        obs, rewards, dones, infos = venv.step(rng.uniform(-1, 1, (venv.num_envs, 3)).astype(np.float32))
        assert all(venv.observation_space.contains(o) for o in obs)
        returns += rewards[first]
        for c, slot in enumerate(first):
            real = rewards[slot:slot + venv.n_robots[c]]
            assert (real == real[0]).all() and real[0] != 0  # the team reward, on every robot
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


def test_time_limit_end_is_marked_truncated_with_terminal_observation(scenario_file):
    source = ConfigSource(scenario_file(3), n_range=(2, 3), duration_s=0.05)  # 5 control steps
    venv = BatchedVecEnv(source, n_copies=1, seed=0, nthread=1)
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
    source = ConfigSource(scenario_file(3, payload_mass=0.6), n_range=(3, 3), duration_s=5.0)
    venv = BatchedVecEnv(source, n_copies=1, seed=0, nthread=1)
    venv.reset()
    # Let go of every grasp (``eq_active``, a state field of the batch's rows): the payload
    # falls, and the episode ends on the ground long before its 5 s.
    group = venv.venv.groups[0]
    ids = TransportEnv(venv.get_attr("config", [0])[0]).physics.grasp_eq.ravel()
    group._layouts[group._layout_of[0]].batch.bind("eq_active")[0, ids] = 0.0
    zero = np.zeros((venv.num_envs, 3), dtype=np.float32)
    steps = 0
    while steps < 200:
        _, _, dones, infos = venv.step(zero)
        steps += 1
        if dones.any():
            break
    assert dones.all() and steps < 200, steps
    assert infos[0]["termination_reason"] in ("payload_grounded", "payload_drop")
    for slot in range(3):
        assert infos[slot]["TimeLimit.truncated"] is False
        assert infos[slot]["terminal_observation"].shape == (7,)
    venv.close()


def test_copies_are_seeded_distinctly():
    venv = BatchedVecEnv(ConfigSource(n_range=(2, 8)), n_copies=8, seed=3, nthread=1)
    obs = venv.reset()
    first = np.concatenate([[0], np.cumsum(venv.n_robots)[:-1]])
    configs = venv.get_attr("config", indices=first.tolist())
    assert len({(c.n_robots, c.payload_shape, c.target_heading_deg) for c in configs}) == 8
    assert len({obs[s].tobytes() for s in first}) == 8
    seeds = {episode_seed(3 + k, j) for k in range(8) for j in range(50)}
    assert len(seeds) == 400  # no two copies or episodes share a seed
    venv.close()


def test_same_seed_gives_the_same_first_rollout_bit_for_bit():
    source = ConfigSource(n_range=(2, 5), duration_s=0.2)  # several episodes in 60 steps
    a = rollout(BatchedVecEnv(source, n_copies=3, seed=11, nthread=1), 60)
    b = rollout(BatchedVecEnv(source, n_copies=3, seed=11, nthread=1), 60)
    c = rollout(BatchedVecEnv(source, n_copies=3, seed=12, nthread=1), 60)
    for x, y in zip(a[:3], b[:3], strict=True):
        assert np.array_equal(x, y)
    episodes = [[i.get("episode", {}).get("r") for i in step] for step in a[3]]
    assert episodes == [[i.get("episode", {}).get("r") for i in step] for step in b[3]]
    assert any(r is not None for step in episodes for r in step)
    assert a[0].shape != c[0].shape or not np.array_equal(a[0], c[0])


def test_seed_then_reset_restarts_the_streams():
    source = ConfigSource(n_range=(2, 4), duration_s=0.1)
    venv = BatchedVecEnv(source, n_copies=2, seed=0, nthread=1)
    first = rollout(venv, 25)
    venv.seed(5)
    again = rollout(venv, 25)
    fresh = rollout(BatchedVecEnv(source, n_copies=2, seed=5, nthread=1), 25)
    assert np.array_equal(again[0], fresh[0]) and np.array_equal(again[1], fresh[1])
    assert not np.array_equal(first[0], again[0])


def test_first_episodes_are_staggered_across_copies(scenario_file):
    source = ConfigSource(scenario_file(2), n_range=(2, 2), duration_s=0.08)  # 8 steps
    venv = BatchedVecEnv(source, n_copies=4, seed=0, nthread=1)
    _, _, _, infos = rollout(venv, 16)
    ends = [[t + 1 for t, step in enumerate(infos) if "episode" in step[2 * k]] for k in range(4)]
    # Copy k's first episode lasts (k + 1) / 4 of 8 steps; then full episodes follow.
    assert ends == [[2, 10], [4, 12], [6, 14], [8, 16]]
    unstaggered = rollout(BatchedVecEnv(source, n_copies=4, seed=0, stagger=False, nthread=1), 8)[2]
    assert unstaggered[-1].all() and not unstaggered[:-1].any()


def test_scaled_reward_keeps_episode_returns_raw(scenario_file):
    source = ConfigSource(scenario_file(2), n_range=(2, 2), duration_s=0.03)
    raw = rollout(BatchedVecEnv(source, n_copies=1, nthread=1), 3)
    scaled = rollout(ScaledReward(BatchedVecEnv(source, n_copies=1, nthread=1), 0.01), 3)
    assert np.allclose(scaled[1], 0.01 * raw[1])
    assert scaled[3][2][0]["episode"]["r"] == raw[3][2][0]["episode"]["r"]


def test_a_scenario_outside_n_range_is_refused_at_construction(tmp_path):
    path = tmp_path / "n8.json"
    path.write_text(json.dumps({"n_robots": 8}))
    with pytest.raises(ConfigError, match="outside n_range"):
        BatchedVecEnv(ConfigSource(str(path), n_range=(2, 4)), n_copies=1, nthread=1)


def test_attributes_and_unsupported_calls():
    venv = BatchedVecEnv(ConfigSource(n_range=(2, 3), duration_s=0.2), n_copies=2, nthread=1)
    assert venv.get_attr("render_mode") == [None] * venv.num_envs
    assert venv.get_attr("n_robots") == np.repeat(venv.n_robots, venv.n_robots).tolist()
    assert venv.env_is_wrapped(object) == [False] * venv.num_envs
    with pytest.raises(AttributeError, match="set_attr is not supported"):
        venv.set_attr("render_mode", "rgb_array")
    with pytest.raises(AttributeError, match="env_method is not supported"):
        venv.env_method("render")
    venv.close()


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


def test_target_speed_range_draws_each_episode_s_speed_from_its_seed_alone():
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


def test_rolling_resistance_draws_a_share_of_episodes_from_their_seed_alone():
    plain = ConfigSource(n_range=(2, 8))
    rolling = ConfigSource(n_range=(2, 8), rolling_resistance=[0.25, 0.1])
    assert rolling.rolling_resistance == (0.25, 0.1)
    c_rr = []
    for seed in range(200):
        config = rolling(seed)
        value = config.robot.wheel_rolling_resistance
        assert config.replace(robot=plain(seed).robot) == plain(seed)  # the rest as before
        assert rolling(seed).robot.wheel_rolling_resistance == value  # reproducible
        c_rr.append(value)
    c_rr = np.array(c_rr)
    rolled = c_rr[c_rr > 0]
    assert 0.15 < rolled.size / c_rr.size < 0.35  # a quarter, give or take the draw
    assert rolled.max() <= 0.1 and rolled.min() < 0.03
    assert ConfigSource(n_range=(2, 8), rolling_resistance=(0.0, 0.1))(3) == plain(3)
    for bad, match in (((1.5, 0.1), r"rolling_resistance share must be in \[0.0, 1.0\]"),
                       ((0.2, 0.5), r"rolling_resistance max C_rr must be in \[0.0, 0.2\]"),
                       ((0.2,), r"must be \(share, max C_rr\)")):
        with pytest.raises(ConfigError, match=match):
            ConfigSource(rolling_resistance=bad)
