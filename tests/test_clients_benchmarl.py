"""BenchMARL as a client: ``transport_v3`` as a task, MAPPO run to completion on a tiny budget."""

import json

import pytest

pytest.importorskip("benchmarl", reason="BenchMARL is not installed (pip install -e '.[clients]')")

from benchmarl.algorithms import MappoConfig  # noqa: E402
from benchmarl.environments import task_config_registry  # noqa: E402
from benchmarl.experiment import Experiment, ExperimentConfig  # noqa: E402
from benchmarl.models.mlp import MlpConfig  # noqa: E402

from transport_env import REWARD_TERMS, ConfigError  # noqa: E402
from transport_env.wrappers.benchmarl import TransportTask  # noqa: E402


def tiny_budget(folder) -> ExperimentConfig:
    """BenchMARL's default experiment, cut to two 100-frame iterations and one evaluation."""
    config = ExperimentConfig.get_from_yaml()
    config.max_n_iters = 2
    config.max_n_frames = None
    config.on_policy_collected_frames_per_batch = 100
    config.on_policy_n_envs_per_worker = 1
    config.on_policy_n_minibatch_iters = 1
    config.on_policy_minibatch_size = 50
    config.evaluation_interval = 200  # once, after the second iteration
    config.evaluation_episodes = 1
    config.render = False
    config.loggers = ["csv"]
    config.save_folder = str(folder)
    return config


def test_task_is_registered_and_loads_its_yaml():
    assert task_config_registry["transport/transport_v3"] is TransportTask.TRANSPORT_V3
    task = TransportTask.TRANSPORT_V3.get_from_yaml()
    assert task.config == {"n_robots": 4, "max_cycles": 500}
    assert task.max_steps(None) == 500
    env = task.get_env_fun(num_envs=1, continuous_actions=True, seed=0, device="cpu")()
    assert task.group_map(env) == {"robot": [f"robot_{i}" for i in range(4)]}
    assert task.state_spec(env)["state"].shape == (31,)


def test_bad_task_config_is_refused_by_name(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("n_robots: 4\npayload_colour: red\n")
    with pytest.raises(ConfigError, match="payload_colour"):
        TransportTask.TRANSPORT_V3.get_from_yaml(str(path))


def test_mappo_runs_to_completion_on_a_tiny_budget(tmp_path):
    task = TransportTask.TRANSPORT_V3.get_task(config={"n_robots": 4, "max_cycles": 50})
    experiment = Experiment(task=task, algorithm_config=MappoConfig.get_from_yaml(),
                            model_config=MlpConfig.get_from_yaml(), seed=0, config=tiny_budget(tmp_path))
    experiment.run()
    assert experiment.n_iters_performed == 2 and experiment.total_frames == 200
    # The evaluation JSON (marl-eval's format, which BenchMARL's reports read) was written.
    (report,) = tmp_path.rglob("*.json")
    run = json.loads(report.read_text())["transport"]["transport_v3"]["mappo"]["seed_0"]
    assert len(run["absolute_metrics"]["return"]) == 1
    # The per-agent infos reach BenchMARL's logs as they are: one series per reward term.
    logged = {p.stem for p in tmp_path.rglob("collection_robot_info_*.csv")}
    assert logged == {f"collection_robot_info_reward_{t}" for t in REWARD_TERMS} | {
        "collection_robot_info_termination_code"}
