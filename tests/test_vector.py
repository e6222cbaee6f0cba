"""The vector env (``transport_env.vector``) against the serial env, copy by copy."""

from __future__ import annotations

import dataclasses
import gc
import sys

import mujoco
import numpy as np
import pytest

from transport_env import task
from transport_env.benchmark.scenarios import get_scenario, paper_config
from transport_env.config import TransportConfig
from transport_env.env import TransportEnv
from transport_env.errors import ActionError, ConfigError
from transport_env.robot import RobotSpec
from transport_env.vector import (
    _BADQACC,
    TEAM_STATE_FIELDS,
    TransportBatch,
    TransportVectorEnv,
    assign_copies,
    config_source,
    episode_seed,
)

TOLERANCE = 1e-12


KINDS = 6


def eventful(seed: int):
    """robust's episodes, cut to 0.3 s and given events: limp motors, a mass change, a
    schedule of legs, sensor noise, rolling resistance with a mass change, and the
    grasp-force reward term, by seed."""
    config = get_scenario("robust").config(seed).replace(duration_s=0.3)
    kind = seed % KINDS
    if kind == 0:
        return config.replace(motor_failures=({"robot": 1, "time_s": 0.05},))
    if kind == 1:
        return config.replace(mass_change={"time_s": 0.1, "factor": 0.5})
    if kind == 2:
        legs = ({"start_s": 0.0, "target_speed": config.target_speed,
                 "target_heading_deg": config.target_heading_deg},
                {"start_s": 0.12, "target_speed": 0.1, "target_heading_deg": config.target_heading_deg + 60})
        return config.replace(schedule=legs)
    if kind == 3:
        return config.replace(obs_noise=1.0)
    if kind == 4:
        return config.replace(robot=dataclasses.replace(config.robot, wheel_rolling_resistance=0.1),
                              mass_change={"time_s": 0.1, "factor": 0.5})
    return config.replace(reward=dataclasses.replace(config.reward, grasp_force=0.5),
                          mass_change={"time_s": 0.1, "factor": 0.5})


def serial_twin(group: TransportBatch, k: int) -> TransportEnv:
    env = TransportEnv(group.configs[k])
    env.reset(seed=int(group.seeds[k]))
    return env


def _same_team_state(team: dict, rows: slice, env: TransportEnv) -> float:
    """Largest difference between the slots ``rows`` of a vector env's ``team_state`` and
    the serial twin's ``global_state()``."""
    gs = env.global_state()
    serial = {"payload_com": gs.payload_position[:2], "payload_velocity": gs.payload_velocity,
              "payload_yaw_rate": gs.payload_yaw_rate, "robot_positions": gs.robot_positions,
              "grasp_forces": gs.grasp_forces, "target_speed": env.target_speed,
              "target_heading": env.target_heading}
    assert set(serial) == set(TEAM_STATE_FIELDS)
    return max(float(np.abs(team[name][rows] - value).max()) for name, value in serial.items())


