"""``transport_v3`` as a BenchMARL task: ``TransportTask.TRANSPORT_V3`` (docs/frameworks.md).

    from benchmarl.algorithms import MappoConfig
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models.mlp import MlpConfig
    from transport_env.wrappers.benchmarl import TransportTask

    task = TransportTask.TRANSPORT_V3.get_from_yaml()      # conf/transport_v3.yaml
    Experiment(task=task, algorithm_config=MappoConfig.get_from_yaml(),
               model_config=MlpConfig.get_from_yaml(), seed=0,
               config=ExperimentConfig.get_from_yaml()).run()

The task's config is the keyword arguments of ``transport_env.parallel_env`` (``TransportConfig``
fields plus ``max_cycles``); ``get_task(config={...})`` takes them directly. The env reaches
BenchMARL through TorchRL's ``PettingZooWrapper``, one group ``robot`` of N agents with
continuous actions, the global ``state()`` for centralised critics (MAPPO), and the per-agent
infos (reward terms, termination code) under ``("robot", "info")``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from benchmarl.environments import PettingZooClass, Task, task_config_registry
from torchrl.envs import EnvBase
from torchrl.envs.libs.pettingzoo import PettingZooWrapper

import transport_env

CONFIG_YAML = Path(__file__).with_name("conf") / "transport_v3.yaml"
"""The task's default config."""


class TransportTaskClass(PettingZooClass):
    """The BenchMARL ``TaskClass`` of ``transport_v3``; the specs are PettingZooClass's."""

    def get_env_fun(self, num_envs: int, continuous_actions: bool, seed: int | None, device: Any):
        fields = dict(self.config)
        return lambda: PettingZooWrapper(env=transport_env.parallel_env(**fields), return_state=True,
                                         use_mask=False, seed=seed, device=device)

    def supports_continuous_actions(self) -> bool:
        return True

    def supports_discrete_actions(self) -> bool:
        return False

    def has_state(self) -> bool:
        return True

    def has_render(self, env: EnvBase) -> bool:
        return False  # frames are there (render_mode="rgb_array"), but cost a GL context per env

    def max_steps(self, env: EnvBase) -> int:
        fields = dict(self.config)
        max_cycles = fields.pop("max_cycles", None)
        return max_cycles if max_cycles is not None else transport_env.TransportConfig(**fields).max_steps

    @staticmethod
    def env_name() -> str:
        return "transport"


class TransportTask(Task):
    """BenchMARL's enum of this env's tasks."""

    TRANSPORT_V3 = None

    @staticmethod
    def associated_class():
        return TransportTaskClass

    def get_from_yaml(self, path: str | None = None) -> TransportTaskClass:
        """The task with the config in ``path`` (default: ``CONFIG_YAML``), checked by building
        a ``TransportConfig`` from it (a bad key raises ``ConfigError`` naming it)."""
        import yaml

        config = yaml.safe_load(Path(path or CONFIG_YAML).read_text()) or {}
        config.pop("defaults", None)
        transport_env.parallel_env(**config)  # validates every field now, not in a worker
        return self.get_task(config=config)


# BenchMARL's registry of "environment/task" names, which its Hydra entry point reads.
task_config_registry.setdefault("transport/transport_v3", TransportTask.TRANSPORT_V3)
