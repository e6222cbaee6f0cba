"""Env copies as fixed-size rows of agent slots, and the worker process that steps them.

This module is the part of the vectorised env that runs inside worker processes, so it
imports neither stable-baselines3 nor torch: a worker holds MuJoCo and numpy only.

* ``ConfigSource`` maps an episode seed to the ``TransportConfig`` of that episode (a
  fixed scenario, a suite, or ``random_config`` over an N range). It is a frozen
  dataclass of plain values, so it pickles to ``spawn``/``forkserver`` workers.
* ``EnvCopy`` is one ``TransportEnv`` seen as ``max_robots`` slots. Its episode ``j``
  uses seed ``episode_seed(copy_seed, j)`` for both the config draw and
  ``env.reset(seed=...)``; the ``TransportEnv`` is rebuilt only when the config changes.
  Slots ``>= N`` are padding (see ``agents.vec_env`` for the convention). Its first
  episode after a seed may be cut short (``first_fraction``) to stagger the copies.
* ``CopyGroup`` is the copies one process owns; ``dispatch`` runs one command on it,
  ``worker`` is the process loop. The in-process mode calls the same ``dispatch``, so
  both modes execute identical code.
"""

from __future__ import annotations

import dataclasses
import functools
import numbers
import time
import traceback
from dataclasses import dataclass
from typing import Any

import numpy as np

from agents.memory import MemorySpec, VelocityErrorMemory, memory_space, obs_dim
from transport_env.benchmark.scenarios import Scenario, get_scenario, random_config
from transport_env.config import MAX_ROBOTS, MAX_TARGET_SPEED, MIN_ROBOTS, RewardWeights, TransportConfig
from transport_env.env import TransportEnv
from transport_env.errors import ConfigError, check_above, check_positive
from transport_env.task import REWARD_TERMS, info_reward_terms
from transport_env.vector import episode_seed  # noqa: F401 (re-exported: the one definition)

RANDOM = "random"
"""``ConfigSource.scenario`` value for ``scenarios.random_config`` over ``n_range`` (the
suites' payload randomisation with a chosen N range)."""

TARGET_SPEED_STREAM = 7
"""Second entropy word of the target-speed draw's generator: a stream of its own, so that
drawing the speed leaves every draw of the scenario itself unchanged."""


@functools.cache
def _scenario(name: str) -> Scenario:
    # Cached so a JSON scenario file is read once per process, not once per episode.
    return get_scenario(name)


