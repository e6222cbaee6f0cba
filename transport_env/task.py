"""Task logic: the team reward's named terms and the reasons an episode ends.

Pure functions of measured quantities and the config; nothing here touches MuJoCo.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from transport_env.arrays import at_least, clip, namespace
from transport_env.config import RewardWeights
from transport_env.errors import ConfigError

REWARD_TERMS: tuple[str, ...] = ("speed", "direction", "yaw_rate", "effort", "action_rate", "arm_limit",
                                 "grasp_force")
"""Names of the reward terms, in the order they are summed."""

MIN_SPEED_SCALE = 0.05
"""m/s. Floor of the tracking kernel's width, so a zero target speed stays well posed."""

# Named reasons an episode terminates early.
TIP_OVER = "tip_over"
PAYLOAD_DROP = "payload_drop"
PAYLOAD_GROUNDED = "payload_grounded"
UNSTABLE = "unstable"
TERMINATION_REASONS = (TIP_OVER, PAYLOAD_DROP, UNSTABLE, PAYLOAD_GROUNDED)

# The per-agent infos hold numbers only (tensor libraries and vector wrappers stack them),
# so the reason travels as a code: 0 while running or truncated, else 1 + its index here.
# Reordering TERMINATION_REASONS renumbers the codes: say so in the version history.
TERMINATION_CODES: dict[str | None, int] = {None: 0} | {
    name: i + 1 for i, name in enumerate(TERMINATION_REASONS)
}
"""``infos[agent]["termination_code"]`` of each reason; None (not terminated) is 0."""

REWARD_INFO_PREFIX = "reward_"
"""Each reward term ``t`` is ``infos[agent]["reward_" + t]``."""

UNSTABLE_SPEED = 50.0
"""m/s or rad/s. Any generalised velocity beyond this is a numerical blow-up, not motion;
a wheel's spin is compared as its rim speed (``TransportPhysics.peak_speed_of``)."""


@dataclass(frozen=True)
class PayloadMotion:
    """Planar payload motion, world frame, SI: one team, or a batch with leading dims.

    Attributes:
        velocity: (..., 2) CoM velocity.
        yaw_rate: (...) rad/s.
    """

    velocity: np.ndarray
    yaw_rate: float | np.ndarray


def target_direction(heading: float) -> np.ndarray:
    return np.array([math.cos(heading), math.sin(heading)])


