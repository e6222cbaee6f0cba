"""``PPOPolicy``: a saved SB3 PPO model as a ``transport_env.Policy`` (``ppo:PATH``; ``ppo``
alone is the shipped model, ``DEFAULT_MODEL``).

Every robot runs the same network on its own observation; ``act`` stacks all agents'
observations into one batch and makes one deterministic ``predict`` call. The
observation is local and fixed-size, so a model trained at one N runs at any other. A
model trained with memory (``agents.memory``; its policy kwargs carry the ``MemorySpec``)
gets each robot's velocity-error integrals appended, built here exactly as in training.
A model trained with the team critic (``agents.sb3.networks.TeamCriticPolicy``) takes the
critic's columns after those; its actor never reads them, so they are passed as zeros.
"""

from __future__ import annotations

import functools
import json
import pickle
import zipfile
import zlib
from pathlib import Path

import numpy as np
from stable_baselines3 import PPO

from agents.critic_features import CRITIC_FIELDS
from agents.memory import MemorySpec, VelocityErrorMemory, memory_space, recorded_memory
from agents.sb3 import networks  # noqa: F401  (imported for its alias: zips pickled under agents.networks load)
from transport_env.env import TransportEnv
from transport_env.errors import ConfigError

DEFAULT_MODEL = Path(__file__).resolve().parents[1] / "models" / "ppo.zip"
"""The shipped model, which the spec ``ppo`` alone loads (its recipe: agents/recipes/ppo/)."""

SB3_MEMBERS = ("data", "policy.pth")
"""Members every zip saved by stable-baselines3's ``save`` has: the JSON of the model's
attributes and the policy's state dict."""


def check_model_zip(path: str | Path) -> None:
    """Refuse, naming the file, what is not a readable SB3 model: not a zip, a truncated or
    corrupt zip (CRC), a zip of another kind (no SB3 members), or unreadable model data."""
    try:
        with zipfile.ZipFile(path) as archive:
            missing = [m for m in SB3_MEMBERS if m not in archive.namelist()]
            bad = None if missing else archive.testzip()
            data = None if missing or bad else archive.read("data")
    except (zipfile.BadZipFile, zlib.error, EOFError, OSError) as exc:
        raise ConfigError(f"{path}: not a readable model zip (truncated or corrupt?): {exc}") from None
    if missing:  # a truncated model can open as the zip nested in its policy.pth
        raise ConfigError(f"{path}: a zip, but not a whole model saved by stable-baselines3 (no "
                          f"{missing}: truncated, or another kind of zip); ppo:PATH needs a .zip "
                          "written by transport train")
    if bad is not None:
        raise ConfigError(f"{path}: corrupt model zip: member {bad!r} fails its CRC check")
    try:
        json.loads(data)
    except (ValueError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: the model zip's data member is not valid JSON: {exc}") from None


@functools.lru_cache(maxsize=8)
def _load(path: str, mtime_ns: int) -> PPO:
    # Keyed by mtime too: an evaluation calls for_env once per episode, and a checkpoint
    # overwritten in place must be read again.
    check_model_zip(path)
    try:
        return PPO.load(path, device="cpu")
    except (KeyError, ValueError, TypeError, RuntimeError, EOFError, pickle.UnpicklingError) as exc:
        raise ConfigError(f"{path}: cannot load the PPO model: {type(exc).__name__}: {exc}") from exc


def load_model(path: str | Path) -> PPO:
    """The PPO model saved at ``path`` (a .zip from ``transport train``), cached."""
    p = Path(path)
    if not p.exists() and p.with_suffix(".zip").exists():
        p = p.with_suffix(".zip")
    if not p.is_file():
        raise ConfigError(f"ppo: no model file at {str(path)!r}")
    p = p.resolve()
    return _load(str(p), p.stat().st_mtime_ns)


def model_memory(model: PPO) -> MemorySpec | None:
    """The ``MemorySpec`` a model was trained with, or None for a memoryless one."""
    return recorded_memory(model.policy_kwargs)


def critic_columns(model: PPO) -> int:
    """How many critic-only columns follow a model's observation and memory (0 unless it
    was trained with ``critic: team``)."""
    team = model.policy_kwargs.get("features_extractor_kwargs", {}).get("critic", False)
    return len(CRITIC_FIELDS) if team else 0


class PPOPolicy:
    """Deterministic actions of a shared SB3 PPO policy for every agent."""

    def __init__(self, model: PPO):
        self.model = model
        self.memory_spec = model_memory(model)
        self.critic_columns = critic_columns(model)
        self._memory: VelocityErrorMemory | None = None
        self._memory_agents: list[str] = []  # the agent of each row of _memory.state

    @classmethod
    def for_env(cls, env: TransportEnv, path: str | None = None) -> PPOPolicy:
        if path is None:
            path = DEFAULT_MODEL
        model = load_model(path)
        if model.policy_kwargs.get("features_extractor_kwargs", {}).get("residual") is not None:
            raise ConfigError(f"ppo: {path} is a residual model (its actions correct the adaptive "
                              "controller's); load it with residual:PATH")
        policy = cls(model)
        agent = env.possible_agents[0]
        expected = memory_space(env.observation_space(agent), policy.memory_spec).shape
        expected = (expected[0] + policy.critic_columns,)
        if model.observation_space.shape != expected:
            raise ConfigError(f"ppo model {path!r} takes observations of shape "
                              f"{model.observation_space.shape}, the env gives {expected}")
        if policy.memory_spec is not None:
            policy.memory_spec.check_control_dt(env.config.control_dt)
        return policy

    def reset(self, seed: int | None = None) -> None:
        """Forget the memory (the policy is deterministic)."""
        self._memory = None
        self._memory_agents = []

    def act(self, observations: dict[str, np.ndarray],
            extra: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """Every agent's action; ``extra`` (one row per agent) is appended to the input after
        the memory (``agents.residual`` passes the adaptive law's actions)."""
        agents = list(observations)
        batch = np.stack([observations[a] for a in agents]).astype(np.float32, copy=False)
        if self.memory_spec is not None:
            batch = self._augment(agents, batch)
        if extra is not None:
            batch = np.concatenate([batch, np.asarray(extra, dtype=np.float32)], axis=1)
        if self.critic_columns:  # read by the value network only, which acting never runs
            batch = np.concatenate([batch, np.zeros((len(agents), self.critic_columns), np.float32)], axis=1)
        # predict clips to the action space, as the env would.
        actions, _ = self.model.predict(batch, deterministic=True)
        actions = actions.astype(np.float32, copy=False)
        return {a: actions[i] for i, a in enumerate(agents)}

    def _augment(self, agents: list[str], batch: np.ndarray) -> np.ndarray:
        if agents != self._memory_agents:
            # A new episode, or agents in another order: carry each agent's integrals over.
            fresh = VelocityErrorMemory(self.memory_spec, len(agents))
            if self._memory is not None:
                row = {a: i for i, a in enumerate(self._memory_agents)}
                for j, a in enumerate(agents):
                    if a in row:
                        fresh.state[j] = self._memory.state[row[a]]
            self._memory, self._memory_agents = fresh, list(agents)
        return self._memory.augment(batch)
