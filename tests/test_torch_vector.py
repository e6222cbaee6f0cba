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
