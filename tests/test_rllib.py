"""Ray RLlib: the MultiAgentEnv adapter, ``transport train --engine rllib``, ``rllib:PATH``,
resume, and a real two-node Ray cluster on loopback.

Skipped when ray is absent (the rllib extra lives in its own venv: ray pins gymnasium
1.2.2). The tests that start Ray also need a fresh network namespace, so that Ray's
traffic stays on loopback; .ci/run runs them as
``unshare -n sh -c 'ip link set lo up && pytest tests/...'``.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("ray.rllib", reason="needs the rllib extra (pip install -e '.[rllib]' in its own venv)")

from agents.rllib.env import TransportMultiAgentEnv, reward_terms, termination_name  # noqa: E402
from agents.train_config import TrainConfig  # noqa: E402
from transport_env.config import TransportConfig  # noqa: E402
from transport_env.task import REWARD_TERMS  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
TWO = {"n_robots": 2, "payload_mass": 0.5}  # a config valid for N = 2


def _fresh_netns() -> bool:
    return {name for _, name in socket.if_nameindex()} == {"lo"}


needs_netns = pytest.mark.skipif(
    not _fresh_netns(), reason="starts Ray: run inside a fresh network namespace, e.g. "
    "unshare -n sh -c 'ip link set lo up && pytest tests/test_rllib.py'")


def _run_episode(env, action):
    obs, infos = env.reset()
    agents = list(obs)
    while True:
        obs, rew, term, trunc, infos = env.step({a: action for a in env.agents})
        if term["__all__"] or trunc["__all__"]:
            return agents, obs, rew, term, trunc, infos


# ----------------------------------------------------------------------------- adapter
def test_adapter_passes_rllibs_env_check_with_ordered_agents_and_spaces_built_once():
    from ray.rllib.utils.pre_checks.env import check_multiagent_environments

    env = TransportMultiAgentEnv({"n_range": (2, 5), "duration_s": 0.2, "seed": 0})
    check_multiagent_environments(env)
    assert env.possible_agents == [f"robot_{i}" for i in range(5)]
    spaces = {id(env.get_observation_space(a)) for a in env.possible_agents}
    spaces |= {id(env.observation_spaces[a]) for a in env.possible_agents}
    assert len(spaces) == 1
    assert len({id(env.get_action_space(a)) for a in env.possible_agents}) == 1
    env.reset(seed=0)
    assert env.render() is None  # no render_mode: no frame, and no argument needed


def test_runners_that_rllib_seeds_alike_play_different_episodes():
    """RLlib seeds a sub-env's first reset with seed + worker_index + sub-env index, so
    runner 1's sub-env 1 and runner 2's sub-env 0 get one seed: the adapter mixes in the
    worker index, which it reads from RLlib's EnvContext."""
    from ray.rllib.env.env_context import EnvContext

    def first_seeds(worker_index, reset_seed):
        context = EnvContext({"n_range": (2, 3), "duration_s": 0.1}, worker_index=worker_index)
        env = TransportMultiAgentEnv(context)
        seeds = []
        for i in range(3):
            env.reset(seed=reset_seed if i == 0 else None)
            seeds.append(env._episode_seed)
        return seeds

    assert first_seeds(1, 7) != first_seeds(2, 7)
    assert first_seeds(2, 7) == first_seeds(2, 7)


def test_render_takes_no_argument_and_returns_a_frame():
    env = TransportMultiAgentEnv({"transport_config": TWO, "render_mode": "rgb_array"})
    env.reset(seed=0)
    frame = env.render()
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8 and frame.any()


def test_variable_n_each_episode_ends_with_final_obs_and_reward_of_every_agent():
    env = TransportMultiAgentEnv({"n_range": (2, 4), "duration_s": 0.05, "seed": 5})
    seen = set()
    for _ in range(20):
        agents, obs, rew, term, trunc, infos = _run_episode(env, np.zeros(3, np.float32))
        n = len(agents)
        seen.add(n)
        assert agents == env.possible_agents[:n]
        assert set(obs) == set(rew) == set(agents)  # RLlib's new stack needs these for every agent
        assert trunc == {**dict.fromkeys(agents, True), "__all__": True}
        assert term == {**dict.fromkeys(agents, False), "__all__": False}
        for a in agents:
            assert env.observation_spaces[a].contains(obs[a])
            assert infos[a]["n_robots"] == n
            total = sum(infos[a][f"episode_{t}"] for t in REWARD_TERMS)
            assert np.isfinite(total)
        assert env.agents == []
    assert seen == {2, 3, 4}


