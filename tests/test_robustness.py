"""Random actions never crash, produce NaN or end ``unstable``; a blow-up (forced here by
hand) ends the episode by name. tests/test_reliability.py covers N = 2, 8, 32 and every shape."""

import numpy as np

import transport_env
from transport_env.task import TERMINATION_CODES, TERMINATION_REASONS, UNSTABLE


def test_random_actions_10000_steps_at_n8():
    env = transport_env.parallel_env(n_robots=8, duration_s=20.0)
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    reasons = []
    for _ in range(10_000):
        actions = {a: rng.uniform(-1.5, 1.5, 3) for a in env.agents}  # out of range: clipped
        obs, rew, term, trunc, info = env.step(actions)
        for a in obs:
            assert np.isfinite(obs[a]).all()
            assert env.observation_space(a).contains(obs[a])
            assert np.isfinite(rew[a])
        if not env.agents:
            reason = env.termination_reason
            assert all(i["termination_code"] == TERMINATION_CODES[reason] for i in info.values())
            if any(term.values()):
                assert reason in TERMINATION_REASONS
            else:
                assert reason is None and all(trunc.values())
            reasons.append(reason)
            obs, _ = env.reset()
    assert np.isfinite(env.state()).all()
    assert len(reasons) >= 4  # 10 000 steps span several 20 s episodes
    assert UNSTABLE not in reasons, reasons  # a blow-up under in-limit actions is a defect


def test_tip_over_ends_the_episode_with_its_name():
    env = transport_env.parallel_env(n_robots=3, payload_mass=0.6, layout="even")
    env.reset(seed=0)
    phys = env.physics
    qadr = phys.root_qpos[1]
    # Let go of robot 1 (a teleported arm tip would jerk the stiff grasp), lift it clear of
    # the floor (the stiff contacts would fling it out) and lay it on its side (90 deg
    # roll); the next step sees it.
    env.data.eq_active[env.physics.grasp_eq[1]] = 0
    env.data.qpos[qadr + 2 : qadr + 7] = [0.1, np.cos(np.pi / 4), np.sin(np.pi / 4), 0, 0]
    _, _, term, _, info = env.step({a: np.zeros(3) for a in env.agents})
    assert all(term.values())
    assert env.termination_reason == "tip_over"
    assert info["robot_0"]["termination_code"] == TERMINATION_CODES["tip_over"]


def test_blow_up_ends_the_episode_as_unstable_without_nan(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # MuJoCo writes MUJOCO_LOG.TXT into the working directory
    env = transport_env.parallel_env(n_robots=3, payload_mass=0.6, layout="even")
    obs0, _ = env.reset(seed=0)
    env.data.qvel[:] = np.nan  # what a diverged integrator leaves behind
    obs, rew, term, trunc, info = env.step({a: np.zeros(3) for a in env.agents})
    assert all(term.values())
    assert env.termination_reason == UNSTABLE
    assert info["robot_1"]["termination_code"] == TERMINATION_CODES[UNSTABLE]
    for a in obs:
        assert np.isfinite(obs[a]).all()
        assert np.isfinite(rew[a])
    env.reset(seed=1)  # and the env is usable again
    assert env.physics.is_finite()


def test_huge_velocity_is_unstable(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    env = transport_env.parallel_env(n_robots=3, payload_mass=0.6, layout="even")
    env.reset(seed=0)
    env.data.qvel[env.physics.payload_dof] = 1e6
    _, _, term, _, info = env.step({a: np.zeros(3) for a in env.agents})
    assert env.termination_reason == UNSTABLE