def test_vector_matches_serial_for_mixed_n_with_events():
    venv = TransportVectorEnv(eventful, copies={2: 2, 3: 2, 5: 3}, seed=3, nthread=2)
    venv.track_team_state = True
    obs, _ = venv.reset()
    twins = [[serial_twin(g, k) for k in range(g.num_envs)] for g in venv.groups]
    rng = np.random.default_rng(0)
    worst_obs = worst_reward = 0.0
    ends = 0
    layouts = set()
    kinds = set()
    squeeze = rolled = 0.0
    worst_team = max(_same_team_state(venv.team_state(), slice(a, a + g.n), env)
                     for g, envs, a0 in zip(venv.groups, twins, venv._bounds, strict=False)
                     for env, a in zip(envs, range(a0, a0 + g.n * g.num_envs, g.n), strict=True))
    for _ in range(75):  # 0.75 s: each copy ends and autoresets twice
        actions = rng.uniform(-1.2, 1.2, (venv.num_envs, 3)).astype(np.float32)
        obs, reward, terminated, truncated, info = venv.step(actions)
        team = venv.team_state()
        slot = 0
        squeeze = max(squeeze, np.abs(info["reward_terms"]["grasp_force"]).max())
        for g, envs in zip(venv.groups, twins, strict=True):
            layouts.update(g._layouts)
            rolled = max(rolled, max(np.abs(lay.fields["xfrc_applied"]).max() for lay in g._layouts.values()))
            kinds.update(int(seed) % KINDS for seed in g.seeds)
            for k, env in enumerate(envs):
                rows = slice(slot, slot + g.n)
                s_obs, s_rew, s_term, s_trunc, s_info = env.step(dict(zip(env.possible_agents, actions[rows],
                                                                          strict=True)))
                first = env.possible_agents[0]
                ended = s_term[first] or s_trunc[first]
                seen = info["final_obs"][rows] if ended else obs[rows]
                worst_obs = max(worst_obs, np.abs(np.stack(list(s_obs.values())) - seen).max())
                worst_reward = max(worst_reward, np.abs(reward[rows] - s_rew[first]).max())
                for name in task.REWARD_TERMS:
                    serial_term = task.info_reward_terms(s_info[first])[name]
                    assert abs(info["reward_terms"][name][slot] - serial_term) <= TOLERANCE
                assert (terminated[rows] == s_term[first]).all() and (truncated[rows] == s_trunc[first]).all()
                worst_team = max(worst_team, _same_team_state(info["final_team_state"] if ended else team,
                                                              rows, env))
                if ended:
                    ends += 1
                    envs[k] = serial_twin(g, k)
                    worst_team = max(worst_team, _same_team_state(team, rows, envs[k]))
                else:
                    # The trajectory itself: bit for bit.
                    assert np.array_equal(g.qpos[k], env.data.qpos)
                    assert np.array_equal(g.qvel[k], env.data.qvel)
                slot += g.n
    assert worst_obs <= TOLERANCE and worst_reward <= TOLERANCE
    assert worst_team <= TOLERANCE  # the centralised critic's inputs: the serial env's state
    assert ends >= 2 * venv.n_copies
    assert kinds == set(range(KINDS))  # every kind of event was run
    assert squeeze > 0.0 and rolled > 0.0  # the grasp-force term and rolling moments were live
    assert len(layouts) >= 2  # payloads of one N with different MjData layouts were mixed


def test_autoreset_gives_the_next_episodes_first_observation():
    group = TransportBatch(paper_config().replace(duration_s=0.05), 8, 2, seed=1, nthread=1)
    group.reset()
    zero = np.zeros((2, 8, 3))
    for _ in range(4):
        group.step(zero)
    obs, _, terminated, truncated, info = group.step(zero)
    assert truncated.all() and not terminated.any() and info["_final_obs"].all()
    for k in range(2):
        env = TransportEnv(group.configs[k])
        first, _ = env.reset(seed=int(group.seeds[k]))
        assert np.array_equal(np.stack(list(first.values())), obs[k])
        assert not np.array_equal(info["final_obs"][k], obs[k])


def test_copies_follow_the_suites_n_distribution_without_padding():
    copies = assign_copies(config_source("random-medium"), 16)
    assert set(copies) == {5, 6, 7, 8} and sum(copies.values()) == 16
    assert all(c == 4 for c in copies.values())  # N uniform in 5-8
    venv = TransportVectorEnv("random-medium", num_envs=8, nthread=1)
    obs, _ = venv.reset(seed=0)
    assert venv.num_envs == sum(n * c for n, c in venv.copies.items()) == obs.shape[0]
    assert np.allclose(obs[:, 0] ** 2 + obs[:, 1] ** 2, 1.0, atol=1e-6)  # every slot a real robot
    for g in venv.groups:
        assert all(c.n_robots == g.n for c in g.configs)


def test_bad_actions_and_unsupported_configs_are_refused():
    group = TransportBatch("paper", 8, 2, nthread=1)
    group.reset(seed=0)
    with pytest.raises(ActionError, match="shape"):
        group.step(np.zeros((2, 7, 3)))
    bad = np.zeros((2, 8, 3))
    bad[1, 3, 2] = np.nan
    with pytest.raises(ActionError, match="copy 1 robot 3"):
        group.step(bad)
    # What is not an array of numbers is refused by name, as the serial env does.
    for not_numbers in ([[[0.0] * 3] * 8, [[0.0] * 2] * 8], np.full((2, 8, 3), "a")):
        with pytest.raises(ActionError, match="actions must be an array of numbers"):
            group.step(not_numbers)
    # Huge finite actions overflow the sum the finiteness check starts from; they are
    # clipped to +-1, as the serial env does, and both copies step on.
    group.step(np.full((2, 8, 3), 1e308))
    assert list(group.steps) == [1, 1]
    # Refused as the batch is built, not at its first reset.
    with pytest.raises(ConfigError, match=r"n_robots=3: paper draws no episode .* n_robots in \[8\]"):
        TransportBatch("paper", 3, 2, nthread=1)


