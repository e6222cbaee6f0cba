"""The centralised critic: its features (``agents.critic_features``) from the team's state,
the batched env that appends them, and a model whose actor never reads them."""

import math

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
pytestmark = pytest.mark.filterwarnings("ignore:rich is experimental")

import torch as th  # noqa: E402

from agents.config_source import ConfigSource  # noqa: E402
from agents.critic_features import CRITIC_FIELDS, INTERNAL_FORCE_SCALE_N, critic_features  # noqa: E402
from agents.memory import MemorySpec  # noqa: E402
from agents.sb3.policy import PPOPolicy, load_model  # noqa: E402
from agents.sb3.train import train  # noqa: E402
from agents.sb3.vec_env import BatchedVecEnv  # noqa: E402
from agents.train_config import TrainConfig  # noqa: E402
from transport_env.env import TransportEnv  # noqa: E402
from transport_env.observation import OBS_FIELDS, OBS_INDEX  # noqa: E402

COLUMN = {name: i for i, name in enumerate(CRITIC_FIELDS)}


def _team(heading: float = 0.0):
    """Two copies: one of 2 robots squeezing the payload along x (1 N each, opposite), one
    of 3 robots all pushing along x; moving at 0.18 m/s along the target (0.2 m/s)."""
    rot = np.array([[math.cos(heading), -math.sin(heading)], [math.sin(heading), math.cos(heading)]])
    positions = np.array([[-0.5, 0.0], [0.5, 0.0], [-0.3, 0.2], [-0.3, -0.2], [-0.4, 0.0]])
    forces_xy = np.array([[1.0, 0.0], [-1.0, 0.0], [0.1, 0.0], [0.1, 0.0], [0.1, 0.0]])
    forces = np.concatenate([forces_xy @ rot.T, np.full((5, 1), 1.2)], axis=1)
    return {
        "payload_com": np.zeros((5, 2)) + np.array([1.0, 2.0]) @ rot.T,
        "payload_velocity": np.tile(np.array([0.18, 0.0]) @ rot.T, (5, 1)),
        "payload_yaw_rate": np.zeros(5),
        "robot_positions": positions @ rot.T + np.array([1.0, 2.0]) @ rot.T,
        "grasp_forces": forces,
        "target_speed": np.full(5, 0.2),
        "target_heading": np.full(5, heading),
    }


def _obs(arms):
    obs = np.zeros((len(arms), len(OBS_FIELDS)), dtype=np.float32)
    obs[:, OBS_INDEX["arm_angle"]] = arms
    return obs


def test_features_on_a_hand_built_team():
    slot_copy = np.array([0, 0, 1, 1, 1])
    f = critic_features(_team(), _obs([0.1, -0.3, 0.2, 0.2, 0.5]), slot_copy)
    assert f.shape == (5, len(CRITIC_FIELDS)) and f.dtype == np.float32
    np.testing.assert_allclose(f[:, COLUMN["payload_along_error"]], -0.1, atol=1e-6)  # 10% slow
    np.testing.assert_allclose(f[:, COLUMN["payload_lateral_error"]], 0.0, atol=1e-6)
    # The squeeze: sum |F_xy| - |sum F_xy| = 2 N for the pair, 0 for the pushers.
    np.testing.assert_allclose(f[:, COLUMN["team_internal_force"]],
                               [2 / INTERNAL_FORCE_SCALE_N] * 2 + [0.0] * 3, atol=1e-6)
    np.testing.assert_allclose(f[:, COLUMN["team_size"]], [2 / 8] * 2 + [3 / 8] * 3)
    np.testing.assert_allclose(f[:, COLUMN["team_mean_arm"]], [-0.1] * 2 + [0.3] * 3, atol=1e-6)
    np.testing.assert_allclose(f[:, COLUMN["team_max_abs_arm"]], [0.3] * 2 + [0.5] * 3, atol=1e-6)
    np.testing.assert_allclose(f[:, COLUMN["own_force_along"]], [1.0, -1.0, 0.1, 0.1, 0.1], atol=1e-6)
    np.testing.assert_allclose(f[0, [COLUMN["own_offset_along"], COLUMN["own_offset_lateral"]]],
                               [-1.0, 0.0], atol=1e-6)  # 0.5 m behind the CoM, / 0.5 m


