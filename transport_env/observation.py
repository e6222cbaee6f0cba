"""The per-agent observation: a robot's own proprioception and the target speed.

Every field is named in ``OBS_FIELDS``; code reads fields by name through ``OBS_INDEX``
or ``obs_field(obs, name)``, never by a literal slice. Nothing about the payload, the
other robots or N is in here, and the length is the same for every N.
"""

from __future__ import annotations

import math
from types import MappingProxyType

import numpy as np
from gymnasium import spaces

from transport_env.arrays import namespace
from transport_env.config import MAX_TARGET_SPEED, TransportConfig

OBS_FIELDS: tuple[str, ...] = (
    "cos_heading",
    "sin_heading",
    "yaw_rate",
    "forward_speed",
    "arm_angle",
    "arm_rate",
    "target_speed",
)
"""Names of the observation entries, in order. Heading is relative to the target
direction, so the target direction itself needs no entry."""

OBS_INDEX = MappingProxyType({name: i for i, name in enumerate(OBS_FIELDS)})

MAX_YAW_RATE = 20.0
"""rad/s. Observations are clipped to the Box bounds; a robot turning faster than this
is far outside any transport task."""
MAX_FORWARD_SPEED = 3.0
"""m/s."""
MAX_ARM_RATE = 50.0
"""rad/s."""

OBS_NOISE_STD = MappingProxyType({
    "heading": math.radians(1.0),
    "yaw_rate": 0.02,
    "forward_speed": 0.005,
    "arm_angle": math.radians(0.5),
    "arm_rate": 0.02,
})
"""Standard deviations of the sensor noise at ``obs_noise = 1``: heading (rad, added to
the angle before cos/sin), yaw rate (rad/s), forward speed (m/s), arm angle (rad), arm
rate (rad/s). The target speed is a command, not a measurement, and is never noisy."""


def observation_space(config: TransportConfig) -> spaces.Box:
    # The arm's joint stop is soft: under load it is pressed a fraction of a degree past
    # arm_limit. The bound is the singular +-90 deg instead, so the observation reports
    # the true angle rather than hiding the overshoot.
    arm = math.pi / 2
    low = np.array([-1, -1, -MAX_YAW_RATE, -MAX_FORWARD_SPEED, -arm, -MAX_ARM_RATE, 0.0])
    high = np.array([1, 1, MAX_YAW_RATE, MAX_FORWARD_SPEED, arm, MAX_ARM_RATE, MAX_TARGET_SPEED])
    return spaces.Box(low.astype(np.float32), high.astype(np.float32), dtype=np.float32)


NOISY_FIELDS: tuple[str, ...] = ("heading", "yaw_rate", "forward_speed", "arm_angle", "arm_rate")
"""The measured quantities that carry sensor noise, in the order their draws are made."""
_NOISE_STD = np.array([OBS_NOISE_STD[name] for name in NOISY_FIELDS])[:, None]


def sensor_noise(rng: np.random.Generator, n: int, noise_scale: float) -> np.ndarray:
    """(5, n) noise to add to ``NOISY_FIELDS`` of n robots, one draw of 5 n normals.

    The serial env and the vector env both draw here, so one seed gives one stream."""
    return noise_scale * _NOISE_STD * rng.standard_normal((len(NOISY_FIELDS), n))


def build_observations(
    heading_rel: np.ndarray,
    yaw_rate: np.ndarray,
    forward_speed: np.ndarray,
    arm_angle: np.ndarray,
    arm_rate: np.ndarray,
    target_speed: float | np.ndarray,
    space: spaces.Box,
    noise_scale: float = 0.0,
    rng: np.random.Generator | None = None,
) -> np.ndarray:
    """(..., N, len(OBS_FIELDS)) float32 observations, noisy if asked, clipped to ``space``.

    The measured fields are shaped (..., N): one team, or a batch of teams with leading
    dims (``target_speed`` then broadcasts against (..., N), e.g. shaped (K, 1)). Noise
    (``noise_scale > 0``, one team only) is drawn from ``rng`` by ``sensor_noise``.
    Torch tensors give a float32 tensor on their device (noise is then the caller's: it is
    drawn on the host, from each copy's own generator)."""
    xp = namespace(heading_rel)
    if xp is not np:
        if noise_scale > 0.0:
            raise ValueError("build_observations draws no noise for torch tensors; add sensor_noise first")
        target = xp.as_tensor(target_speed, dtype=heading_rel.dtype, device=heading_rel.device)
        fields = {"cos_heading": xp.cos(heading_rel), "sin_heading": xp.sin(heading_rel),
                  "yaw_rate": yaw_rate, "forward_speed": forward_speed, "arm_angle": arm_angle,
                  "arm_rate": arm_rate, "target_speed": xp.broadcast_to(target, heading_rel.shape)}
        obs = xp.stack([fields[name].to(heading_rel.dtype) for name in OBS_FIELDS], axis=-1)
        low = xp.as_tensor(space.low, device=obs.device).to(obs.dtype)
        high = xp.as_tensor(space.high, device=obs.device).to(obs.dtype)
        return xp.minimum(xp.maximum(obs, low), high).to(xp.float32)
    if noise_scale > 0.0:
        noise = sensor_noise(rng, heading_rel.shape[-1], noise_scale)
        heading_rel = heading_rel + noise[0]
        yaw_rate = yaw_rate + noise[1]
        forward_speed = forward_speed + noise[2]
        arm_angle = arm_angle + noise[3]
        arm_rate = arm_rate + noise[4]
    obs = np.empty((*np.shape(heading_rel), len(OBS_FIELDS)))
    obs[..., OBS_INDEX["cos_heading"]] = np.cos(heading_rel)
    obs[..., OBS_INDEX["sin_heading"]] = np.sin(heading_rel)
    obs[..., OBS_INDEX["yaw_rate"]] = yaw_rate
    obs[..., OBS_INDEX["forward_speed"]] = forward_speed
    obs[..., OBS_INDEX["arm_angle"]] = arm_angle
    obs[..., OBS_INDEX["arm_rate"]] = arm_rate
    obs[..., OBS_INDEX["target_speed"]] = target_speed
    # minimum/maximum rather than np.clip: for arrays this small the wrapper dominates.
    np.minimum(np.maximum(obs, space.low, out=obs), space.high, out=obs)
    return obs.astype(np.float32)


def obs_field(obs: np.ndarray, name: str) -> np.ndarray:
    """The named field of one observation (shape (7,)) or a batch (shape (..., 7))."""
    return obs[..., OBS_INDEX[name]]
