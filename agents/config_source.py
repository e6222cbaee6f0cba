"""``ConfigSource``: where each training episode's ``TransportConfig`` comes from.

It maps an episode seed to the config of that episode: a fixed scenario, a suite, or
``random_config`` over an N range, with optional duration, reward and target-speed
overrides. ``agents.sb3.vec_env`` (through ``transport_env.vector``) and
``agents.rllib.env`` draw their episodes from it. It is a frozen dataclass of plain
values, so it compares by value and pickles.
"""

from __future__ import annotations

import dataclasses
import functools
import numbers
from dataclasses import dataclass

import numpy as np

from transport_env.benchmark.scenarios import Scenario, get_scenario, random_config
from transport_env.config import MAX_ROBOTS, MAX_TARGET_SPEED, MIN_ROBOTS, RewardWeights, TransportConfig
from transport_env.errors import ConfigError, check_above, check_positive, check_range
from transport_env.robot import MAX_ROLLING_RESISTANCE
from transport_env.vector import episode_seed  # noqa: F401 (re-exported: the one definition)

RANDOM = "random"
"""``ConfigSource.scenario`` value for ``scenarios.random_config`` over ``n_range`` (the
suites' payload randomisation with a chosen N range)."""

TARGET_SPEED_STREAM = 7
"""Second entropy word of the target-speed draw's generator: a stream of its own, so that
drawing the speed leaves every draw of the scenario itself unchanged."""

ROLLING_STREAM = 11
"""Second entropy word of the rolling-resistance draw's generator (as ``TARGET_SPEED_STREAM``)."""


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
        rolling_resistance: (share, max C_rr): that share of the episodes gets wheels with
            a rolling-resistance coefficient drawn uniformly from (0, max C_rr], seeded by
            the episode seed (None: the scenario's own wheels). ``mass-change`` uses 0.1.
    """

    scenario: str = RANDOM
    n_range: tuple[int, int] = (2, 8)
    duration_s: float | None = 20.0
    reward: tuple[tuple[str, float], ...] = ()
    target_speed_range: tuple[float, float] | None = None
    rolling_resistance: tuple[float, float] | None = None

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
                self._refuse_schedule()  # here, not at the first episode's draw

        if self.rolling_resistance is not None:
            if not isinstance(self.rolling_resistance, (tuple, list)) or len(self.rolling_resistance) != 2:
                raise ConfigError(f"rolling_resistance must be (share, max C_rr), got "
                                  f"{self.rolling_resistance!r}")
            share = check_range("rolling_resistance share", self.rolling_resistance[0], 0.0, 1.0)
            top = check_range("rolling_resistance max C_rr", self.rolling_resistance[1], 0.0,
                              MAX_ROLLING_RESISTANCE)
            object.__setattr__(self, "rolling_resistance", (share, top))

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
        if self.rolling_resistance is not None:
            share, top = self.rolling_resistance
            rng = np.random.default_rng([seed, ROLLING_STREAM])
            if rng.uniform() < share:
                c_rr = top * (1.0 - rng.uniform())  # in (0, top]
                robot = dataclasses.replace(config.robot, wheel_rolling_resistance=c_rr)
                config = config.replace(robot=robot)
        return config.replace(reward=self._weights(config.reward)) if self.reward else config
