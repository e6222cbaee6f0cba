"""The fixed observation scaling in front of the PPO networks.

Raw observations mix units whose typical sizes differ by an order of magnitude (a core's
forward speed is ~0.2 m/s, its yaw rate a few rad/s), and the Box bounds (+-20 rad/s,
+-50 rad/s) are far outside anything a carrying robot reaches, so they make poor
scales. Dividing by fixed typical magnitudes brings every input to O(1) without running
statistics: nothing to save next to the checkpoint, nothing that differs between worker
processes or drifts with the padded all-zero slots (which stay zero), and the same
network runs at any N. The scaling lives inside the SB3 policy (a features extractor
without parameters), so a saved model carries it.
"""

from __future__ import annotations

from types import MappingProxyType

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

from agents.memory import MEMORY_FIELDS, MemorySpec
from transport_env.errors import ConfigError
from transport_env.observation import OBS_FIELDS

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


class ScaledObservation(BaseFeaturesExtractor):
    """obs / OBS_SCALE, field by field; no parameters.

    ``memory``: the ``agents.memory.MemorySpec`` (as a dict) of a model whose observations
    carry the memory fields after the env's; kept in the saved policy kwargs, so a loaded
    model says which features it needs (``agents.ppo_policy`` reads it)."""

    def __init__(self, observation_space: spaces.Box, memory: dict | None = None):
        super().__init__(observation_space, features_dim=int(observation_space.shape[0]))
        names = OBS_FIELDS + (MEMORY_FIELDS if memory is not None else ())
        if observation_space.shape != (len(names),):
            raise ConfigError(f"expected observations of shape ({len(names)},) ({', '.join(names)}), "
                             f"got {observation_space.shape}")
        self.memory = None if memory is None else MemorySpec.from_dict(memory)
        scale = np.array([OBS_SCALE.get(name, MEMORY_SCALE) for name in names], dtype=np.float32)
        self.register_buffer("inv_scale", th.as_tensor(1.0 / scale))

    def forward(self, observations: th.Tensor) -> th.Tensor:
        return observations * self.inv_scale
