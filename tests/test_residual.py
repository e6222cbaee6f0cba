"""The residual policy on the adaptive law (``agents.residual``): the same law and the same
correction in training (``BatchedVecEnv``) and in evaluation (``ResidualPolicy``)."""

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
pytestmark = pytest.mark.filterwarnings("ignore:rich is experimental")

import torch as th  # noqa: E402
from stable_baselines3 import PPO  # noqa: E402

from agents.config_source import ConfigSource  # noqa: E402
from agents.memory import MemorySpec  # noqa: E402
from agents.residual import RESIDUAL_FIELDS, ResidualSpec  # noqa: E402
from agents.sb3.policy import PPOPolicy, load_model  # noqa: E402
from agents.sb3.residual_policy import ResidualPolicy  # noqa: E402
from agents.sb3.train import train  # noqa: E402
from agents.sb3.vec_env import BatchedVecEnv  # noqa: E402
from agents.train_config import TrainConfig  # noqa: E402
from baselines.adaptive import AdaptiveController  # noqa: E402
from transport_env.benchmark.evaluation import run_episode  # noqa: E402
from transport_env.benchmark.registry import load_policy  # noqa: E402
from transport_env.benchmark.scenarios import get_scenario  # noqa: E402
from transport_env.env import TransportEnv  # noqa: E402
from transport_env.errors import ConfigError  # noqa: E402
from transport_env.observation import OBS_FIELDS  # noqa: E402
from transport_env.vector import TransportVectorEnv  # noqa: E402


@pytest.fixture(scope="module")
def residual_model(tmp_path_factory):
    out = tmp_path_factory.mktemp("residual")
    cfg = TrainConfig(memory=True, critic="team", residual_alpha=0.3, internal_force_weight=0.5,
                      out_dir=str(out), progress_bar=False, reference_policy=None).smoke()
    return train(cfg).model_path


def test_with_no_correction_the_batch_runs_the_adaptive_law():
    """Zero corrections: the residual env's trajectory is the law's, one controller over
    every slot with a fresh start at each autoreset; the law's actions are in the input."""
    source = ConfigSource("random", n_range=(3, 4), duration_s=0.05)
    venv = BatchedVecEnv(source, n_copies=3, seed=2, stagger=False, nthread=1, memory=MemorySpec(),
                         residual=ResidualSpec(0.3))
    plain = TransportVectorEnv(source, copies=venv.venv.copies, seed=2, nthread=1)
    obs = venv.reset()
    raw, _ = plain.reset()
    law = AdaptiveController(venv.venv.groups[0].configs[0].robot, 0.01)
    width = len(OBS_FIELDS) + 2
    assert obs.shape == (venv.num_envs, width + len(RESIDUAL_FIELDS))
    ends = 0
    for _ in range(12):
        expected = law.act_rows(raw)
        np.testing.assert_array_equal(obs[:, width:], expected.astype(np.float32))
        np.testing.assert_array_equal(obs[:, : len(OBS_FIELDS)], raw)
        obs, _, done, infos = venv.step(np.zeros((venv.num_envs, 3), dtype=np.float32))
        raw, _, term, trunc, _ = plain.step(expected.astype(np.float32))
        law.forget(np.flatnonzero(term | trunc))
        ends += int(done.sum())
        for s in np.flatnonzero(done):
            assert infos[s]["terminal_observation"].shape == (width + len(RESIDUAL_FIELDS),)
    assert ends >= 2 * venv.num_envs


def test_the_policy_adds_the_bounded_correction_to_its_own_law(residual_model):
    env = TransportEnv(get_scenario("paper").config(0).replace(duration_s=0.5))
    policy = ResidualPolicy.for_env(env, str(residual_model))
    law = AdaptiveController.for_env(env)
    learned = PPOPolicy(load_model(residual_model))
    obs, _ = env.reset(seed=0)
    for _ in range(20):
        a_law = law.act(obs)
        stack = np.stack([a_law[a] for a in obs])
        correction = learned.act(obs, extra=stack)
        actions = policy.act(obs)
        for i, a in enumerate(obs):
            want = np.clip(stack[i] + 0.3 * np.clip(correction[a], -1, 1), -1, 1)
            np.testing.assert_allclose(actions[a], want, atol=1e-6)
            assert np.all(np.abs(actions[a] - a_law[a]) <= 0.3 + 1e-6)
        obs, *_ = env.step(actions)


def test_a_residual_without_a_correction_is_the_adaptive_controller(residual_model):
    model = PPO.load(residual_model, device="cpu")  # not load_model's cached copy: edited below
    with th.no_grad():  # a policy whose correction is zero everywhere
        model.policy.action_net.weight.zero_()
        model.policy.action_net.bias.zero_()
    config = get_scenario("paper").config(1).replace(duration_s=3.0)
    residual = run_episode(lambda env: ResidualPolicy(model, env), config, 1)
    adaptive = run_episode(load_policy("adaptive"), config, 1)
    np.testing.assert_array_equal(residual.trajectory.payload_velocity, adaptive.trajectory.payload_velocity)


def test_specs_and_loading_are_checked(residual_model):
    for bad in (0.0, -0.1, 2.5, float("nan")):
        with pytest.raises(ConfigError, match="residual.alpha must be (in|finite)"):
            ResidualSpec(bad)
    with pytest.raises(ConfigError, match="residual.alpha must be in"):
        TrainConfig(residual_alpha=0.0)
    env = TransportEnv(get_scenario("paper").config(0))
    with pytest.raises(ConfigError, match="is a residual model .* residual:PATH"):
        PPOPolicy.for_env(env, str(residual_model))
    make = load_policy(f"residual:{residual_model}")
    assert isinstance(make(env), ResidualPolicy)


def test_the_shipped_residual_loads_by_name_and_runs_at_an_unseen_n():
    from agents.sb3.residual_policy import DEFAULT_RESIDUAL_MODEL
    from transport_env.config import TransportConfig

    assert DEFAULT_RESIDUAL_MODEL.is_file()
    config = TransportConfig(n_robots=20, payload_mass=4.0, layout="random", duration_s=1.0)
    result = run_episode(load_policy("residual"), config, seed=0)
    assert result.trajectory.termination_reason is None
    law = run_episode(load_policy("adaptive"), config, seed=0)
    # Every action within alpha of the law's on the same trajectory start (the first step).
    assert np.all(np.abs(result.trajectory.actions[0] - law.trajectory.actions[0]) <= 0.3 + 1e-6)