def test_mass_change_runs_on_the_batch_as_in_the_serial_env():
    """Every copy rolls (one batch call per substep for all rows), through the mass change."""
    def scenario(seed):
        return get_scenario("mass-change").config(seed).replace(duration_s=0.4,
                                                                 mass_change={"time_s": 0.2, "factor": 2.0})

    batch = TransportBatch(scenario, n_robots=8, num_envs=3, nthread=2)
    batch.reset(seed=5)
    twins = [serial_twin(batch, k) for k in range(3)]
    rng = np.random.default_rng(2)
    for step in range(40):
        actions = rng.uniform(-1, 1, (3, 8, 3))
        _, reward, _, truncated, _ = batch.step(actions)
        for k, env in enumerate(twins):
            _, s_rew, _, s_trunc, _ = env.step(dict(zip(env.possible_agents, actions[k], strict=True)))
            assert abs(reward[k] - s_rew[env.possible_agents[0]]) <= TOLERANCE
            assert truncated[k] == s_trunc[env.possible_agents[0]] == (step == 39)
            if step < 39:
                assert np.array_equal(batch.qpos[k], env.data.qpos)
                assert np.array_equal(batch.grasp_forces[k], env.physics.grasp_forces())
    assert all(c.robot.wheel_rolling_resistance == 0.1 for c in batch.configs)
    venv = TransportVectorEnv("mass-change", num_envs=2, nthread=1)  # the suite itself, by name
    venv.reset(seed=0)
    _, reward, _, _, _ = venv.step(np.zeros((venv.num_envs, 3)))
    assert venv.num_envs == 16 and np.isfinite(reward).all()


def test_free_robots_without_a_payload_run_on_the_batch():
    """``grasp_enabled=False`` (kinematics studies): robots alone, rewarded as the serial
    env rewards them (no payload motion); mixing it with grasping copies of one N is refused."""
    config = TransportConfig(n_robots=3, grasp_enabled=False, duration_s=0.2)
    batch = TransportBatch(config, n_robots=3, num_envs=2, nthread=1)
    batch.reset(seed=0)
    twins = [serial_twin(batch, k) for k in range(2)]
    rng = np.random.default_rng(3)
    for _ in range(15):
        actions = rng.uniform(-1, 1, (2, 3, 3))
        obs, reward, _, _, _ = batch.step(actions)
        for k, env in enumerate(twins):
            s_obs, s_rew, _, _, _ = env.step(dict(zip(env.possible_agents, actions[k], strict=True)))
            assert np.array_equal(batch.qpos[k], env.data.qpos)
            assert np.abs(np.stack(list(s_obs.values())) - obs[k]).max() <= TOLERANCE
            assert abs(reward[k] - s_rew[env.possible_agents[0]]) <= TOLERANCE
    assert not batch.grasp_forces.any()

    def mixed(seed):
        return config.replace(grasp_enabled=bool(seed % 2), payload_mass=0.5)

    with pytest.raises(ConfigError, match="must have one grasp_enabled"):
        TransportBatch(mixed, n_robots=3, num_envs=4, nthread=1).reset(seed=0)


@pytest.mark.parametrize("pool", [False, True])
def test_a_refused_step_leaves_every_group_as_it_was(pool):
    """The bad action is in the last group; no group may have stepped, and the message
    names the copy by its index among all copies."""
    venv = TransportVectorEnv(lambda s: TransportConfig(n_robots=2 + s % 2, duration_s=0.3),
                              copies={2: 1, 3: 1}, nthread=2, pool=pool)
    venv.reset()
    bad = np.zeros((venv.num_envs, 3))
    bad[-1, 0] = np.nan
    with pytest.raises(ActionError, match="copy 1 robot 2"):
        venv.step(bad)
    assert [int(g.steps[0]) for g in venv.groups] == [0, 0]
    assert all(float(g.get_data(0).time) == 0.0 for g in venv.groups)
    venv.step(np.zeros((venv.num_envs, 3)))  # and it steps on from there
    assert [int(g.steps[0]) for g in venv.groups] == [1, 1]


def test_bad_arguments_are_refused_by_name():
    with pytest.raises(RuntimeError, match="reset"):
        TransportVectorEnv("paper", num_envs=1, nthread=1).step(np.zeros((8, 3)))
    for kwargs, field in [({"nthread": 0}, "nthread"), ({"num_envs": 2.5}, "num_envs"),
                          ({"copies": {8: 1.5}}, r"copies\[8\]"), ({"copies": {8: 0}}, "copies")]:
        with pytest.raises(ConfigError, match=field):
            TransportVectorEnv("paper", **kwargs)
    assert TransportVectorEnv("paper", copies={8: 2, 3: 0}, nthread=1).copies == {8: 2}
    with pytest.raises(ConfigError, match="seed must be an integer >= 0"):
        TransportVectorEnv("paper", num_envs=1, nthread=1).reset(seed=-1)
    # Any seed >= 0, as the serial env; copy k's stream starts at seed + k, past int64.
    huge = TransportVectorEnv("paper", num_envs=2, nthread=1)
    huge.reset(seed=2**63 - 1)
    assert list(huge.groups[0].seeds) == [episode_seed(2**63 - 1, 0), episode_seed(2**63, 0)]
    with pytest.raises(ConfigError, match="seed must be an integer >= 0"):
        TransportEnv(n_robots=2).reset(seed=-1)
    with pytest.raises(ConfigError, match="seed must be an integer >= 0"):
        get_scenario("random-small").config(-1)


