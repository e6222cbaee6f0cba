"""A residual policy on the adaptive law: ``residual`` (the shipped model) and ``residual:PATH``.

Each robot acts with

    a = clip(a_adaptive + alpha * pi(o, m, a_adaptive), -1, 1)

where ``a_adaptive`` is its own ``baselines.adaptive.AdaptiveController`` action from its
own observation ``o``, ``m`` its velocity-error memory (``agents.memory``) and ``pi`` one
learned policy shared by all robots, whose output is clipped to [-1, 1], so ``alpha``
bounds the correction. Execution stays decentralised: a robot reads its own observation,
runs its own controller and its own copy of ``pi``, and talks to no one.

``pi`` is an SB3 PPO model trained on ``agents.sb3.vec_env.BatchedVecEnv`` with
``residual`` set, which runs one controller over every slot at once
(``AdaptiveController.act_rows``) and appends its actions to each slot's observation
(``RESIDUAL_FIELDS``); the model records its ``ResidualSpec`` in its policy kwargs. Its
recipe is ``agents/recipes/residual/``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from baselines.adaptive import AdaptiveController
from transport_env.config import TransportConfig
from transport_env.env import ACTION_FIELDS
from transport_env.errors import ConfigError, check_fields, check_range

RESIDUAL_FIELDS = tuple(f"adaptive_{name}" for name in ACTION_FIELDS)
"""The adaptive controller's action, appended to the actor's input after the memory."""


@dataclass(frozen=True)
class ResidualSpec:
    """How a residual policy's correction enters (module docstring).

    Attributes:
        alpha: the largest correction of each normalised action, in (0, 2]; 2 lets the
            policy override the law entirely.
    """

    alpha: float = 0.3

    def __post_init__(self) -> None:
        if not check_range("residual.alpha", self.alpha, 0.0, 2.0) > 0.0:
            raise ConfigError(f"residual.alpha must be in (0, 2], got {self.alpha!r}")

    def to_dict(self) -> dict[str, float]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ResidualSpec:
        check_fields("residual", data, cls)
        return cls(**data)

    def combine(self, adaptive: np.ndarray, correction: np.ndarray) -> np.ndarray:
        """The executed actions: the law's plus ``alpha`` times the clipped correction."""
        return np.clip(adaptive + self.alpha * np.clip(correction, -1.0, 1.0), -1.0, 1.0)


def recorded_residual(policy_kwargs: dict[str, Any]) -> ResidualSpec | None:
    """The ``ResidualSpec`` a saved model records, or None for a plain policy."""
    data = policy_kwargs.get("features_extractor_kwargs", {}).get("residual")
    return None if data is None else ResidualSpec.from_dict(data)


def law_controller(config: TransportConfig) -> AdaptiveController:
    """The adaptive controller every robot of ``config`` runs under its residual."""
    return AdaptiveController(config.robot, config.control_dt)


def same_law(a: TransportConfig, b: TransportConfig) -> bool:
    """Do robots of ``a`` and ``b`` run the same controller? It reads the robot design and
    the control step, not the wheels' rolling resistance (which it does not model)."""
    def plain(c):
        return dataclasses.replace(c.robot, wheel_rolling_resistance=0.0), c.control_dt
    return plain(a) == plain(b)
