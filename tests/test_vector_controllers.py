"""The analytic controllers over many robots at once equal the same controllers robot by robot."""

from __future__ import annotations

import numpy as np
import pytest

from baselines.adaptive import AdaptiveController, FixedGainController
from baselines.gains import GAIN_PRESETS
from baselines.naive import NaiveController
from transport_env.benchmark.scenarios import get_scenario
from transport_env.env import TransportEnv
from transport_env.vector import TransportVectorEnv

CONTROLLERS = {
    "adaptive": AdaptiveController.for_env,
    "adaptive-arm-aware": lambda env: AdaptiveController.for_env(env, roles="arm_aware"),
    "calibrated": lambda env: AdaptiveController.for_env(env, adapt_until_s=0.2),
    "fixed-gain": FixedGainController.for_env,
    "naive": NaiveController.for_env,
}


def scenario(seed: int):
    """robust's episodes, 0.4 s long, every other one with a target that turns at 0.2 s and
    sensor noise (the replanning detector and the noise streams are exercised)."""
    config = get_scenario("robust").config(seed).replace(duration_s=0.4)
    if seed % 2:
        legs = ({"start_s": 0.0, "target_speed": 0.2, "target_heading_deg": config.target_heading_deg},
                {"start_s": 0.2, "target_speed": 0.15, "target_heading_deg": config.target_heading_deg + 90})
        config = config.replace(schedule=legs, target_speed=0.2, obs_noise=1.0)
    return config


@pytest.mark.parametrize("name", sorted(CONTROLLERS))
def test_one_call_over_every_slot_equals_one_controller_per_team(name):
    """On the vector env, one controller acting on all K.N slots in one call (``act_rows``,
    with ``forget`` at each autoreset) gives, to 1e-12, the actions of one controller per
    copy acting through the ``Policy`` API on that copy's serial twin."""
    venv = TransportVectorEnv(scenario, copies={3: 2, 6: 2}, seed=5, nthread=1)
    obs, _ = venv.reset()
    probe = TransportEnv(venv.groups[0].configs[0])
    batched = CONTROLLERS[name](probe)
    twins, policies, twin_obs = [], [], []
    for g in venv.groups:
        for k in range(g.num_envs):
            env = TransportEnv(g.configs[k])
            twin_obs.append(env.reset(seed=int(g.seeds[k]))[0])
            twins.append(env)
            policies.append(CONTROLLERS[name](env))
    starts = np.concatenate([[0], np.cumsum([env.config.n_robots for env in twins])])
    worst, ends = 0.0, 0
    for _ in range(60):
        actions = batched.act_rows(obs).astype(np.float32)
        for c, env in enumerate(twins):
            sl = slice(starts[c], starts[c + 1])
            per_team = policies[c].act(twin_obs[c])
            expected = np.stack([per_team[a] for a in env.possible_agents])
            worst = max(worst, float(np.abs(expected - actions[sl]).max()))
            twin_obs[c], _, term, trunc, _ = env.step(per_team)
            if term[env.possible_agents[0]] or trunc[env.possible_agents[0]]:
                ends += 1
                twins[c] = None
        obs, _, terminated, truncated, _ = venv.step(actions)
        done = terminated | truncated
        batched.forget(np.flatnonzero(done))
        for c in range(len(twins)):
            if twins[c] is None:  # the copy autoreset: its next episode, a fresh controller
                group, k = _group_of(venv, c)
                env = twins[c] = TransportEnv(group.configs[k])
                twin_obs[c], _ = env.reset(seed=int(group.seeds[k]))
                policies[c] = CONTROLLERS[name](env)
    assert worst <= 1e-12
    assert ends >= len(twins)


def _group_of(venv, c):
    for g in venv.groups:
        if c < g.num_envs:
            return g, c
        c -= g.num_envs
    raise IndexError(c)


@pytest.mark.parametrize("name", sorted(CONTROLLERS))
def test_many_robots_in_one_call_equal_each_robot_alone(name):
    """Robot i's action from one ``act`` over 8 robots equals its action from a
    controller that sees robot i only: rows do not mix, whatever their number."""
    rng = np.random.default_rng(2)
    env = TransportEnv(get_scenario("paper").config(0))
    together = CONTROLLERS[name](env)
    alone = [CONTROLLERS[name](env) for _ in range(8)]
    for _ in range(40):
        obs = {f"robot_{i}": o for i, o in enumerate(_observations(rng, 8))}
        joint = together.act(obs)
        for i, ctrl in enumerate(alone):
            single = ctrl.act({f"robot_{i}": obs[f"robot_{i}"]})[f"robot_{i}"]
            np.testing.assert_allclose(single, joint[f"robot_{i}"], rtol=0, atol=1e-12)


def _observations(rng, n):
    theta = rng.uniform(-np.pi, np.pi, n)
    obs = np.stack([np.cos(theta), np.sin(theta), rng.normal(0, 0.3, n), rng.normal(0.1, 0.05, n),
                    rng.uniform(-1.2, 1.2, n), rng.normal(0, 0.3, n), np.full(n, 0.2)], axis=1)
    return obs.astype(np.float32)


@pytest.mark.parametrize("name", sorted(CONTROLLERS))
def test_a_forgotten_row_starts_as_a_fresh_controller(name):
    """``forget`` (a copy's autoreset in the vector env) leaves no trace of the previous
    episode: its last observations (spinning at 10 rad/s) must not reach the replanning
    detector of the next one, whose heading sits 0.15 rad off for a few steps."""
    env = TransportEnv(get_scenario("paper").config(0))
    reused, fresh = CONTROLLERS[name](env), CONTROLLERS[name](env)
    rng = np.random.default_rng(3)
    spinning = _observations(rng, 8)
    spinning[:, 2] = 10.0  # yaw rate
    for _ in range(5):
        reused.act_rows(spinning)
    reused.forget(np.arange(8))
    start = _observations(rng, 8)
    for k in range(8):
        obs = start.copy()
        if 1 <= k <= 4:
            theta = np.arctan2(obs[:, 1], obs[:, 0]) - 0.15
            obs[:, 0], obs[:, 1] = np.cos(theta), np.sin(theta)
        np.testing.assert_array_equal(reused.act_rows(obs), fresh.act_rows(obs))


def test_fixed_gain_takes_no_preset():
    """fixed-gain:paper would build an adapting controller under fixed-gain's name."""
    from transport_env.benchmark.registry import load_policy
    from transport_env.env import TransportEnv
    from transport_env.errors import ConfigError

    env = TransportEnv(n_robots=2)
    assert not load_policy("fixed-gain")(env).adaptation_gain.any()  # it does not adapt
    with pytest.raises(ConfigError, match="fixed-gain takes no preset"):
        load_policy("fixed-gain:paper")(env)
    with pytest.raises(ConfigError, match="fixed-gain does not adapt"):  # nor by a keyword
        FixedGainController.for_env(env, adaptation_gain=1.0)
    assert not FixedGainController.for_env(env, GAIN_PRESETS["fixed"]).adaptation_gain.any()
