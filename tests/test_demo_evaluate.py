"""The main job and the single-policy evaluation, end to end through the CLI."""

import json
import os
import re
import subprocess
import sys

import pytest

from transport_env.benchmark.metrics import METRICS
from transport_env.cli import main


def test_demo_writes_figures_metrics_and_video(tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["demo", "--duration", "4", "--out", str(out), "--video"]) == 0
    for name in ("trajectories.png", "time_series.png", "metrics.json", "demo.gif"):
        assert (out / name).stat().st_size > 1000, name
    report = json.loads((out / "metrics.json").read_text())
    assert report["policy"] == "adaptive" and report["scenario"] == "paper"
    assert len(report["robots"]) == 8
    assert "speed error" in capsys.readouterr().out


def test_evaluate_json_schema(tmp_path):
    scenario = tmp_path / "s.json"
    scenario.write_text(json.dumps({"n_robots": 4, "payload_mass": 0.8, "duration_s": 3.0}))
    out = tmp_path / "eval.json"
    assert main(["evaluate", "--policy", "adaptive", "--scenario", str(scenario), "--episodes", "2",
                 "--seed", "5", "--json", str(out)]) == 0
    result = json.loads(out.read_text())
    assert result["summary"]["episodes"] == 2
    assert 0.0 <= result["summary"]["success_rate"] <= 1.0
    assert [e["seed"] for e in result["episodes"]] == [5, 6]
    for e in result["episodes"]:
        assert set(METRICS) <= set(e)
        assert e["failure"] is None or isinstance(e["failure"], str)


def test_unknown_policy_and_scenario_are_clear_errors(capsys):
    assert main(["evaluate", "--policy", "nope", "--scenario", "paper"]) == 2
    assert "unknown policy 'nope'" in capsys.readouterr().err
    assert main(["evaluate", "--policy", "zero", "--scenario", "nope"]) == 2
    assert "unknown scenario 'nope'" in capsys.readouterr().err


@pytest.mark.parametrize(("spec", "message"), [
    ("adaptive:bogus", "unknown gain preset 'bogus'"),
    ("calibrated:soon", "calibrated:SECONDS needs a number of seconds, got 'soon'"),
    ("calibrated:-3", "calibrated:SECONDS must be in [0.0, inf], got -3.0"),
    ("ppo:no/such/model.zip", "ppo: no model file at 'no/such/model.zip'"),
])
def test_a_bad_policy_argument_is_a_configuration_error_not_a_traceback(capsys, spec, message):
    assert main(["evaluate", "--policy", spec, "--scenario", "paper", "--episodes", "1"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("transport: configuration error:") and message in err


def test_the_policy_help_names_every_registered_policy_and_gain_preset():
    from baselines.gains import GAIN_PRESETS
    from transport_env.benchmark.registry import registered_policies
    from transport_env.cli import POLICY_HELP

    named = set(re.findall(r"[\w-]+", POLICY_HELP))
    assert set(registered_policies()) <= named and set(GAIN_PRESETS) <= named


@pytest.mark.parametrize("argv", [
    ["evaluate", "--policy", "zero", "--scenario", "paper", "--episodes", "0"],
    ["compare", "--policies", "zero", "--scenario", "paper", "--episodes", "-2"],
    ["compare", "--policies", "zero", "--scenario", "paper", "--workers", "0"],
    ["bench", "--steps", "0"],
])
def test_counts_below_one_are_refused_by_name(capsys, argv):
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    assert exit_info.value.code == 2
    option = next(a for a in argv if a in ("--episodes", "--workers", "--steps"))
    assert f"argument {option}: must be an integer >= 1" in capsys.readouterr().err


@pytest.mark.parametrize("argv", [["info", "--xml"], ["scenarios"]])
@pytest.mark.parametrize("buffered", [True, False])
def test_a_closed_pipe_ends_the_command_without_a_traceback(argv, buffered):
    """``transport info --xml | head``: the reader is gone before the command writes. A
    short output (``scenarios``) through a buffered stdout fails only at the last flush."""
    env = {k: v for k, v in os.environ.items() if not (buffered and k == "PYTHONUNBUFFERED")}
    if not buffered:
        env["PYTHONUNBUFFERED"] = "1"
    child = subprocess.Popen([sys.executable, "-m", "transport_env.cli", *argv], env=env,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    child.stdout.close()  # long before the child has imported MuJoCo and written anything
    err = child.stderr.read().decode()
    assert child.wait(timeout=120) == 1
    assert err == ""


def test_evaluation_commands_give_torch_one_thread(monkeypatch, tmp_path):
    """Every evaluation command calls single_threaded_inference before it loads a policy,
    and in a fresh process that leaves torch with one intra-op thread."""
    import transport_env.benchmark.compare as compare

    calls = []
    monkeypatch.setattr(compare, "single_threaded_inference", lambda: calls.append(1))
    for argv in (["demo", "--policy", "zero", "--duration", "0.05", "--out", str(tmp_path / "d")],
                 ["evaluate", "--policy", "zero", "--scenario", "paper", "--json", str(tmp_path / "e.json")],
                 ["compare", "--policies", "zero", "--scenario", "paper", "--episodes", "1", "--no-progress",
                  "--out", str(tmp_path / "c")],
                 ["report", "--policies", "zero", "--scenarios", "paper:1", "--no-progress",
                  "--out", str(tmp_path / "r")]):
        before = len(calls)
        assert main(argv) == 0
        assert len(calls) == before + 1, argv[0]
    code = ("from transport_env.benchmark.compare import single_threaded_inference\n"
            "single_threaded_inference()\nimport torch\nprint(torch.get_num_threads())")
    env = {k: v for k, v in os.environ.items() if k != "OMP_NUM_THREADS"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "1"


def test_a_bad_policy_argument_fails_before_the_demo_makes_anything(tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["demo", "--policy", "calibrated:-3", "--out", str(out)]) == 2
    captured = capsys.readouterr()
    assert "calibrated:SECONDS must be in" in captured.err
    assert "transport demo:" not in captured.out and not out.exists()


@pytest.mark.parametrize(("policies", "message"), [(",", "give at least one policy"),
                                                   ("zero,zero", "['zero'] listed more than once")])
def test_compare_refuses_no_policy_and_a_policy_twice(tmp_path, capsys, policies, message):
    assert main(["compare", "--policies", policies, "--scenario", "paper", "--episodes", "1",
                 "--out", str(tmp_path)]) == 2
    assert message in capsys.readouterr().err
