"""The MuJoCo Warp backend (``transport_env.warp_backend``) against the C backend, on the CPU device.

Tests that step the physics are ``slow``: the first mjw step of a model compiles Warp's
kernels (~1.5 min at N = 8 on a cold cache, ~/.cache/warp; seconds once cached).
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest

pytest.importorskip("mujoco_warp", reason="mujoco-warp is not installed (pip install -e '.[warp]')")

from transport_env import task  # noqa: E402
from transport_env.benchmark.metrics import Trajectory, episode_metrics  # noqa: E402
from transport_env.benchmark.scenarios import get_scenario, paper_config  # noqa: E402
from transport_env.errors import ConfigError  # noqa: E402
from transport_env.vector import TransportBatch, TransportVectorEnv, batch_class  # noqa: E402
from transport_env.warp_backend import WarpBatch, WarpSizes, quat_to_mat  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]

# Largest |warp - C| over the first 50 control steps of uniform random actions, in
# observations scaled by their Box half-ranges (so every field spans [-1, 1]), and in
# the team reward; measured (tests/test_warp_backend.py, 2026-12-24, CPU device) at
# paper K=3: 1.22e-3 / 1.26e-3; random-small N=2-4, K=3 each: 1.80e-3 / 1.67e-3.
# The bounds are 2x those, rounded down.
OBS_BOUND = {"paper": 2.4e-3, "random-small": 3.6e-3}
REWARD_BOUND = {"paper": 2.5e-3, "random-small": 3.3e-3}
# The same over 70 steps of robust's eventful episodes (test_events_and_autoresets_...),
# final observations included: measured 5.80e-3; bound 2x, rounded down.
EVENTS_OBS_BOUND = 1.1e-2


def _normalised(space, obs):
    return obs / ((space.high - space.low) / 2)


def _compare(scenario, n, k, steps=50, seed=0):
    warp = WarpBatch(scenario, n, k, seed=seed, device="cpu")
    c = TransportBatch(scenario, n, k, seed=seed)
    ow, oc = warp.reset(), c.reset()
    np.testing.assert_array_equal(ow, oc)  # both are the shells' own first observations
    rng = np.random.default_rng(seed)
    worst_obs = worst_reward = 0.0
    for _ in range(steps):
        a = rng.uniform(-1.0, 1.0, (k, n, 3))
        ow, rw, tw, uw, iw = warp.step(a)
        oc, rc, tc, uc, ic = c.step(a)
        np.testing.assert_array_equal(iw["termination_code"], ic["termination_code"])
        np.testing.assert_array_equal(uw, uc)
        worst_obs = max(worst_obs, float(np.abs(_normalised(warp.observation_space, ow - oc)).max()))
        worst_reward = max(worst_reward, float(np.abs(rw - rc).max()))
    return warp, worst_obs, worst_reward


# ---------------------------------------------------------------- no kernels needed
def test_bad_backend_device_sizes_and_pool_are_refused_by_name():
    config = paper_config()
    with pytest.raises(ConfigError, match=r"backend must be one of \('c', 'warp'\), got 'gpu'"):
        TransportBatch(config, 8, 2, backend="gpu")
    with pytest.raises(ConfigError, match="device is for backend='warp' only"):
        TransportBatch(config, 8, 2, device="cpu")
    with pytest.raises(ConfigError, match=r"device must be one of \[.*'cpu'.*\].*got 'cuda:9'"):
        WarpBatch(config, 8, 2, device="cuda:9")
    with pytest.raises(ConfigError, match="sizes.nconmax"):
        WarpSizes(nconmax=0, njmax=10)
    with pytest.raises(ConfigError, match="sizes must be a WarpSizes"):
        WarpBatch(config, 8, 2, sizes=(64, 256))
    with pytest.raises(ConfigError, match="pool must be false or None with backend='warp'"):
        TransportVectorEnv(config, copies={8: 2}, backend="warp", pool=True)
    with pytest.raises(ConfigError, match=r"backend='warp' is transport_env\.warp_backend\.WarpBatch"):
        TransportBatch(config, 8, 2, backend="warp")
    batch = WarpBatch(config, 8, 2, device="cpu")
    assert batch.backend == "warp" and str(batch.device) == "cpu"
    assert batch_class("warp") is WarpBatch and batch_class("c") is TransportBatch


def test_what_only_the_c_backend_runs_is_refused_by_name():
    with pytest.raises(ConfigError, match="robot.wheel_rolling_resistance must be 0 on backend='warp'"):
        WarpBatch("mass-change", 8, 2, device="cpu")
    config = paper_config()
    with pytest.raises(ConfigError, match="reward.grasp_force must be 0 on backend='warp'"):
        WarpBatch(config.replace(reward={"grasp_force": 1.0}), 8, 2, device="cpu")
    with pytest.raises(ConfigError, match="grasp_enabled must be true on backend='warp'"):
        WarpBatch(config.replace(grasp_enabled=False), 8, 2, device="cpu")


@pytest.mark.parametrize("n", [2, 8, 16])
def test_contact_buffers_hold_the_worst_c_step_under_random_actions(n):
    """``WarpSizes.for_model`` (set from N) holds at least twice the most contacts and
    constraint rows C MuJoCo made in 1,000 physics steps of random full-range torques."""
    from transport_env.env import TransportEnv

    env = TransportEnv(paper_config().replace(n_robots=n))
    env.reset(seed=0)
    m, d = env.model, env.data
    rng = np.random.default_rng(0)
    ncon = nefc = 0
    for _ in range(1000):
        d.ctrl[:] = rng.uniform(-1.0, 1.0, m.nu)
        mujoco.mj_step(m, d)
        ncon, nefc = max(ncon, d.ncon), max(nefc, d.nefc)
    sizes = WarpSizes.for_model(m, n)
    assert sizes.nconmax >= 2 * ncon and sizes.njmax >= 2 * nefc, (sizes, ncon, nefc)


def test_quaternions_become_mujocos_rotation_matrices():
    rng = np.random.default_rng(1)
    quat = rng.normal(size=(5, 4))
    out = np.empty((5, 9))
    quat_to_mat(quat, out)
    for q, mat in zip(quat, out, strict=True):
        expected = np.empty(9)
        mujoco.mju_quat2Mat(expected, q / np.linalg.norm(q))
        np.testing.assert_allclose(mat, expected, atol=1e-15)


# ---------------------------------------------------------------- against the C backend
@pytest.mark.slow
def test_first_50_steps_of_paper_match_the_c_backend():
    _, worst_obs, worst_reward = _compare("paper", 8, 3)
    assert worst_obs <= OBS_BOUND["paper"], worst_obs
    assert worst_reward <= REWARD_BOUND["paper"], worst_reward


@pytest.mark.slow
@pytest.mark.parametrize("n", [2, 3, 4])
def test_first_50_steps_of_random_small_match_the_c_backend(n):
    """Three copies, three payloads (disk, rectangle, polygon meshes): one mjw Model each."""
    warp, worst_obs, worst_reward = _compare("random-small", n, 3)
    assert len(warp._groups) >= 2  # several model structures stepped side by side
    assert worst_obs <= OBS_BOUND["random-small"], worst_obs
    assert worst_reward <= REWARD_BOUND["random-small"], worst_reward


@pytest.mark.slow
def test_a_seed_and_its_actions_give_bit_identical_warp_trajectories():
    """A new batch, and the same batch reset with the seed again (its worlds rebuilt and
    rewritten: random-small's copies sit in several mjw Data), repeat bit for bit."""
    runs = []
    for _ in range(2):
        batch = WarpBatch("paper", 8, 2, seed=4, device="cpu")
        batch.reset()
        rng = np.random.default_rng(4)
        for _ in range(10):
            batch.step(rng.uniform(-1.0, 1.0, (2, 8, 3)))
        runs.append((batch.qpos, batch.qvel))
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    np.testing.assert_array_equal(runs[0][1], runs[1][1])
    batch = WarpBatch("random-small", 3, 3, device="cpu")
    runs = []
    for _ in range(2):
        obs = [batch.reset(seed=5)]
        rng = np.random.default_rng(0)
        for _ in range(8):
            obs.append(batch.step(rng.uniform(-1.0, 1.0, (3, 3, 3)))[0])
        runs.append((np.stack(obs), batch.qpos))
    assert len(batch._groups) >= 2
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    np.testing.assert_array_equal(runs[0][1], runs[1][1])


@pytest.mark.slow
@pytest.mark.parametrize(("scenario", "n", "k"), [("paper", 8, 2), ("random-small", 2, 3)])
def test_the_gpu_data_path_gives_the_cpu_alias_paths_trajectories_bit_for_bit(scenario, n, k):
    """Off the CPU, host views are copies pulled after each step (body frames gathered on
    the device through torch) and pushed after each write; run here on the CPU device,
    that path must give exactly the aliasing path's observations and states (paper: one
    mjw Data read in place; random-small: several, gathered)."""
    runs = []
    for alias in (True, False):
        batch = WarpBatch(scenario, n, k, seed=1, device="cpu")
        batch._alias = alias
        obs = [batch.reset()]
        rng = np.random.default_rng(1)
        for _ in range(10):
            obs.append(batch.step(rng.uniform(-1.0, 1.0, (k, n, 3)))[0])
        assert batch._single is (alias and scenario == "paper")
        runs.append((np.stack(obs), batch.qpos, batch.get_data(k - 1).qvel))
    for a, b in zip(*runs, strict=True):
        np.testing.assert_array_equal(a, b)


# Largest |torch - numpy| of the step's outputs from the same float32 state, measured
# 2026-12-24: observations 2.09e-7 (torch computes them in float32, numpy in float64 then
# rounds: ~2 float32 ulps), bound 2x; rewards 6.9e-18 (float64 both), bound one float64
# epsilon (2.2e-16), since exp may round an ulp apart between builds.
TORCH_TASK_BOUND = {"obs": 4e-7, "reward": 2.2e-16}


@pytest.mark.slow
def test_the_task_functions_run_on_torch_tensors_aliasing_the_warp_arrays():
    """Observations, rewards and termination codes from the same task functions on torch
    tensors that alias the mjw Data (``wp.to_torch``: no copy) equal the step's numpy ones."""
    torch = pytest.importorskip("torch")
    import warp as wp

    from transport_env.observation import build_observations
    from transport_env.physics import PayloadExtent

    k, n = 2, 8
    batch = WarpBatch("paper", n, k, seed=2, device="cpu")
    batch.reset()
    (group,) = batch._groups.values()
    t = {name: wp.to_torch(getattr(group.data, name)) for name in ("qpos", "qvel", "xquat", "xpos", "xipos")}
    phys, as_t = batch.physics, torch.as_tensor
    extent = PayloadExtent(*(as_t(f) for f in batch._extent))
    rng = np.random.default_rng(2)
    previous, worst_obs, worst_reward = None, 0.0, 0.0
    for _ in range(6):
        a = rng.uniform(-1.0, 1.0, (k, n, 3))
        obs, reward, _, _, info = batch.step(a)
        xmat = torch.empty((*t["xquat"].shape[:-1], 9), dtype=t["xquat"].dtype)
        quat_to_mat(t["xquat"], xmat)
        heading, yaw_rate, forward, arm, arm_rate, upright = phys.proprioception_of(
            xmat, t["qpos"], t["qvel"]
        )
        speed, target = as_t(batch.target_speed), as_t(batch.target_heading)
        o = build_observations(
            heading - target[:, None],
            yaw_rate,
            forward,
            arm,
            arm_rate,
            speed[:, None],
            batch.observation_space,
        )
        vel, omega = phys.payload_motion_of(xmat, t["qvel"], t["xpos"], t["xipos"])
        act = as_t(a)
        terms = task.reward_terms(
            task.PayloadMotion(vel[:, :2], omega[:, 2]),
            speed,
            target,
            act,
            arm,
            as_t(batch._arm_limit),
            batch._weights_all,
            previous_actions=act if previous is None else previous,
        )
        previous = act
        finite = torch.isfinite(t["qpos"]).all(-1) & torch.isfinite(t["qvel"]).all(-1)
        possible = phys.payload_floor_possible_of(t["qpos"], extent)
        code = task.termination_code(
            finite,
            phys.peak_speed_of(t["qvel"], as_t(batch._wheel_radius)),
            torch.zeros(k),
            upright.amin(-1),
            phys.payload_drop_of(t["xpos"], as_t(batch._grasp_height)),
            as_t(batch._tip_cos),
            as_t(batch._drop_limit),
            payload_grounded=possible & False,
        )
        assert o.dtype == torch.float32 and o.shape == obs.shape
        np.testing.assert_array_equal(code.numpy(), info["termination_code"])
        np.testing.assert_array_equal(
            possible.numpy(), phys.payload_floor_possible_of(batch._views["qpos"], batch._extent)
        )
        worst_obs = max(worst_obs, float(np.abs(o.numpy() - obs).max()))
        worst_reward = max(worst_reward, float(np.abs(task.sum_terms(terms).numpy() - reward).max()))
    assert worst_obs <= TORCH_TASK_BOUND["obs"] and worst_reward <= TORCH_TASK_BOUND["reward"]


def _eventful(seed: int):
    """robust's episodes cut to 0.3 s, with a motor failure, a mass change, a schedule or
    sensor noise by seed (as tests/test_vector.py): every event path and many autoresets."""
    config = get_scenario("robust").config(seed).replace(duration_s=0.3)
    kind = seed % 4
    if kind == 0:
        return config.replace(motor_failures=({"robot": 1, "time_s": 0.05},))
    if kind == 1:
        return config.replace(mass_change={"time_s": 0.1, "factor": 0.5})
    if kind == 2:
        legs = (
            {
                "start_s": 0.0,
                "target_speed": config.target_speed,
                "target_heading_deg": config.target_heading_deg,
            },
            {"start_s": 0.12, "target_speed": 0.1, "target_heading_deg": config.target_heading_deg + 60},
        )
        return config.replace(schedule=legs)
    return config.replace(obs_noise=1.0)


@pytest.mark.slow
def test_events_and_autoresets_keep_the_c_backends_contract():
    """Through ``TransportVectorEnv``: the same episode seeds, ends and termination codes,
    observations within ``EVENTS_OBS_BOUND``, over episodes with events and autoresets;
    ``get_data`` gives a copy's world with its own grasp layout."""
    copies = {2: 3, 3: 2}
    warp = TransportVectorEnv(_eventful, copies=copies, seed=3, backend="warp", device="cpu")
    c = TransportVectorEnv(_eventful, copies=copies, seed=3, nthread=1)
    ow, _ = warp.reset()
    oc, _ = c.reset()
    np.testing.assert_array_equal(ow, oc)
    space = warp.single_observation_space
    rng = np.random.default_rng(3)
    worst, ends = 0.0, 0
    for _ in range(70):  # over two episodes of 30 control steps for every copy
        a = rng.uniform(-1.0, 1.0, (warp.num_envs, 3))
        ow, rw, tw, uw, iw = warp.step(a)
        oc, rc, tc, uc, ic = c.step(a)
        np.testing.assert_array_equal(iw["episode_seed"], ic["episode_seed"])
        np.testing.assert_array_equal(tw, tc)
        np.testing.assert_array_equal(uw, uc)
        np.testing.assert_array_equal(iw["termination_code"], ic["termination_code"])
        worst = max(worst, float(np.abs(_normalised(space, ow - oc)).max()))
        if "final_obs" in iw:
            done = iw["_final_obs"]
            worst = max(
                worst, float(np.abs(_normalised(space, iw["final_obs"][done] - ic["final_obs"][done])).max())
            )
            ends += int(done.sum())
        for g, cg in zip(warp.groups, c.groups, strict=True):  # the same mass changes, at the same steps
            np.testing.assert_array_equal(g._mass_pending, cg._mass_pending)
    assert ends >= 2 * sum(n * k for n, k in copies.items())  # every slot ended at least twice
    assert worst <= EVENTS_OBS_BOUND, worst
    assert any(cfg.mass_change is not None for g in warp.groups for cfg in g.configs)
    g = warp.groups[0]
    data, model = g.get_data(0), g.get_model(0)
    np.testing.assert_allclose(data.qpos, g.qpos[0], atol=1e-6)
    assert model.nsite == data.site_xpos.shape[0]
    residual = np.linalg.norm(
        data.site_xpos[g.physics.grasp_site] - data.site_xpos[g.physics.payload_site], axis=1
    )
    assert residual.max() < 2e-3, residual  # the arm tips hold their own copy's grasp points


@pytest.mark.slow
def test_a_suites_episodes_leave_no_shells_keys_or_groups_behind():
    """random-small builds a shell per episode, and its payloads move copies between model
    structures at every reset: what the backend keeps stays bounded by the copies."""

    def short(seed: int):
        return get_scenario("random-small").config(seed).replace(duration_s=0.02)

    batch = WarpBatch(short, 2, 3, device="cpu")
    batch.reset()
    for _ in range(40):
        batch.step(np.zeros((3, 2, 3)))
    assert batch.builds >= 60  # ~20 episodes a copy, a new config each
    assert len(batch._shared) <= 3 and len(batch._keys) <= 3 and len(batch._groups) <= 3
    assert sorted(int(c) for g in batch._groups.values() for c in g.copies) == [0, 1, 2]


# ---------------------------------------------------------------- the adaptive controller
def _adaptive_episodes(backend: str, seeds=(0, 1, 2), duration_s: float = 10.0, float32_start: bool = False):
    """The metrics of paper episodes of ``seeds`` (the serial evaluation's seeds) cut to
    ``duration_s``, under one ``act_rows`` over all copies, recorded as ``run_episode``
    records them (grasp forces aside: the vector env cannot read them). ``float32_start``
    (backend "c"): round the reset state to float32, the perturbation the warp backend's
    reset makes, to measure how much the episode itself amplifies it."""
    from baselines.adaptive import AdaptiveController

    config = paper_config().replace(duration_s=duration_s)
    # One control step longer, so that the recorded 10 s end before the autoreset.
    batch = batch_class(backend)(
        config.replace(duration_s=duration_s + config.control_dt),
        8,
        len(seeds),
        backend=backend,
        **({"device": "cpu"} if backend == "warp" else {}),
    )
    longer = batch.source(0)
    batch._next_episode = lambda k: (seeds[k], longer)  # episode k is the serial evaluation's seed k
    obs = batch.reset()
    if float32_start:
        for layout in batch._layouts.values():
            layout.batch.state[:] = layout.batch.state.astype(np.float32)
    policy = AdaptiveController.for_env(batch.shells[0])
    phys = batch.physics
    names = (
        "time",
        "pos",
        "vel",
        "yaw",
        "yaw_rate",
        "robots",
        "headings",
        "forward",
        "arm",
        "actions",
        "target_speed",
        "target_heading",
    )
    rec = [{name: [] for name in names} for _ in seeds]
    reason = [None] * len(seeds)
    live = np.ones(len(seeds), dtype=bool)
    for _ in range(config.max_steps):
        # float32, as the serial env casts the dict actions act returns.
        actions = policy.act_rows(obs.reshape(-1, obs.shape[-1])).astype(np.float32).reshape(len(seeds), 8, 3)
        obs, _, terminated, _, info = batch.step(actions)
        for k in np.flatnonzero(terminated & live):  # as run_episode: the ending step is not recorded
            reason[k] = task.termination_name(info["termination_code"][k])
        live &= ~terminated
        if not live.any():
            break
        v = batch._views
        own = phys.proprioception_of(v["xmat"], v["qpos"], v["qvel"])
        vel, omega = phys.payload_motion_of(v["xmat"], v["qvel"], v["xpos"], v["xipos"])
        r = v["xmat"][:, phys.payload_body]
        values = (
            v["time"],
            v["xipos"][:, phys.payload_body],
            vel[:, :2],
            np.arctan2(r[:, 3], r[:, 0]),
            omega[:, 2],
            v["xpos"][:, phys.core_body, :2],
            own.heading,
            own.forward_speed,
            own.arm_angle,
            np.clip(actions, -1, 1),
            batch.target_speed,
            batch.target_heading,
        )
        for k in np.flatnonzero(live):
            for name, value in zip(names, values, strict=True):
                rec[k][name].append(np.array(value[k], dtype=float))
    out = []
    for k, seed in enumerate(seeds):
        rows = {name: np.stack(values) for name, values in rec[k].items()}
        t = len(rows["time"])
        traj = Trajectory(
            time=rows["time"],
            payload_position=rows["pos"],
            payload_velocity=rows["vel"],
            payload_yaw=rows["yaw"],
            payload_yaw_rate=rows["yaw_rate"],
            robot_positions=rows["robots"],
            robot_headings=rows["headings"],
            forward_speeds=rows["forward"],
            arm_angles=rows["arm"],
            grasp_forces=np.zeros((t, 8, 3)),
            actions=rows["actions"],
            diagnostics={},
            target_speeds=rows["target_speed"],
            target_headings=rows["target_heading"],
            termination_reason=reason[k],
            arm_limit=config.robot.arm_limit,
        )
        out.append(episode_metrics(traj, seed))
    return out


@pytest.mark.slow
def test_adaptive_ends_paper_seeds_0_to_2_alike_on_both_backends():
    """Issue 32, Done 2: the same success/failure per seed; speed errors within 1% of v_des
    where the episode converges. Seed 1 ends ``arm_at_limit`` on both, and there the speed
    error is chaotic: C MuJoCo itself, started from its reset state rounded to float32,
    moves it by 5.6% of v_des (measured 0.782 -> 0.837; warp 0.708). There the warp
    backend must stay within twice C's own spread."""
    from baselines.adaptive import AdaptiveController
    from transport_env.benchmark.evaluation import run_episode

    warp, c = _adaptive_episodes("warp"), _adaptive_episodes("c")
    c32 = _adaptive_episodes("c", float32_start=True)
    for seed, mw, mc, m32 in zip((0, 1, 2), warp, c, c32, strict=True):
        serial = run_episode(
            AdaptiveController.for_env, paper_config().replace(duration_s=10.0), seed, record=False
        ).metrics
        # The recorder above is the evaluation's: on the C backend it gives its metrics.
        assert (mc.converged, mc.failure) == (serial.converged, serial.failure)
        assert math.isclose(mc.speed_error_rel, serial.speed_error_rel, rel_tol=0, abs_tol=1e-9)
        assert (mw.converged, mw.failure) == (mc.converged, mc.failure), seed
        gap = abs(mw.speed_error_rel - mc.speed_error_rel)
        if mc.converged:
            assert gap <= 0.01, (seed, mw.speed_error_rel, mc.speed_error_rel)
        else:
            assert gap <= 2 * abs(m32.speed_error_rel - mc.speed_error_rel), (seed, mw, mc, m32)
    assert [m.converged for m in c] == [True, False, True]  # both cases are exercised


# ---------------------------------------------------------------- tooling
@pytest.mark.slow
def test_transport_bench_prints_a_warp_row():
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "transport_env.cli",
            "bench",
            "--backend",
            "warp",
            "--envs",
            "2",
            "--steps",
            "5",
            "--json",
            "-",
        ],
        capture_output=True,
        text=True,
        check=True,
        cwd=ROOT,
    )
    (row,) = json.loads(out.stdout)["results"]  # stdout is the JSON alone
    assert (
        row["backend"] == "warp" and row["device"] == "cpu" and row["n_robots"] == 8 and row["num_envs"] == 2
    )
    assert row["env_steps_per_s"] > 0 and 0 < row["ratio"] <= 1.5