def test_a_refused_construction_closes_quietly(monkeypatch):
    """gymnasium < 1.3 (the RLlib venv's 1.2.2) closes a VectorEnv as it is collected, also
    one whose ``__init__`` refused its arguments: that close must not raise (it printed
    "Exception ignored ... no attribute '_pool'")."""
    unraisable = []
    monkeypatch.setattr(sys, "unraisablehook", unraisable.append)
    with pytest.raises(ConfigError):
        TransportVectorEnv("paper", nthread=0)
    gc.collect()
    TransportVectorEnv.__new__(TransportVectorEnv).close()  # as that __del__ does, on any gymnasium
    assert unraisable == []


def _release_all_but(env: TransportEnv, keep: int) -> np.ndarray:
    """The grasp equalities of every robot but ``keep``, switched off in ``env``'s data."""
    phys = env.physics
    ids = phys.grasp_eq[[i for i in range(phys.n) if i != keep]].ravel()
    env.data.eq_active[ids] = 0
    return ids


@pytest.mark.parametrize("end", [True, False])
def test_vector_matches_serial_when_grasps_are_released_and_the_payload_is_grounded(end):
    """Copy 0 keeps only its -x-most grasp, copy 1 only its +x-most, copy 2 all of them
    (``eq_active``, a state field of the batch's rows, set in both envs): the released
    copies end ``payload_grounded`` at the same step in both envs (or, with
    ``end_on_payload_grounded=False``, neither ends), with the same rewards, codes and
    trajectory, and the held copy never touches."""
    config = TransportConfig(n_robots=4, layout="random", payload_mass=0.8, duration_s=2.0,
                             end_on_payload_grounded=end)
    group = TransportBatch(config, 4, 3, seed=5, nthread=1)
    group.reset()
    twins = [serial_twin(group, k) for k in range(3)]
    for k, env in enumerate(twins[:2]):
        x = env.layout.grasp_points[:, 0]
        ids = _release_all_but(env, int(np.argmin(x) if k == 0 else np.argmax(x)))
        lay = group._layouts[group._layout_of[k]]
        lay.batch.bind("eq_active")[k, ids] = 0.0
    grounded_code = task.TERMINATION_CODES[task.PAYLOAD_GROUNDED]
    rng = np.random.default_rng(1)
    ended_at = [None] * 3
    contact_steps = [0] * 3
    for step in range(1, 151):
        actions = rng.uniform(-0.3, 0.3, (3, 4, 3))
        _, reward, terminated, truncated, info = group.step(actions)
        for k, env in enumerate(twins):
            if ended_at[k] is not None:
                continue
            first = env.possible_agents[0]
            step_actions = dict(zip(env.possible_agents, actions[k], strict=True))
            _, s_rew, s_term, s_trunc, s_info = env.step(step_actions)
            assert info["termination_code"][k] == s_info[first]["termination_code"]
            assert terminated[k] == s_term[first] and truncated[k] == s_trunc[first]
            assert abs(reward[k] - s_rew[first]) <= TOLERANCE
            contact_steps[k] += env.physics.payload_floor_contact()
            if s_term[first] or s_trunc[first]:
                ended_at[k] = step
            else:
                assert np.array_equal(group.qpos[k], env.data.qpos)
    if end:
        for k in (0, 1):
            assert ended_at[k] is not None and twins[k].termination_reason == task.PAYLOAD_GROUNDED, ended_at
        assert contact_steps[0] == contact_steps[1] == 1  # it ended at the first contact
    else:
        assert ended_at[:2] == [None, None] and min(contact_steps[:2]) > 50, contact_steps
    assert ended_at[2] is None and contact_steps[2] == 0
    assert grounded_code not in info["termination_code"][2:]
    print(f"end={end}: ended at steps {ended_at}, steps in contact {contact_steps}")