def reward_terms(
    motion: PayloadMotion,
    target_speed: float | np.ndarray,
    target_heading: float | np.ndarray,
    actions: np.ndarray,
    arm_angles: np.ndarray,
    arm_limit: float,
    weights: RewardWeights,
    previous_actions: np.ndarray | None = None,
    grasp_share: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """The team reward's terms; the reward is their sum, in ``REWARD_TERMS`` order.

    One implementation serves one team and a batch of teams: with leading batch dims
    ``...``, ``motion`` and the targets are shaped (...), ``actions`` (..., N, 3) and
    ``arm_angles`` (..., N), and every term comes back shaped (...). The serial env and
    ``transport_env.vector`` both call this.

    With u the target direction, v the payload CoM velocity, sigma =
    speed_scale * max(v_des, 0.05):
        speed     =  w_s * exp(-((v.u - v_des) / sigma)^2)
        direction =  w_d * exp(-((v x u) / sigma)^2) * clip(v.u / (p * v_des), 0, 1)
                     (lateral velocity, weighted by progress along u, so that a payload
                     at rest earns nothing here; p = progress_saturation; for
                     v_des < 0.05 the weight is 1)
        yaw_rate  = -w_y * omega_z^2
        effort    = -w_e * mean(a^2)                           (a: clipped actions)
        action_rate = -w_r * mean((a - a_prev)^2)              (a_prev: last step's a;
                     0 on an episode's first step, when there is none)
        arm_limit = -w_a * mean(clip((|phi|/phi_max - m) / (1 - m), 0, 1)^2)
        grasp_force = -w_g * max_i |F_i,xy| / (m_p g / N)     (``grasp_share``: (..., N),
                     each grasp's horizontal force over the even weight share; 0 without)

    ``grasp_share`` is required when ``weights.grasp_force > 0``. Arrays are numpy or
    torch (``transport_env.arrays``; torch: the targets and limits as tensors too).
    """
    v = motion.velocity
    xp = namespace(v)
    ux, uy = xp.cos(target_heading), xp.sin(target_heading)
    along = v[..., 0] * ux + v[..., 1] * uy
    lateral = ux * v[..., 1] - uy * v[..., 0]
    sigma = weights.speed_scale * at_least(target_speed, MIN_SPEED_SCALE)
    # Without this weight a payload at rest has zero lateral velocity and collects the
    # whole direction term: a learner's best first policy would be to hold still.
    slow = xp.less(target_speed, MIN_SPEED_SCALE)
    full = xp.where(slow, 1.0, weights.progress_saturation * target_speed)
    progress = xp.where(slow, 1.0, clip(along / full, 0.0, 1.0))
    margin = weights.arm_margin
    # Means as sums over a known count: np.mean's wrapper costs more than the sum here.
    per_team = actions.shape[-1] * actions.shape[-2]
    # Chattering is free under the other terms: a policy can dither its torques at a
    # few Hz while the payload averages them out. This term prices it (off by default).
    if previous_actions is None:
        rate = xp.zeros_like(along)
    else:
        rate = xp.square(actions - previous_actions).sum(axis=(-2, -1)) / per_team
    if grasp_share is None:
        if np.any(weights.grasp_force):  # an array when copies of a batch differ in weights
            raise ConfigError("reward.grasp_force > 0 needs the grasp forces, which this caller "
                              "does not provide (the vector env cannot read them)")
        squeeze = xp.zeros_like(along)
    else:
        # Horizontal only: the vertical share is set by the layout, and a penalty the policy
        # cannot lower would only reward ending the episode early. At steady speed the
        # payload needs no horizontal force, so what remains is the team squeezing or
        # pulling it apart: internal force, which a decentralised team can learn to avoid.
        squeeze = grasp_share.max(axis=-1)
    excess = clip((xp.abs(arm_angles) / arm_limit - margin) / (1.0 - margin), 0.0, 1.0)
    return {
        "speed": weights.speed * xp.exp(-xp.square((along - target_speed) / sigma)),
        "direction": weights.direction * xp.exp(-xp.square(lateral / sigma)) * progress,
        "yaw_rate": -weights.yaw_rate * xp.square(motion.yaw_rate),
        "effort": -weights.effort * xp.square(actions).sum(axis=(-2, -1)) / per_team,
        "action_rate": -weights.action_rate * rate,
        "arm_limit": -weights.arm_limit * xp.square(excess).sum(axis=-1) / excess.shape[-1],
        "grasp_force": -weights.grasp_force * squeeze,
    }


def sum_terms(terms: dict[str, float]) -> float:
    total = 0.0
    for name in REWARD_TERMS:
        total += terms[name]
    return total


def termination_code(
    finite,
    peak_speed,
    new_bad_acc_warnings,
    min_uprightness,
    payload_height_drop,
    tip_cos: float,
    payload_drop_limit: float,
    payload_grounded=False,
) -> np.ndarray:
    """Why each episode must end now, as an int: ``TERMINATION_CODES`` (0 for none, else
    ``1 +`` the reason's index in ``TERMINATION_REASONS``). Arguments are scalars or arrays of one shape (a
    batch of teams); ``tip_cos`` is cos(tip_angle); ``payload_drop_limit`` is inf when
    there is no payload. A NaN measurement can only come with ``finite`` False, and
    ``unstable`` outranks the other reasons. numpy, or torch tensors (the limits may stay numbers)."""
    xp = namespace(finite, peak_speed)
    unstable = xp.logical_not(finite) | xp.greater(new_bad_acc_warnings, 0) | xp.logical_not(
        xp.less_equal(peak_speed, UNSTABLE_SPEED))
    code = xp.where(payload_grounded, _PAYLOAD_GROUNDED_CODE, 0)  # the lowest rank
    code = xp.where(xp.greater(payload_height_drop, payload_drop_limit), _PAYLOAD_DROP_CODE, code)
    code = xp.where(xp.less(min_uprightness, tip_cos), _TIP_OVER_CODE, code)
    return xp.where(unstable, _UNSTABLE_CODE, code)


_TIP_OVER_CODE = TERMINATION_CODES[TIP_OVER]
_PAYLOAD_DROP_CODE = TERMINATION_CODES[PAYLOAD_DROP]
_UNSTABLE_CODE = TERMINATION_CODES[UNSTABLE]
_PAYLOAD_GROUNDED_CODE = TERMINATION_CODES[PAYLOAD_GROUNDED]


def termination_reason(
    finite: bool,
    peak_speed: float,
    new_bad_acc_warnings: int,
    min_uprightness: float,
    payload_height_drop: float,
    tip_cos: float,
    payload_drop_limit: float,
    payload_grounded: bool = False,
) -> str | None:
    """The named reason the episode must end now, or None (``termination_code`` of one team;
    ``payload_grounded``: the payload touches the floor and that ends the episode)."""
    return termination_name(termination_code(finite, peak_speed, new_bad_acc_warnings, min_uprightness,
                                             payload_height_drop, tip_cos, payload_drop_limit,
                                             payload_grounded))


def termination_name(code: int) -> str | None:
    """The reason named by a ``termination_code`` (0 gives None)."""
    code = int(code)
    if code == 0:
        return None
    if not 1 <= code <= len(TERMINATION_REASONS):
        raise ValueError(f"termination_code must be in [0, {len(TERMINATION_REASONS)}], got {code}")
    return TERMINATION_REASONS[code - 1]


def step_info(terms: dict[str, float], reason: str | None) -> dict[str, float | int]:
    """One agent's info dict: flat numbers only (``reward_<term>``, ``termination_code``)."""
    # float(): a term may come as a NumPy scalar or 0-d array; the infos hold Python numbers.
    info: dict[str, float | int] = {REWARD_INFO_PREFIX + name: float(terms[name]) for name in REWARD_TERMS}
    info["termination_code"] = TERMINATION_CODES[reason]
    return info


def info_reward_terms(info: dict[str, Any]) -> dict[str, float]:
    """The named reward terms of one agent's info dict, in ``REWARD_TERMS`` order."""
    return {name: float(info[REWARD_INFO_PREFIX + name]) for name in REWARD_TERMS}
