"""scripts/gpu_bench.py: its JSON on the CPU device with tiny K (the GPU run's format)."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("mujoco_warp", reason="mujoco-warp is not installed (pip install -e '.[warp]')")

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "gpu_bench.py"
ROW_KEYS = {
    "n_robots",
    "num_envs",
    "setup_s",
    "first_step_s",
    "control_steps",
    "env_steps_per_s",
    "agent_steps_per_s",
    "physics_steps_per_s",
    "ratio",
    "model_bytes",
    "data_bytes",
    "device_used_bytes",
    "host_peak_rss_bytes",
    "skipped",
}


def _module():
    spec = importlib.util.spec_from_file_location("gpu_bench", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses resolve the module's annotations through it
    spec.loader.exec_module(module)
    return module


def test_bad_arguments_are_refused_by_name(tmp_path):
    gpu_bench = _module()
    for argv, message in (
        (["--steps", "0"], "--steps must be >= 1"),
        (["--budget-s", "-1"], "--budget-s must be > 0"),
        (["--envs", "0,8"], "--envs must be positive"),
    ):
        with pytest.raises(SystemExit, match=message):
            gpu_bench.parse(["--out", str(tmp_path / "x.json"), *argv])


@pytest.mark.slow
def test_runs_on_the_cpu_with_tiny_k_and_writes_the_documented_json(tmp_path):
    out = tmp_path / "gpu_bench.json"
    subprocess.run(
        [
            sys.executable,
            str(SCRIPT),
            "--device",
            "cpu",
            "--robots",
            "8",
            "--envs",
            "2,4",
            "--steps",
            "4",
            "--chunk",
            "2",
            "--budget-s",
            "300",
            "--out",
            str(out),
        ],
        check=True,
        capture_output=True,
    )
    result = json.loads(out.read_text())
    assert result["schema"] == "gpu_bench/1" and result["device"] == "cpu"
    assert result["elapsed_s"] <= result["budget_s"]
    assert set(result["versions"]) == {"mujoco", "mujoco_warp", "warp", "numpy"}
    small, large = result["rows"]
    for row, k in ((small, 2), (large, 4)):
        assert set(row) == ROW_KEYS and row["skipped"] is None
        assert (row["n_robots"], row["num_envs"], row["control_steps"]) == (8, k, 4)
        assert row["env_steps_per_s"] > 0 and row["physics_steps_per_s"] > 0 and 0 < row["ratio"] <= 1.5
        assert row["agent_steps_per_s"] == pytest.approx(8 * row["env_steps_per_s"])
        assert row["device_used_bytes"] is None  # the CPU device reports host memory only
    # Per-world buffers: twice the worlds, close to twice the Data (shared parts aside).
    assert 1.5 * small["data_bytes"] < large["data_bytes"] <= 2 * small["data_bytes"]


@pytest.mark.slow
def test_a_configuration_that_cannot_fit_its_share_of_the_budget_is_skipped_with_its_reason(tmp_path):
    out = tmp_path / "gpu_bench.json"
    subprocess.run(
        [
            sys.executable,
            str(SCRIPT),
            "--device",
            "cpu",
            "--robots",
            "8",
            "--envs",
            "2,400000",
            "--steps",
            "2",
            "--chunk",
            "2",
            "--budget-s",
            "60",
            "--out",
            str(out),
        ],
        check=True,
        capture_output=True,
    )
    small, large = json.loads(out.read_text())["rows"]
    assert small["skipped"] is None
    assert large["num_envs"] == 400_000 and large["skipped"].startswith("setup predicted")
