"""What each input of the policy networks is divided by, by field: one fixed scaling that
brings every observation field and memory integral to order one. Both engines apply it
(``agents.sb3.networks.ScaledObservation``; ``agents.rllib.env`` with
``scale_observations``)."""

from __future__ import annotations

from collections.abc import Iterable
from types import MappingProxyType

import numpy as np

from agents.memory import MEMORY_FIELDS

OBS_SCALE = MappingProxyType({
    "cos_heading": 1.0,
    "sin_heading": 1.0,
    # Typical magnitudes under the reference controller on random-medium episodes
    # (95th percentiles: |yaw rate| 1-4 rad/s, |speed| 0.1-0.4 m/s, |arm rate| 1-4 rad/s).
    "yaw_rate": 2.0,
    "forward_speed": 0.25,
    "arm_angle": 1.0,  # rad; the arm range is +-1.41
    "arm_rate": 2.0,
    "target_speed": 0.25,  # m/s; targets are 0-0.5
})
"""Divisor of each observation field, by name."""


MEMORY_SCALE = 0.5
"""Divisor of the memory fields (``agents.memory``), s: a 1.5% bias held for the 20 s
time constant integrates to 0.3 s, a sample at the 10% band edge to at most 2 s. A pure
integral (no leak) can reach the clip, +-2 s (4 after scaling); the policies trained so
far rest near 0.25 s."""


def divisors(names: Iterable[str]) -> np.ndarray:
    """The divisor of each named input, in order: ``OBS_SCALE`` for an observation field,
    ``MEMORY_SCALE`` for a memory field, 1 for the rest (the residual's and the critic's
    inputs, O(1) already)."""
    return np.array([OBS_SCALE.get(name, MEMORY_SCALE if name in MEMORY_FIELDS else 1.0) for name in names],
                    dtype=np.float32)
