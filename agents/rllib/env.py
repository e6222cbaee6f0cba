"""``TransportMultiAgentEnv``: the transport env as an RLlib ``MultiAgentEnv`` (new API stack).

RLlib's own ``ParallelPettingZooEnv`` wrapper works on this env with two faults, seen on
``transport_v0``: ``render()`` raises ``TypeError``, and ``possible_agents`` comes back as a
shuffled list. It also cannot change N between episodes. This adapter:

* keeps ``possible_agents`` ordered (``robot_0 .. robot_{max N - 1}``); each episode's
  ``agents`` are the first N of them;
* builds one observation and one action ``Box`` in ``__init__`` and maps every possible
  agent to those same objects (``observation_spaces``/``action_spaces``);
* draws each episode's ``TransportConfig`` from a ``ConfigSource`` (scenario, N range,
  duration, reward overrides, target speeds), so one run mixes N; a fixed config (one N)
  is the ``transport_config`` key;
* sets ``__all__`` in both ``terminateds`` and ``truncateds``: every robot ends at once in
  this env, so ``__all__`` equals each agent's flag, and a truncated step is never also
  terminated;
* returns, on the last step, the final observation and reward of every agent that was
  alive, which RLlib's new stack needs to close each agent's ``SingleAgentEpisode``;
* ``render()`` takes no argument and returns an RGB frame with
  ``render_mode="rgb_array"`` (None otherwise).

``env_config`` keys (all optional; RLlib passes an ``EnvContext``, a plain dict works):
    scenario, n_range, duration_s, reward, target_speed_range: ``ConfigSource`` fields;
    transport_config: a ``TransportConfig`` or its dict: every episode uses it;
    seed: used when RLlib does not seed the first reset;
    reward_scale: factor on the reward RLlib learns from (default 1);
    scale_observations: divide each observation field by ``OBS_SCALE`` (``agents.input_scale``:
        the SB3 engine's fixed scaling, kept inside its network; RLlib's default module has no
        such layer);
    render_mode: None or "rgb_array".

Episode seeds: the seed of a ``reset(seed=s)`` restarts the env's stream of episode seeds
at ``(s, worker_index)``; RLlib seeds only the first reset of each sub-env (with
``config.seed + worker_index + sub-env index``), so mixing in the worker index keeps the
streams of all sub-envs apart. Infos: each agent's info is the env's own, plus at the
episode's end the per-episode sums of the named reward terms (``episode_<term>``), N
(``n_robots``) and the episode's seed, all plain numbers.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from ray.rllib.env.multi_agent_env import MultiAgentEnv

from agents.config_source import ConfigSource
from agents.input_scale import divisors
from transport_env import task
from transport_env.config import TransportConfig
from transport_env.env import ACTION_FIELDS, TransportEnv
from transport_env.observation import OBS_FIELDS, observation_space
from transport_env.task import REWARD_TERMS
from transport_env.vector import episode_seed

SOURCE_KEYS = ("scenario", "n_range", "duration_s", "reward", "target_speed_range")

OBS_SCALE_KEY = "scale_observations"


def obs_scale() -> np.ndarray:
    """Divisors of the observation fields, in ``OBS_FIELDS`` order (``agents.input_scale``)."""
    return divisors(OBS_FIELDS)


def reward_terms(info: dict[str, Any]) -> dict[str, float]:
    """The named reward terms of one step's info, whichever layout the env uses: a nested
    ``reward_terms`` dict (v0), or flat ``reward_<term>`` keys (flat numeric infos)."""
    nested = info.get("reward_terms")
    if isinstance(nested, dict):
        return {name: float(nested[name]) for name in REWARD_TERMS if name in nested}
    prefix = task.REWARD_INFO_PREFIX
    return {name: float(info[prefix + name]) for name in REWARD_TERMS if prefix + name in info}


def termination_name(info: dict[str, Any]) -> str | None:
    """The termination reason of an info as a name, or None (truncated or running): the
    ``termination_reason`` string of v0, or the numeric ``termination_code`` of the flat
    infos (``task.termination_name``)."""
    reason = info.get("termination_reason")
    if isinstance(reason, str):
        return reason
    code = info.get("termination_code", reason)
    return None if code is None else task.termination_name(int(code))


class TransportMultiAgentEnv(MultiAgentEnv):
    """The transport env for RLlib: one ``TransportEnv`` per sub-env; see the module doc."""

    def __init__(self, config: dict[str, Any] | None = None):
        super().__init__()
        # RLlib's EnvContext is a dict with the runner's index as an attribute, which the
        # copy below would drop.
        self._worker_index = int(getattr(config, "worker_index", 0) or 0)
        config = dict(config or {})
        fixed = config.get("transport_config")
        if fixed is not None:
            fixed = fixed if isinstance(fixed, TransportConfig) else TransportConfig.from_dict(dict(fixed))
            self._fixed: TransportConfig | None = fixed
            max_n = fixed.n_robots
        else:
            self._fixed = None
            self.source = ConfigSource(**{k: config[k] for k in SOURCE_KEYS if k in config})
            max_n = self.source.max_robots
        self.reward_scale = float(config.get("reward_scale", 1.0))
        self._scale = obs_scale() if config.get(OBS_SCALE_KEY, False) else None
        self.render_mode = config.get("render_mode")
        self.possible_agents = [f"robot_{i}" for i in range(max_n)]
        self.agents: list[str] = []
        space = observation_space(self._fixed or TransportConfig())  # bounds do not depend on N
        if self._scale is not None:
            space = type(space)(space.low / self._scale, space.high / self._scale, dtype=np.float32)
        self._obs_space = space
        self._act_space = spaces.Box(-1.0, 1.0, (len(ACTION_FIELDS),), dtype=np.float32)
        self.observation_spaces = dict.fromkeys(self.possible_agents, self._obs_space)
        self.action_spaces = dict.fromkeys(self.possible_agents, self._act_space)
        self.env: TransportEnv | None = None
        self._env_config: TransportConfig | None = None
        self._stream_seed = int(config.get("seed", 0))
        self._episode = 0
        self._terms = dict.fromkeys(REWARD_TERMS, 0.0)
        self._episode_seed = 0

    # ------------------------------------------------------------------ RLlib API
    def get_observation_space(self, agent_id: str):
        return self._obs_space

    def get_action_space(self, agent_id: str):
        return self._act_space

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._stream_seed = int(np.random.SeedSequence([int(seed), self._worker_index])
                                    .generate_state(1)[0])
            self._episode = 0
        self._episode_seed = episode_seed(self._stream_seed, self._episode)
        self._episode += 1
        config = self._fixed or self.source(self._episode_seed)
        if config != self._env_config:  # rebuild the MuJoCo model only when the config changes
            if self.env is not None:
                self.env.close()
            self.env = TransportEnv(config, render_mode=self.render_mode)
            self._env_config = config
        obs, infos = self.env.reset(seed=self._episode_seed)
        self.agents = list(self.env.agents)
        self._terms = dict.fromkeys(REWARD_TERMS, 0.0)
        return self._obs(obs), {a: dict(infos[a]) for a in self.agents}

    def step(self, action_dict: dict[str, Any]):
        obs, rewards, terms, truncs, infos = self.env.step(action_dict)
        first = next(iter(rewards))
        for name, value in reward_terms(infos[first]).items():
            self._terms[name] += value
        terminated, truncated = bool(terms[first]), bool(truncs[first])
        infos = {a: dict(infos[a]) for a in rewards}
        if terminated or truncated:
            end = {f"episode_{name}": v for name, v in self._terms.items()}
            end.update(n_robots=len(rewards), episode_seed=self._episode_seed)
            for info in infos.values():
                info.update(end)
        self.agents = list(self.env.agents)
        scale = self.reward_scale
        terminateds = {a: bool(terms[a]) for a in rewards}
        truncateds = {a: bool(truncs[a]) for a in rewards}
        terminateds["__all__"] = terminated
        truncateds["__all__"] = truncated and not terminated
        return (self._obs(obs), {a: float(r) * scale for a, r in rewards.items()}, terminateds,
                truncateds, infos)

    def render(self):
        return None if self.env is None else self.env.render()

    def close(self) -> None:
        if self.env is not None:
            self.env.close()

    # ------------------------------------------------------------------ helpers
    def _obs(self, obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        if self._scale is None:
            return obs
        return {a: (o / self._scale).astype(np.float32) for a, o in obs.items()}
