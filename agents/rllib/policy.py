"""``RLlibPolicy``: a shared RLlib RLModule as a ``transport_env.Policy`` (``rllib:PATH``).

``PATH`` is a checkpoint folder written by ``transport train --engine rllib`` (an
``Algorithm.save_to_path`` folder: ``DIR/checkpoint`` or ``DIR/checkpoints/rllib_<T>_steps``),
or the folder of the module itself inside one
(``.../learner_group/learner/rl_module/shared``). The module is loaded with
``RLModule.from_checkpoint``, without starting Ray. Every robot runs it on its own
observation, all robots in one batch; the action is the deterministic one of the module's
action distribution (the Gaussian's mean), clipped to [-1, 1] as the env would. The
observation scaling the run trained with is read from ``transport_rllib.json`` beside the
checkpoint.
"""

from __future__ import annotations

import functools
import json
from pathlib import Path

import numpy as np
import torch as th

from agents.rllib.env import OBS_SCALE_KEY, obs_scale
from transport_env.env import TransportEnv
from transport_env.errors import ConfigError

MODULE_ID = "shared"
"""The one RLModule every robot maps to (``agents.rllib.train.policy_mapping``)."""

MODULE_PATH = Path("learner_group", "learner", "rl_module", MODULE_ID)
META_FILE = "transport_rllib.json"


def _module_dir(path: Path) -> tuple[Path, Path | None]:
    """(module folder, metadata file or None) for a checkpoint or module folder."""
    if (path / MODULE_PATH).is_dir():
        return path / MODULE_PATH, path / META_FILE
    for parent in (path, *path.parents):  # a module folder inside an algorithm checkpoint
        if (parent / MODULE_PATH).resolve() == path.resolve():
            return path, parent / META_FILE
    if (path / "module_state.pt").is_file() or (path / "module_state.pkl").is_file():
        return path, None
    raise ConfigError(f"rllib: {str(path)!r} is not an RLlib checkpoint of `transport train --engine "
                      f"rllib` (no {MODULE_PATH} in it)")


@functools.lru_cache(maxsize=8)
def _load(path: str, mtime_ns: int):
    from ray.rllib.core.rl_module.rl_module import RLModule

    module_dir, meta_file = _module_dir(Path(path))
    module = RLModule.from_checkpoint(module_dir)
    meta = json.loads(meta_file.read_text()) if meta_file is not None and meta_file.is_file() else {}
    return module, bool(meta.get(OBS_SCALE_KEY, False))


def load_module(path: str | Path):
    """(RLModule, scale_observations) of the checkpoint at ``path``, cached by mtime."""
    p = Path(path)
    if not p.is_dir():
        raise ConfigError(f"rllib: no checkpoint folder at {str(path)!r}")
    p = p.resolve()
    return _load(str(p), p.stat().st_mtime_ns)


class RLlibPolicy:
    """Deterministic actions of one shared RLlib RLModule for every agent."""

    def __init__(self, module, scale_observations: bool = False):
        self.module = module
        self._scale = obs_scale() if scale_observations else None
        self._dist_cls = module.get_inference_action_dist_cls()

    @classmethod
    def for_env(cls, env: TransportEnv, path: str | None = None) -> RLlibPolicy:
        if path is None:
            raise ConfigError("the rllib policy needs a checkpoint folder: rllib:PATH, e.g. "
                              "rllib:runs/rllib/checkpoint")
        module, scale = load_module(path)
        policy = cls(module, scale)
        want = env.observation_space(env.possible_agents[0]).shape
        if module.observation_space is not None and module.observation_space.shape != want:
            raise ConfigError(f"rllib module {path!r} takes observations of shape "
                              f"{module.observation_space.shape}, the env gives {want}")
        return policy

    def reset(self, seed: int | None = None) -> None:
        """Nothing to reset: the module is deterministic and memoryless."""

    def act(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        agents = list(observations)
        batch = np.stack([observations[a] for a in agents]).astype(np.float32, copy=False)
        if self._scale is not None:
            batch = batch / self._scale
        with th.no_grad():
            out = self.module.forward_inference({"obs": th.from_numpy(batch)})
            dist = self._dist_cls.from_logits(out["action_dist_inputs"]).to_deterministic()
            actions = dist.sample().numpy()
        actions = np.clip(actions, -1.0, 1.0).astype(np.float32, copy=False)
        return {a: actions[i] for i, a in enumerate(agents)}