def test_a_terminated_episode_sets_all_in_terminateds_only():
    env = TransportMultiAgentEnv({"transport_config": TransportConfig(n_robots=3, payload_mass=0.6,
                                                                      layout="even").to_dict()})
    env.reset(seed=0)
    phys = env.env.physics
    qadr = phys.root_qpos[1]
    # As tests/test_robustness.py: let go of robot 1, lift it clear and lay it on its side.
    env.env.data.eq_active[phys.grasp_eq[1]] = 0
    env.env.data.qpos[qadr + 2: qadr + 7] = [0.1, np.cos(np.pi / 4), np.sin(np.pi / 4), 0, 0]
    obs, rew, term, trunc, infos = env.step({a: np.zeros(3) for a in env.agents})
    agents = ["robot_0", "robot_1", "robot_2"]
    assert term == {**dict.fromkeys(agents, True), "__all__": True}
    assert trunc == {**dict.fromkeys(agents, False), "__all__": False}
    assert set(obs) == set(rew) == set(agents)
    assert all(np.isfinite(r) for r in rew.values())
    assert termination_name(infos["robot_0"]) == "tip_over"


def test_info_helpers_read_nested_and_flat_layouts():
    nested = {"reward_terms": {"speed": 1.0, "effort": -0.5}, "termination_reason": None}
    flat = {"reward_speed": 1.0, "reward_effort": -0.5, "termination_code": 0}
    assert reward_terms(nested) == reward_terms(flat) == {"speed": 1.0, "effort": -0.5}
    assert termination_name(nested) is termination_name(flat) is None
    assert termination_name({"termination_code": 1}) == termination_name({"termination_reason": "tip_over"})


def test_reward_scale_and_observation_scaling():
    base = TransportMultiAgentEnv({"transport_config": TWO})
    scaled = TransportMultiAgentEnv({"transport_config": TWO, "reward_scale": 0.01,
                                     "scale_observations": True})
    o1, _ = base.reset(seed=3)
    o2, _ = scaled.reset(seed=3)
    from agents.rllib.env import obs_scale

    np.testing.assert_allclose(o2["robot_0"], o1["robot_0"] / obs_scale(), rtol=1e-6)
    act = {a: np.full(3, 0.3, np.float32) for a in base.agents}
    r1 = base.step(act)[1]
    r2 = scaled.step(act)[1]
    assert r2["robot_0"] == pytest.approx(0.01 * r1["robot_0"], rel=1e-9)


def test_unsupported_train_settings_are_refused():
    from agents.rllib.train import RLlibSettings, check_supported
    from transport_env.errors import ConfigError

    with pytest.raises(ConfigError, match="memory"):
        check_supported(TrainConfig(memory=True))
    with pytest.raises(ConfigError, match="num_env_runners"):
        RLlibSettings(num_env_runners=-1).resolved(TrainConfig())


# ----------------------------------------------------------------------------- with Ray
@pytest.fixture
def local_ray():
    import ray

    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        yield ray
    finally:
        ray.shutdown()


@needs_netns
def test_two_train_iterations_with_one_shared_policy_and_variable_n(local_ray):
    """Issue 13's RLlib check, through the project's adapter; N varies within the run."""
    from agents.rllib.train import MODULE_ID, RLlibSettings, agent_steps, build_config

    cfg = TrainConfig(n_range=(2, 4), duration_s=0.2, n_envs=4, n_steps=20, batch_size=40, n_epochs=1)
    algo = build_config(cfg, RLlibSettings(num_env_runners=1, envs_per_runner=2).resolved(cfg)).build_algo()
    try:
        results = [algo.train() for _ in range(2)]
        module = algo.learner_group._learner.module
        assert set(module.keys()) == {MODULE_ID}  # one policy for every robot
        runners = results[-1]["env_runners"]
        steps = runners["num_agent_steps_sampled_lifetime"]
        assert set(steps) <= {f"robot_{i}" for i in range(4)} and len(steps) >= 3
        assert agent_steps(results[-1]) == sum(steps.values()) > agent_steps(results[0]) > 0
        assert runners["episode/n_robots_min"] < runners["episode/n_robots_max"]  # N varied
        for name in REWARD_TERMS:
            assert np.isfinite(runners[f"episode_terms/{name}"])
        assert np.isfinite(results[-1]["learners"][MODULE_ID]["policy_loss"])
    finally:
        algo.stop()


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory):
    from transport_env.cli import main

    if not _fresh_netns():
        pytest.skip("starts Ray: needs a fresh network namespace (unshare -n)")
    out = tmp_path_factory.mktemp("rllib") / "smoke"
    assert main(["train", "--engine", "rllib", "--smoke", "--out", str(out)]) == 0
    return out