def test_copies_of_different_grasp_heights_drop_from_their_own():
    """Copies of one N whose robots grasp at 0.14 m and at 0.08 m, every grasp released:
    each payload falls, and each copy ends ``payload_drop`` at its serial twin's step,
    its drop measured from its own start height."""
    heights = (0.14, 0.08)

    def scenario(seed):
        return TransportConfig(n_robots=4, duration_s=2.0, end_on_payload_grounded=False,
                               robot=RobotSpec(grasp_height=heights[seed % 2]))

    base = next(b for b in range(100) if episode_seed(b, 0) % 2 == 0 and episode_seed(b + 1, 0) % 2 == 1)
    group = TransportBatch(scenario, 4, 2, seed=base, nthread=1)
    group.reset()
    assert [c.robot.grasp_height for c in group.configs] == list(heights)
    twins = [serial_twin(group, k) for k in range(2)]
    for k, env in enumerate(twins):
        ids = env.physics.grasp_eq.ravel()
        env.data.eq_active[ids] = 0
        group._layouts[group._layout_of[k]].batch.bind("eq_active")[k, ids] = 0.0
    drop_code = task.TERMINATION_CODES[task.PAYLOAD_DROP]
    ended_at = [None, None]
    for step in range(1, 101):
        _, reward, terminated, _, info = group.step(np.zeros((2, 4, 3)))
        for k, env in enumerate(twins):
            if ended_at[k] is not None:
                continue
            first = env.possible_agents[0]
            _, s_rew, s_term, _, s_info = env.step({a: np.zeros(3) for a in env.possible_agents})
            assert info["termination_code"][k] == s_info[first]["termination_code"], (step, k)
            assert abs(reward[k] - s_rew[first]) <= TOLERANCE
            if s_term[first]:
                assert terminated[k] and info["termination_code"][k] == drop_code
                ended_at[k] = step
        if None not in ended_at:
            break
    assert None not in ended_at, ended_at  # both payloads fell the drop limit
    print(f"ended payload_drop at steps {ended_at}")


def test_a_blow_up_leaves_no_warning_behind_for_the_next_episode():
    """A bad-acceleration blow-up (qfrc_applied 1e20) ends the copy ``unstable`` in both
    envs; after the autoreset the batch row counts MuJoCo's warning from 0, as the serial
    env's reset does, so each later blow-up counts too."""
    config = TransportConfig(n_robots=2, duration_s=0.5)
    group = TransportBatch(config, 2, 1, seed=0, nthread=1)
    group.reset()
    lay = group._layouts[group._layout_of[0]]
    qfrc = lay.batch.bind("qfrc_applied")
    unstable = task.TERMINATION_CODES[task.UNSTABLE]
    for _ in range(3):
        twin = serial_twin(group, 0)
        twin.data.qfrc_applied[:] = 1e20
        _, _, s_term, _, s_info = twin.step({a: np.zeros(3) for a in twin.possible_agents})
        qfrc[0, :] = 1e20
        _, _, terminated, _, info = group.step(np.zeros((1, 2, 3)))
        assert s_term[twin.possible_agents[0]] and twin.termination_reason == task.UNSTABLE
        assert terminated[0] and info["termination_code"][0] == unstable
        # Autoreset: the row's counter is the fresh episode's, 0 as a fresh serial env's.
        fresh = serial_twin(group, 0)
        fresh_count = fresh.physics.warning_count(mujoco.mjtWarning.mjWARN_BADQACC)
        assert lay.batch.warning[0, _BADQACC, 1] == fresh_count == 0
        assert group._bad_acc[0] == 0


def test_copies_with_different_reward_weights_match_their_serial_twins():
    """Copies whose configs differ in ``RewardWeights`` take the per-copy weights path
    (arrays of every field): each copy's reward is still its serial twin's."""
    from transport_env.config import RewardWeights

    def scenario(seed):
        return TransportConfig(n_robots=2, duration_s=0.2, reward=RewardWeights(effort=0.01 * (seed % 7)))

    batch = TransportBatch(scenario, n_robots=2, num_envs=4, nthread=1)
    batch.reset(seed=0)
    assert len({c.reward.effort for c in batch.configs}) > 1  # the mixed path, not the shared one
    twins = [serial_twin(batch, k) for k in range(4)]
    rng = np.random.default_rng(1)
    for _ in range(10):
        actions = rng.uniform(-1, 1, (4, 2, 3))
        _, reward, _, _, _ = batch.step(actions)
        for k, env in enumerate(twins):
            _, s_rew, _, _, _ = env.step(dict(zip(env.possible_agents, actions[k], strict=True)))
            assert abs(reward[k] - s_rew[env.possible_agents[0]]) <= TOLERANCE
