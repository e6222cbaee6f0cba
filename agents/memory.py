"""Agent-side memory: integrals of a robot's own velocity error, appended to its observation.

The env's observation is the present only, so a policy that reads it has no integral
action: a steady bias that depends on the layout cannot be removed by a function of the
present (docs/training.md, "Why the recipe is what it is"). The adaptive controller
removes it because its parameter estimates integrate its errors. This module gives a
learned policy the same kind of state, built from nothing but the robot's own
observations, so it still sees exactly what an RL agent sees.

Each robot's core moves with the payload once the team is in steady transport, so its own
velocity in the target frame, ``forward_speed * (cos, sin)(heading relative to target)``,
is the payload's. Its errors, relative to the target speed, are

    e_along   = (forward_speed * cos(heading) - target_speed) / v_ref
    e_lateral =  forward_speed * sin(heading) / v_ref,      v_ref = max(target_speed, V_REF_MIN)

(for a puller, heading ~ pi and forward_speed ~ -v, so ``e_along`` is the same). The two
memory fields are their integrals, in seconds, clipped to ``+-limit`` (anti-windup). A
sample outside ``band`` (start-up and turns, where the core does not move with the
payload) adds what ``MemorySpec.outside_band`` says: ``"clip"`` (the default) its errors
clipped to ``+-band``, so the integral always knows the sign of a standing error and keeps
pulling against it; ``"hold"`` (the models of v0-v2) nothing while either error is
outside, which latches: a policy that settles just outside the band keeps whatever
integral it had (docs/training.md, "The latch"). It may also leak, with time constant
``time_constant_s``; ``None`` makes it a pure integral. Only a pure integral gives zero
steady error: a policy that settles with a leaky integral ``I`` holds the error
``I / time_constant_s`` (docs/training.md, "Why the recipe is what it is").

``VelocityErrorMemory`` holds that state for a batch of robots; the training env copies
and ``agents.sb3.policy.PPOPolicy`` both use it, so a model sees the same features in
training and evaluation. A model records its ``MemorySpec`` in its policy kwargs.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from gymnasium import spaces

from transport_env.errors import ConfigError, check_fields, check_positive
from transport_env.observation import OBS_FIELDS, OBS_INDEX

MEMORY_FIELDS = ("along_error_integral", "lateral_error_integral")
"""Names of the fields appended after ``OBS_FIELDS``, in order."""

OUTSIDE_BAND = ("clip", "hold")
"""What a sample outside the band adds (``MemorySpec.outside_band``)."""

V_REF_MIN = 0.05
"""m/s: the errors are relative to the target speed, but not to one near zero."""


@dataclass(frozen=True)
class MemorySpec:
    """How the velocity-error integrals are formed (module docstring).

    Attributes:
        time_constant_s: leak time constant, s, long against the ~3 s settling time so
            that the integral holds a bias rather than tracking the present; None: no
            leak (a pure integral, anti-windup by ``band`` and ``limit`` alone).
        band: relative error beyond which a sample is clipped or skipped (0.1: 10% of the
            target speed, or 5.7 deg of direction).
        limit: clip of each integral, s.
        control_dt: integration step, s (the env's control period).
        outside_band: ``"clip"``: a sample outside the band adds its errors clipped to
            ``+-band``; ``"hold"``: while either error is outside the band the sample adds
            nothing (v0-v2 models, which record no such field, load as ``"hold"``).
    """

    time_constant_s: float | None = 20.0
    band: float = 0.1
    limit: float = 2.0
    control_dt: float = 0.01
    outside_band: str = "clip"

    def __post_init__(self) -> None:
        if self.time_constant_s is not None:
            try:
                check_positive("memory.time_constant_s", self.time_constant_s)
            except ConfigError:
                raise ConfigError(f"memory.time_constant_s must be finite and > 0, or null for no "
                                  f"leak, got {self.time_constant_s!r}") from None
        for name in ("band", "limit", "control_dt"):
            check_positive(f"memory.{name}", getattr(self, name))
        if self.outside_band not in OUTSIDE_BAND:
            raise ConfigError(f"memory.outside_band must be one of {OUTSIDE_BAND}, got "
                              f"{self.outside_band!r}")

    def check_control_dt(self, control_dt: float) -> None:
        """The integrals are sums of samples ``control_dt`` apart: refuse an env that
        steps at another period than the one this spec integrates at."""
        if self.control_dt != control_dt:
            raise ConfigError(f"memory.control_dt={self.control_dt} must equal the env's "
                              f"control_dt={control_dt}")

    def to_dict(self) -> dict[str, float]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> MemorySpec:
        check_fields("memory", data, cls)
        # A spec saved before the field existed integrated nothing outside the band.
        return cls(**{"outside_band": "hold", **data})


def recorded_memory(policy_kwargs: dict[str, Any]) -> MemorySpec | None:
    """The ``MemorySpec`` a saved model's policy kwargs record (``agents.sb3.train.make_model``
    writes it into the features extractor's kwargs), or None for a memoryless model."""
    memory = policy_kwargs.get("features_extractor_kwargs", {}).get("memory")
    return None if memory is None else MemorySpec.from_dict(memory)


def obs_dim(memory: MemorySpec | None) -> int:
    """Width of a robot's observation: the env's fields, then the memory's if any."""
    return len(OBS_FIELDS) + (len(MEMORY_FIELDS) if memory is not None else 0)


def memory_space(space: spaces.Box, memory: MemorySpec | None) -> spaces.Box:
    """The env's observation Box, extended by the memory fields' bounds (+-limit)."""
    if memory is None:
        return space
    bound = np.full(len(MEMORY_FIELDS), memory.limit, dtype=np.float32)
    return spaces.Box(np.concatenate([space.low, -bound]), np.concatenate([space.high, bound]),
                      dtype=np.float32)


class VelocityErrorMemory:
    """The integrals of ``n`` robots; ``augment`` advances them by one control step."""

    def __init__(self, spec: MemorySpec, n: int):
        self.spec = spec
        self.state = np.zeros((n, len(MEMORY_FIELDS)))
        tau = spec.time_constant_s
        self._decay = 1.0 if tau is None else math.exp(-spec.control_dt / tau)

    def reset(self, n: int | None = None) -> None:
        """Zero every integral (and resize to ``n`` robots if given)."""
        self.state = np.zeros((self.state.shape[0] if n is None else n, len(MEMORY_FIELDS)))

    def errors(self, obs: np.ndarray) -> np.ndarray:
        """(n, 2) relative velocity errors (along, lateral) from (n, 7) observations."""
        obs = np.asarray(obs, dtype=float)
        c, s = obs[:, OBS_INDEX["cos_heading"]], obs[:, OBS_INDEX["sin_heading"]]
        speed, target = obs[:, OBS_INDEX["forward_speed"]], obs[:, OBS_INDEX["target_speed"]]
        v_ref = np.maximum(target, V_REF_MIN)
        return np.stack([(speed * c - target) / v_ref, speed * s / v_ref], axis=1)

    def augment(self, obs: np.ndarray, rows: np.ndarray | None = None) -> np.ndarray:
        """Integrate this step's errors and return ``obs`` with the integrals appended,
        float32, shape (n, 7 + 2). With ``rows``, ``obs`` holds those robots only, and only
        their integrals advance."""
        e = self.errors(obs)
        band = self.spec.band
        if self.spec.outside_band == "clip":
            sample = np.clip(e, -band, band)
        else:
            sample = np.where(np.all(np.abs(e) < band, axis=1, keepdims=True), e, 0.0)
        state = self.state if rows is None else self.state[rows]
        state = self._decay * state + sample * self.spec.control_dt
        np.clip(state, -self.spec.limit, self.spec.limit, out=state)
        if rows is None:
            self.state = state
        else:
            self.state[rows] = state
        return np.concatenate([np.asarray(obs, dtype=np.float32), state.astype(np.float32)], axis=1)