def _evaluations(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines()]


@needs_netns
def test_smoke_writes_a_checkpoint_that_evaluate_and_the_policy_loader_take(smoke_run, tmp_path):
    from agents.rllib.policy import RLlibPolicy
    from transport_env.benchmark.evaluation import evaluate, summary
    from transport_env.benchmark.registry import load_policy
    from transport_env.cli import main

    out = smoke_run
    summary_json = json.loads((out / "summary.json").read_text())
    assert summary_json["num_timesteps"] >= TrainConfig().smoke().total_timesteps
    assert (out / "checkpoint" / "learner_group").is_dir()
    from agents.curves import read_scalar_launches

    (scalars,) = read_scalar_launches(out)
    for tag in ("eval/success_rate", "eval_reference/success_rate", "episode/n_robots_mean",
                "time/agent_steps_per_s", *(f"episode_terms/{t}" for t in REWARD_TERMS)):
        assert tag in scalars and np.isfinite(scalars[tag][1]).all(), tag
    rows = _evaluations(out / "evaluations.jsonl")
    assert rows[0]["policy"] == "reference" and rows[-1]["timesteps"] == summary_json["num_timesteps"]
    # The loaded checkpoint acts exactly as the learner did at its last evaluation.
    cfg = TrainConfig().smoke()
    factory = load_policy(f"rllib:{out / 'checkpoint'}")
    assert summary(evaluate(factory, cfg.eval_episode_configs())) == rows[-1]["summary"]
    assert isinstance(factory(__import__("transport_env").parallel_env()), RLlibPolicy)
    # Done-means 1: transport evaluate takes it on the paper scenario.
    report = tmp_path / "eval.json"
    assert main(["evaluate", "--policy", f"rllib:{out / 'checkpoint'}", "--scenario", "paper",
                 "--episodes", "1", "--json", str(report)]) == 0
    episode = json.loads(report.read_text())["episodes"][0]
    assert episode["seed"] == 0 and np.isfinite(episode["speed_error_rel"])


@needs_netns
def test_resume_continues_the_timestep_count_and_reproduces_the_first_evaluation(smoke_run, tmp_path):
    import shutil

    from transport_env.cli import main

    original = _evaluations(smoke_run / "evaluations.jsonl")
    ckpts = sorted(smoke_run.glob("checkpoints/rllib_*_steps"), key=lambda p: int(p.name.split("_")[1]))
    first = ckpts[0]
    at = int(first.name.split("_")[1])
    assert 0 < at < original[-1]["timesteps"]
    out = tmp_path / "resumed"
    shutil.copytree(smoke_run, out)
    (out / "evaluations.jsonl").write_text("")
    assert main(["train", "--engine", "rllib", "--smoke", "--out", str(out), "--resume", str(first)]) == 0
    resumed = [r for r in _evaluations(out / "evaluations.jsonl") if r["policy"] == "rllib"]
    assert resumed[0]["timesteps"] == at  # the count goes on from the checkpoint
    match = next(r for r in original if r["policy"] == "rllib" and r["timesteps"] == at)
    assert resumed[0]["summary"] == match["summary"]  # same weights: the same evaluation
    assert resumed[0]["episodes"] == match["episodes"]
    assert resumed[-1]["timesteps"] >= TrainConfig().smoke().total_timesteps > at
    assert (out / f"train_config_resume_{at}.json").is_file()


def test_a_resume_already_at_total_timesteps_is_refused_and_records_nothing(smoke_run, tmp_path):
    import shutil

    from agents.rllib.train import train_rllib
    from transport_env.errors import ConfigError

    last = max(smoke_run.glob("checkpoints/rllib_*_steps"), key=lambda p: int(p.name.split("_")[1]))
    at = int(last.name.split("_")[1])
    checkpoint = tmp_path / last.name
    shutil.copytree(last, checkpoint)
    out = tmp_path / "run"
    cfg = TrainConfig(out_dir=str(out), progress_bar=False).smoke().replace(total_timesteps=at)
    with pytest.raises(ConfigError, match=f"already at or past total_timesteps={at}"):
        train_rllib(cfg, resume=checkpoint)
    assert not out.exists()


