"""Headless rendering and the command-line tool."""

import json

import numpy as np
import pytest

import transport_env
from transport_env.cli import main


def test_rgb_array_render_is_a_real_frame():
    env = transport_env.parallel_env(n_robots=3, payload_mass=0.6, render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    env.close()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert frame.std() > 5  # not a blank image


def test_info_prints_model_size(capsys):
    assert main(["info"]) == 0
    out = capsys.readouterr().out
    assert "nbody=" in out and '"n_robots": 8' in out


def test_info_rejects_unknown_json_key(tmp_path, capsys):
    path = tmp_path / "s.json"
    path.write_text('{"n_robot": 3}')
    assert main(["info", "--config", str(path)]) == 2
    assert "unknown config key" in capsys.readouterr().err


def test_bench_json_schema(tmp_path, capsys):
    out = tmp_path / "bench.json"
    assert main(["bench", "--robots", "2,4", "--steps", "50", "--envs", "4", "--json", str(out)]) == 0
    table = capsys.readouterr().out
    results = json.loads(out.read_text())["results"]
    rows = [r for r in results if r["backend"] != "adaptive"]
    assert [(r["backend"], r["n_robots"]) for r in rows] == [("serial", 2), ("vector", 2), ("serial", 4),
                                                             ("vector", 4)]
    for r in rows:
        assert set(r) == {"backend", "n_robots", "num_envs", "nthread", "env_steps_per_s",
                          "agent_steps_per_s", "physics_steps_per_s", "ratio"}
        assert 0 < r["ratio"] <= 1.5
        assert r["agent_steps_per_s"] == r["env_steps_per_s"] * r["n_robots"]
        assert r["num_envs"] == (1 if r["backend"] == "serial" else 4)
    costs = [r for r in results if r["backend"] == "adaptive"]
    assert [c["num_envs"] for c in costs] == [1, 4]
    for cost in costs:
        assert cost["n_robots"] == 8 and cost["us_per_step"] > 0 and cost["env_us_per_step"] > 0
        assert cost["ratio"] == cost["us_per_step"] / cost["env_us_per_step"]
        assert f"(act {cost['ratio']:.2f} of it)" in table  # the floor's number, in the table too


@pytest.mark.slow
def test_env_throughput_is_at_least_half_of_raw_physics_at_n8():
    """A guard against the serial step's Python growing, not its measurement: that is
    0.69-0.71 on a quiet machine, and contention alone has taken it to 0.59
    (docs/performance.md). Below 0.5 the env's own Python per step would have more than
    doubled against a quiet machine's."""
    from transport_env.benchmark.bench import bench_one

    assert bench_one(8, control_steps=3000).ratio >= 0.5


@pytest.mark.slow
def test_vector_env_throughput_is_at_least_90_percent_of_batch_step_at_n8_k64():
    """The vector env's target (docs/performance.md) at K = 64, where the median of every
    set of runs meets it (single runs under load fall to 0.89; at K = 32 it holds on a
    quiet machine only)."""
    from transport_env.benchmark.bench import bench_vector

    assert bench_vector(8, num_envs=64, control_steps=200).ratio >= 0.9


def test_bad_paths_and_seeds_are_refused_before_any_work(tmp_path, capsys):
    a_file = tmp_path / "file"
    a_file.write_text("x")
    soak = tmp_path / "soak.json"
    soak.write_text("{}")
    for argv, option in [
        (["demo", "--out", str(a_file)], "--out"),
        (["compare", "--policies", "zero", "--scenario", "random-small", "--out", str(a_file)], "--out"),
        (["evaluate", "--policy", "zero", "--scenario", "random-small", "--json", str(tmp_path)], "--json"),
        (["bench", "--json", str(tmp_path / "missing" / "b.json")], "--json"),
        (["evaluate", "--policy", "zero", "--scenario", "random-small", "--seed", "-1"], "--seed"),
        (["soak", "--merge", str(tmp_path / "missing.json")], "--merge"),
    ]:
        with pytest.raises(SystemExit) as exc:
            main(argv)
        assert exc.value.code == 2
        assert f"argument {option}" in capsys.readouterr().err
    assert main(["soak", "--merge", str(soak)]) == 2  # JSON, but not a soak's
    assert "--merge takes the JSON" in capsys.readouterr().err
    assert main(["evaluate", "--policy", "transport_env.policy:Policy", "--scenario", "random-small"]) == 2
    assert "cannot be built" in capsys.readouterr().err
