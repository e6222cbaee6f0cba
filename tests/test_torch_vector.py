"""TorchVectorEnv (transport_env.wrappers.torch_vector) with the real TorchRL, and the PPO script on it."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="torch is not installed")
pytest.importorskip("torchrl", reason="TorchRL is not installed (pip install -e '.[clients]')")

from tensordict import TensorDict  # noqa: E402
from torchrl.envs.utils import check_env_specs  # noqa: E402

from transport_env.benchmark.scenarios import get_scenario  # noqa: E402
from transport_env.vector import TransportBatch  # noqa: E402
from transport_env.wrappers.torch_vector import TorchVectorEnv  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def short(seed: int):
    """random-small's episodes cut to 0.05 s (5 control steps): resets every few steps."""
    return get_scenario("random-small").config(seed).replace(duration_s=0.05)


def test_a_rollout_across_resets_is_the_batchs_run_robot_by_robot():
    """Same seed, same actions: every step's next observation (the last one of an episode
    where it ends), reward and flags are ``TransportBatch``'s, and the step after an end
    starts from the batch's first observation of the next episode."""
    n, k, steps = 3, 2, 12
    env = TorchVectorEnv(short, n, k, seed=7, backend="c")
    check_env_specs(env)
    actions = torch.rand(steps, n * k, 3, generator=torch.Generator().manual_seed(0)) * 2 - 1
    count = iter(range(steps))

    def policy(td: TensorDict) -> TensorDict:
        return td.set("action", actions[next(count)])

    env.set_seed(7)
    td = env.rollout(steps, policy=policy, break_when_any_done=False)  # (robots, time)
    batch = TransportBatch(short, n, k, seed=7)
    obs = batch.reset()
    for t in range(steps):
        np.testing.assert_array_equal(td["observation"][:, t].numpy(), obs.reshape(-1, 7))
        obs, reward, terminated, truncated, info = batch.step(
            actions[t].numpy().astype(np.float64).reshape(k, n, 3)
        )
        last = info.get("final_obs", obs)  # every copy's, before the autoresets
        np.testing.assert_array_equal(td["next", "observation"][:, t].numpy(), last.reshape(-1, 7))
        np.testing.assert_allclose(td["next", "reward"][:, t, 0].numpy(), np.repeat(reward, n), rtol=1e-6)
        np.testing.assert_array_equal(td["next", "truncated"][:, t, 0].numpy(), np.repeat(truncated, n))
        np.testing.assert_array_equal(td["next", "terminated"][:, t, 0].numpy(), np.repeat(terminated, n))
    assert int(td["next", "done"].sum()) >= 2 * n * k  # every robot saw at least two ends


@pytest.mark.slow
def test_the_warp_backend_passes_torchrls_env_check():
    pytest.importorskip("mujoco_warp", reason="mujoco-warp is not installed (pip install -e '.[warp]')")
    env = TorchVectorEnv(short, 2, 2, seed=0, backend="warp", warp_device="cpu")
    check_env_specs(env)
    td = env.rollout(8, break_when_any_done=False)
    assert td["next", "observation"].shape == (4, 8, 7)  # (robots, time, 7)
    assert bool(td["next", "done"].any())  # 5-step episodes
    assert torch.isfinite(td["next", "reward"]).all()


def _eventful(seed: int):
    """paper at N = 4, 0.3 s, with a limp motor, a mass change, a second leg and (odd
    seeds) sensor noise: one payload, so every copy is a world of one mjw Data."""
    return (
        get_scenario("paper")
        .config(seed)
        .replace(
            n_robots=4,
            duration_s=0.3,
            obs_noise=0.5 if seed % 2 else 0.0,
            motor_failures=({"robot": 1, "time_s": 0.05},),
            mass_change={"time_s": 0.1, "factor": 0.5},
            schedule=(
                {"start_s": 0.0, "target_speed": 0.2, "target_heading_deg": 30.0},
                {"start_s": 0.12, "target_speed": 0.1, "target_heading_deg": 90.0},
            ),
        )
    )


def _replay(actions):
    """A policy that plays ``actions`` (T, S, 3) in order (TorchRL reads a plain function's
    parameter names as keys, so it takes the tensordict alone)."""
    count = iter(range(len(actions)))

    def policy(td):
        return td.set("action", actions[next(count)])

    return policy


@pytest.mark.slow
def test_the_task_on_the_device_gives_the_host_tasks_rollout():
    """``device_task=True`` (the task's functions on torch tensors aliasing the mjw Data)
    against the host path over 70 steps, two autoresets, events and noise: flags, codes
    and rewards equal, observations within float32 rounding (measured 2.4e-7)."""
    pytest.importorskip("mujoco_warp", reason="mujoco-warp is not installed (pip install -e '.[warp]')")
    envs = [
        TorchVectorEnv(_eventful, 4, 3, seed=1, backend="warp", warp_device="cpu", device_task=d)
        for d in (False, True)
    ]
    check_env_specs(envs[1])
    actions = torch.rand(70, 12, 3, generator=torch.Generator().manual_seed(0)) * 2 - 1
    runs = []
    for env in envs:
        env.set_seed(1)
        runs.append(env.rollout(70, policy=_replay(actions), break_when_any_done=False))
    host, device = runs
    for key in (("next", "done"), ("next", "terminated"), ("next", "termination_code"), ("next", "reward")):
        assert torch.equal(host[key], device[key]), key
    assert int(host["next", "done"].sum()) == 2 * 12  # every robot ended twice
    for key in ("observation", ("next", "observation")):
        assert float((host[key] - device[key]).abs().max()) <= 4.8e-7, key
    assert any(cfg.obs_noise > 0 for cfg in envs[1].batch.configs)


def test_the_ppo_script_runs_torchrls_ppo_and_reports_each_iteration():
    out = subprocess.run(
        [
            sys.executable,
            str(ROOT / "scripts" / "torchrl_ppo.py"),
            "--backend",
            "c",
            "--scenario",
            "random-small",
            "--robots",
            "2",
            "--envs",
            "2",
            "--iterations",
            "2",
            "--steps-per-batch",
            "8",
            "--minibatch",
            "16",
            "--duration-s",
            "0.05",
        ],
        check=True,
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    lines = [json.loads(line) for line in out.stdout.splitlines() if line.startswith("{")]
    assert [line["iteration"] for line in lines[:-1]] == [0, 1]
    assert lines[-1]["summary"] and lines[-1]["frames"] == 2 * 8 * 2 * 2
    assert all(np.isfinite(line["mean_step_reward"]) for line in lines[:-1])
    assert sum(line["episodes_ended"] for line in lines[:-1]) >= 2