def test_placement_is_reported_unknown_when_the_state_api_does_not_answer(monkeypatch):
    """A cluster started without its dashboard has no state API; the run goes on."""
    import ray.util.state
    from ray.util.state.exception import ServerUnavailable

    from agents.rllib import train as rllib_train

    def unavailable(*args, **kwargs):
        raise ServerUnavailable("Failed to make request to http://127.0.0.1:8265/api/v0/actors")

    monkeypatch.setattr(ray.util.state, "list_actors", unavailable)
    placement = rllib_train.env_runner_placement()
    assert placement["nodes"] is None and placement["env_runner_nodes"] is None
    assert "ServerUnavailable" in placement["unavailable"]
    assert rllib_train._placement_text(placement) == "placement unknown (Ray's state API did not answer)"
    assert rllib_train._placement_text({"env_runner_nodes": ["a", "a"], "nodes": ["a", "b"]}) == \
        "on 1 of 2 node(s)"


MULTI_NODE_DRIVER = """
import json, sys
from ray.cluster_utils import Cluster
cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1})
try:
    cluster.add_node(num_cpus=1)
    cluster.wait_for_nodes()
    print(json.dumps({"address": cluster.address}), flush=True)
    sys.stdin.readline()  # until the test is done with the cluster
finally:
    cluster.shutdown()
    print("cluster down", flush=True)
"""


@needs_netns
def test_two_node_cluster_runs_env_runners_on_both_nodes(tmp_path):
    """A head and one worker node, each its own raylet, on loopback; ``transport train
    --address`` joins it; the env runners' nodes come from Ray's state API; the cluster is
    shut down whatever happens. Asked for more runners than the cluster has CPUs, the run
    is refused at once instead of waiting for actors that cannot be placed."""
    env = {**os.environ, "PYTHONPATH": str(ROOT), "RAY_DEDUP_LOGS": "0"}
    cluster = subprocess.Popen([sys.executable, "-c", MULTI_NODE_DRIVER], stdin=subprocess.PIPE,
                               stdout=subprocess.PIPE, text=True, env=env, cwd=ROOT)
    try:
        line = cluster.stdout.readline()
        while line and not line.startswith("{"):
            line = cluster.stdout.readline()
        address = json.loads(line)["address"]
        assert address.startswith("127.0.0.1:")
        too_many = subprocess.run(
            [sys.executable, "-m", "transport_env.cli", "train", "--engine", "rllib", "--smoke",
             "--out", str(tmp_path / "too_many"), "--address", address, "--num-env-runners", "3"],
            env=env, cwd=ROOT, capture_output=True, text=True, timeout=180)
        assert too_many.returncode == 2, too_many.stderr[-3000:]
        assert "has 2 CPU(s); num_env_runners=3 and num_learners=0 need 3" in too_many.stderr
        out = tmp_path / "multi"
        train = subprocess.run(
            [sys.executable, "-m", "transport_env.cli", "train", "--engine", "rllib", "--smoke",
             "--out", str(out), "--address", address, "--num-env-runners", "2", "--envs-per-runner", "1"],
            env=env, cwd=ROOT, capture_output=True, text=True, timeout=300)
        assert train.returncode == 0, train.stderr[-3000:]
        report = json.loads((out / "summary.json").read_text())
        placement = report["placement"]
        assert len(placement["nodes"]) == 2
        assert len(placement["env_runner_nodes"]) == 2
        assert set(placement["env_runner_nodes"]) == set(placement["nodes"])  # one runner per node
        assert report["throughput"]["iterations"] >= 2
        assert (out / "checkpoint" / "learner_group").is_dir()
    finally:
        if cluster.poll() is None:
            cluster.stdin.write("\n")
            cluster.stdin.flush()
            try:
                tail = cluster.communicate(timeout=60)[0]
            except subprocess.TimeoutExpired:
                cluster.kill()
                tail = cluster.communicate()[0]
        else:
            tail = cluster.stdout.read()
    assert "cluster down" in tail
    assert cluster.returncode == 0


@needs_netns
def test_docs_rllib_snippet_runs():
    import re

    text = (ROOT / "docs" / "rllib.md").read_text()
    (block,) = re.findall(r"```python\n(.*?)\n```", text, flags=re.S)
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    run = subprocess.run([sys.executable, "-c", block], env=env, cwd=ROOT, capture_output=True,
                         text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-3000:]
    assert "agent steps per robot index: {" in run.stdout