@dataclass(frozen=True)
class ConfigSource:
    """Where each training episode's ``TransportConfig`` comes from.

    Attributes:
        scenario: ``"random"``: ``scenarios.random_config(seed, n_range, duration_s)``,
            every payload, heading and N in ``n_range`` drawn from the seed; otherwise a
            registered scenario or suite name (``transport scenarios``) or a JSON file,
            whose N must lie in ``n_range``.
        n_range: (min N, max N), inclusive. ``max_robots = n_range[1]`` slots per copy.
        duration_s: episode length override, s; None keeps the scenario's own.
        reward: ``RewardWeights`` fields to override in every episode, as (name, value)
            pairs (a dict is accepted and stored as sorted pairs, to stay immutable).
            The evaluation metrics do not depend on the reward, so training may shape it.
        target_speed_range: (low, high) m/s: every episode's target speed drawn uniformly
            from it (within (0, 0.5]), seeded by the episode seed (None: the scenario's own; the random
            scenarios all use 0.2 m/s). Not for scenarios with a schedule of legs.
    """

    scenario: str = RANDOM
    n_range: tuple[int, int] = (2, 8)
    duration_s: float | None = 20.0
    reward: tuple[tuple[str, float], ...] = ()
    target_speed_range: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        allowed = (f"n_range (transport train --robots MIN-MAX) must be two integers with "
                   f"{MIN_ROBOTS} <= min <= max <= {MAX_ROBOTS}, got {self.n_range!r}")
        pair = isinstance(self.n_range, (tuple, list)) and len(self.n_range) == 2
        if not pair or not all(isinstance(v, numbers.Integral) and not isinstance(v, bool)
                               for v in self.n_range):
            raise ConfigError(allowed)
        lo, hi = self.n_range
        if not (MIN_ROBOTS <= lo <= hi <= MAX_ROBOTS):
            raise ConfigError(allowed)
        object.__setattr__(self, "n_range", (int(lo), int(hi)))
        if self.duration_s is not None:
            check_positive("duration_s (s, or None for the scenario's own)", self.duration_s)
        pairs = self.reward.items() if isinstance(self.reward, dict) else self.reward
        try:
            object.__setattr__(self, "reward", tuple(sorted((str(k), float(v)) for k, v in pairs)))
        except (TypeError, ValueError):
            raise ConfigError(f"reward must be an object of RewardWeights fields (or [name, value] "
                              f"pairs), got {self.reward!r}") from None
        try:
            self._weights(RewardWeights())
        except TypeError as exc:
            raise ConfigError(f"reward overrides must be RewardWeights fields: {exc}") from None
        if self.scenario != RANDOM:
            _scenario(self.scenario)  # fail early on an unknown name
        if self.target_speed_range is not None:
            if not isinstance(self.target_speed_range, (tuple, list)) or len(self.target_speed_range) != 2:
                raise ConfigError(f"target_speed_range must be (low, high), got {self.target_speed_range!r}")
            low, high = (check_above("target_speed_range", v, 0.0, MAX_TARGET_SPEED)  # as target_speed
                         for v in self.target_speed_range)
            if low > high:
                raise ConfigError(f"target_speed_range must be (low, high) with low <= high, got "
                                  f"{self.target_speed_range}")
            object.__setattr__(self, "target_speed_range", (low, high))
            if self.scenario != RANDOM and _scenario(self.scenario).config(0).schedule:
                self._refuse_schedule()  # here, not at a worker's first reset

    def _refuse_schedule(self) -> None:
        raise ConfigError(f"target_speed_range cannot apply to {self.scenario!r}: its episodes "
                          "follow a schedule of legs")

    def _weights(self, base: RewardWeights) -> RewardWeights:
        return dataclasses.replace(base, **dict(self.reward)) if self.reward else base

    @property
    def max_robots(self) -> int:
        return self.n_range[1]

    def __call__(self, seed: int) -> TransportConfig:
        if self.scenario == RANDOM:
            config = random_config(seed, self.n_range, 40.0 if self.duration_s is None else self.duration_s)
        else:
            config = _scenario(self.scenario).config(seed)
            if self.duration_s is not None:
                config = config.replace(duration_s=self.duration_s)
            if not self.n_range[0] <= config.n_robots <= self.n_range[1]:
                raise ConfigError(f"scenario {self.scenario!r} drew n_robots={config.n_robots} for "
                                  f"seed {seed}, outside n_range={self.n_range}; widen n_range")
        if self.target_speed_range is not None:
            if config.schedule:
                self._refuse_schedule()
            # A stream of its own, so the draw leaves the scenario's own draws unchanged.
            speed = np.random.default_rng([seed, TARGET_SPEED_STREAM]).uniform(*self.target_speed_range)
            config = config.replace(target_speed=float(speed))
        return config.replace(reward=self._weights(config.reward)) if self.reward else config


@dataclass(frozen=True)
class EpisodeEnd:
    """What a copy reports when its episode ends (the step's info on its slots).

    Attributes:
        terminal_observation: (N, 7) observations of the last step, before the reset.
        truncated: ended by the time limit and not by a termination.
        episode_return: sum of the team reward.
        length: control steps.
        reward_terms: per-episode sums of the named reward terms (they add up to
            ``episode_return``).
        n_robots: N of the episode.
        termination_reason: the env's reason, None if truncated.
        seed: the episode's seed.
    """

    terminal_observation: np.ndarray
    truncated: bool
    episode_return: float
    length: int
    reward_terms: dict[str, float]
    n_robots: int
    termination_reason: str | None
    seed: int