def test_features_do_not_depend_on_the_world_frame_or_the_numbering():
    slot_copy = np.array([0, 0, 1, 1, 1])
    obs = _obs([0.1, -0.3, 0.2, 0.2, 0.5])
    f = critic_features(_team(), obs, slot_copy)
    np.testing.assert_allclose(critic_features(_team(heading=2.1), obs, slot_copy), f, atol=1e-6)
    order = np.array([1, 0, 4, 2, 3])  # renumber the robots within each team
    permuted = {k: v[order] for k, v in _team().items()}
    np.testing.assert_allclose(critic_features(permuted, obs[order], slot_copy), f[order], atol=1e-6)
    broken = _team()
    broken["payload_velocity"][:] = np.nan  # a blown-up copy never feeds a NaN to the critic
    assert np.isfinite(critic_features(broken, obs, slot_copy)).all()


def test_the_batched_env_appends_the_critic_after_the_actor_s_input():
    source = ConfigSource("random", n_range=(3, 4), duration_s=0.05)
    plain = BatchedVecEnv(source, n_copies=3, seed=0, memory=MemorySpec(), stagger=False, nthread=1)
    team = BatchedVecEnv(source, n_copies=3, seed=0, memory=MemorySpec(), stagger=False, nthread=1,
                         critic=True)
    width = len(OBS_FIELDS) + 2
    assert team.observation_space.shape == (width + len(CRITIC_FIELDS),)
    a, b = plain.reset(), team.reset()
    np.testing.assert_array_equal(b[:, :width], a)
    rng = np.random.default_rng(0)
    ends = 0
    for _ in range(11):  # two episodes of 5 steps each, and one step into the third
        act = rng.uniform(-1, 1, (plain.num_envs, 3)).astype(np.float32)
        (a, _, da, ia), (b, _, db, ib) = plain.step(act), team.step(act)
        np.testing.assert_array_equal(b[:, :width], a)
        assert np.isfinite(b).all() and (da == db).all()
        for s in np.flatnonzero(db):
            ends += 1
            terminal = ib[s]["terminal_observation"]
            assert terminal.shape == (width + len(CRITIC_FIELDS),)
            np.testing.assert_array_equal(terminal[:width], ia[s]["terminal_observation"])
            # The end of the old episode (moving) and the start of the new one (at rest) differ.
            assert not np.array_equal(terminal[width:], b[s, width:])
    assert ends == 2 * team.num_envs


def test_a_team_critic_model_acts_from_the_robot_s_own_input(tmp_path, small_disk):
    cfg = TrainConfig(memory=True, critic="team", out_dir=str(tmp_path / "team"), progress_bar=False,
                      reference_policy=None).smoke()
    model = load_model(train(cfg).model_path)
    assert type(model.policy).__name__ == "TeamCriticPolicy"
    width = len(OBS_FIELDS) + 2
    x = th.zeros((5, width + len(CRITIC_FIELDS)))
    x[:, :width] = th.randn(5, width)
    y = x.clone()
    y[:, width:] = th.randn(5, len(CRITIC_FIELDS))
    # The actor never reads the critic's columns; the value network does.
    assert th.equal(model.policy.get_distribution(x).distribution.mean,
                    model.policy.get_distribution(y).distribution.mean)
    assert not th.equal(model.policy.predict_values(x), model.policy.predict_values(y))
    env = TransportEnv(**small_disk(5, duration_s=0.1))
    policy = PPOPolicy.for_env(env, str(tmp_path / "team" / "model.zip"))
    obs, _ = env.reset(seed=0)
    actions = policy.act(obs)
    assert all(a.shape == (3,) and np.all(np.abs(a) <= 1.0) for a in actions.values())