class EnvCopy:
    """One ``TransportEnv`` as ``max_robots`` slots; slots ``>= N`` are padding."""

    render_mode = None  # SB3's VecEnv asks every env for it

    def __init__(self, source: ConfigSource, copy_seed: int, first_fraction: float = 1.0,
                 memory: MemorySpec | None = None):
        self.source = source
        self.first_fraction = first_fraction  # of the first episode's duration, after each seed()
        self.max_robots = source.max_robots
        self.env: TransportEnv | None = None
        self.config: TransportConfig | None = None
        self.physics_s = 0.0  # wall time inside TransportEnv.step/reset
        self.builds = 0
        self.memory_spec = memory
        self.memory = None if memory is None else VelocityErrorMemory(memory, self.max_robots)
        self._obs = np.zeros((self.max_robots, obs_dim(memory)), dtype=np.float32)
        self.seed(copy_seed)
        # Build the first episode's env now so the spaces are known before any reset.
        self._use_config(self._episode(0)[1])

    @property
    def n_robots(self) -> int:
        return self.config.n_robots

    def seed(self, copy_seed: int) -> None:
        """Restart the copy's episode-seed stream at ``copy_seed`` (takes effect at reset)."""
        self.copy_seed = int(copy_seed)
        self.episode = 0

    def reset(self) -> np.ndarray:
        """Start the next episode; (max_robots, 7) observations, zeros on padding."""
        seed, config = self._episode(self.episode)
        self._use_config(config)
        self.episode += 1
        start = time.perf_counter()
        obs, _ = self.env.reset(seed=seed)
        self.physics_s += time.perf_counter() - start
        self._seed_now = seed
        self._return = 0.0
        self._length = 0
        self._terms = dict.fromkeys(REWARD_TERMS, 0.0)
        if self.memory is not None:
            self.memory.reset(len(obs))
        return self._fill(self._observe(obs))

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, float, bool, EpisodeEnd | None]:
        """Step with (max_robots, 3) actions; rows of padded slots are ignored.

        Returns the (max_robots, 7) observations (the next episode's first ones if this
        step ended the episode), the team reward, whether the episode ended, and its
        ``EpisodeEnd`` if it did.
        """
        env = self.env
        agents = env.possible_agents
        start = time.perf_counter()
        obs, rewards, terms, truncs, infos = env.step(dict(zip(agents, actions, strict=False)))
        self.physics_s += time.perf_counter() - start
        first = agents[0]  # all agents share the reward and end together
        reward = float(rewards[first])
        self._return += reward
        self._length += 1
        for name, value in info_reward_terms(infos[first]).items():
            self._terms[name] += value
        terminated, truncated = terms[first], truncs[first]
        if not (terminated or truncated):
            return self._fill(self._observe(obs)), reward, False, None
        end = EpisodeEnd(
            terminal_observation=self._observe(obs),
            truncated=bool(truncated and not terminated),
            episode_return=self._return,
            length=self._length,
            reward_terms=dict(self._terms),
            n_robots=len(agents),
            termination_reason=env.termination_reason,
            seed=self._seed_now,
        )
        return self.reset(), reward, True, end

    def _episode(self, j: int) -> tuple[int, TransportConfig]:
        """Seed and config of episode ``j`` since the last ``seed()``."""
        seed = episode_seed(self.copy_seed, j)
        config = self.source(seed)
        if j == 0 and self.first_fraction < 1.0:
            duration = max(config.control_dt, self.first_fraction * config.duration_s)
            config = config.replace(duration_s=duration)
        return seed, config

    def _use_config(self, config: TransportConfig) -> None:
        # A fixed scenario repeats its config, a suite draws a new one (new payload, N):
        # rebuilding costs ~5 ms against ~0.5 s of stepping a 20 s episode.
        if config == self.config:
            return
        if self.env is not None:
            self.env.close()
        if self.memory_spec is not None:
            self.memory_spec.check_control_dt(config.control_dt)
        self.env = TransportEnv(config)
        self.config = config
        self.builds += 1

    def _observe(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """(N, width) float32: the robots' observations, each advanced through the memory."""
        real = np.stack(list(obs.values())).astype(np.float32)
        return real if self.memory is None else self.memory.augment(real)

    def _fill(self, real: np.ndarray) -> np.ndarray:
        self._obs[:] = 0.0
        self._obs[: len(real)] = real
        return self._obs.copy()


class CopyGroup:
    """The env copies one process owns, stepped in order."""

    def __init__(self, source: ConfigSource, copy_seeds: list[int], first_fractions: list[float],
                 memory: MemorySpec | None = None):
        self.copies = [EnvCopy(source, s, f, memory)
                       for s, f in zip(copy_seeds, first_fractions, strict=True)]

    def seed(self, copy_seeds: list[int]) -> None:
        for copy, s in zip(self.copies, copy_seeds, strict=True):
            copy.seed(s)

    def reset(self) -> tuple[np.ndarray, np.ndarray]:
        """Stacked (n_copies, max_robots, 7) first observations and each copy's N."""
        return np.stack([c.reset() for c in self.copies]), self.n_robots()

    def step(self, actions: np.ndarray):
        """(n_copies, max_robots, 3) actions -> obs, rewards, n_stepped, n_next, ends.

        ``n_stepped`` is the N of the episode each copy just stepped (its padding starts
        there), ``n_next`` the N of the episode its returned observations belong to.
        ``ends`` lists (local copy index, EpisodeEnd) only for copies whose episode
        ended, so the common step sends no per-slot info through the pipe.
        """
        obs, rewards, n_stepped, ends = [], [], [], []
        for i, (copy, act) in enumerate(zip(self.copies, actions, strict=True)):
            n_stepped.append(copy.n_robots)
            o, r, done, end = copy.step(act)
            obs.append(o)
            rewards.append(r)
            if done:
                ends.append((i, end))
        return (np.stack(obs), np.asarray(rewards, dtype=np.float32), np.asarray(n_stepped),
                self.n_robots(), ends)

    def spaces(self):
        env = self.copies[0].env
        agent = env.possible_agents[0]
        return memory_space(env.observation_space(agent), self.copies[0].memory_spec), env.action_space(agent)

    def n_robots(self) -> np.ndarray:
        return np.asarray([c.n_robots for c in self.copies])

    def stats(self) -> dict[str, float]:
        return {"physics_s": sum(c.physics_s for c in self.copies),
                "builds": sum(c.builds for c in self.copies)}

    def _target(self, i: int, name: str) -> Any:
        # Attributes of the copy itself first (render_mode, n_robots, config), then its env.
        copy = self.copies[i]
        return copy if hasattr(copy, name) else copy.env

    def get_attr(self, name: str, indices: list[int]) -> list:
        return [getattr(self._target(i, name), name) for i in indices]

    def env_method(self, name: str, args: tuple, kwargs: dict, indices: list[int]) -> list:
        return [getattr(self._target(i, name), name)(*args, **kwargs) for i in indices]


def dispatch(group: CopyGroup, cmd: str, data: Any) -> Any:
    """Run one command on ``group``; shared by the worker loop and the in-process mode."""
    if cmd == "step":
        return group.step(data)
    if cmd == "reset":
        if data is not None:
            group.seed(data)
        return group.reset()
    if cmd in ("get_attr", "env_method"):
        return getattr(group, cmd)(*data)
    if cmd in ("spaces", "stats"):
        return getattr(group, cmd)()
    raise RuntimeError(f"unknown command {cmd!r}")  # a bug in the parent, not user input


def worker(remote, parent_remote, source: ConfigSource, copy_seeds: list[int],
           first_fractions: list[float], memory: MemorySpec | None = None) -> None:
    """Process loop: build the copies, then answer (cmd, data) with (ok, result).

    An exception is sent back as (False, traceback text) so the parent raises it with
    the worker's stack instead of dying on a closed pipe.
    """
    parent_remote.close()
    try:
        group = CopyGroup(source, copy_seeds, first_fractions, memory)
        remote.send((True, None))
    except Exception:
        remote.send((False, traceback.format_exc()))
        return
    while True:
        try:
            cmd, data = remote.recv()
        except (EOFError, KeyboardInterrupt):
            break
        if cmd == "close":
            remote.close()
            break
        try:
            remote.send((True, dispatch(group, cmd, data)))
        except Exception:
            remote.send((False, traceback.format_exc()))
