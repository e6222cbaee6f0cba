"""What a centralised critic sees: each robot's view of the team's global state.

Training only. The value function of an asymmetric actor-critic (MAPPO's centralised
critic) may read what no robot observes, because it is discarded at execution: the actor
still reads the robot's own observation and memory alone (``agents.sb3.networks``). These
features come from the vector env's ``team_state`` (``transport_env.vector``, the
serial env's ``GlobalState`` for every slot) and are built so that they do not depend on
the robots' numbering or on the world frame: vectors are rotated into the target frame
(x along the commanded direction), the robot's own quantities are its own, and the
team's enter only through sums and extremes over all robots. Each is divided by a fixed
typical magnitude, so the inputs are O(1) without running statistics.

    payload_along_error, payload_lateral_error   payload CoM velocity error, relative to
                                                 max(target speed, V_REF_MIN)
    payload_yaw_rate                             rad/s
    own_offset_along, own_offset_lateral         the robot's core from the payload CoM, / 0.5 m
    own_force_along, own_force_lateral           its grasp's horizontal force on the payload, N
    team_internal_force                          sum |F_xy| - |sum F_xy|, / 2 N
    team_size                                    N / 8
    team_mean_arm, team_max_abs_arm              the team's arm angles, rad
"""

from __future__ import annotations

import numpy as np

from agents.memory import V_REF_MIN
from transport_env.observation import OBS_INDEX

CRITIC_FIELDS = (
    "payload_along_error", "payload_lateral_error", "payload_yaw_rate",
    "own_offset_along", "own_offset_lateral", "own_force_along", "own_force_lateral",
    "team_internal_force", "team_size", "team_mean_arm", "team_max_abs_arm",
)
"""Names of the critic's fields, appended after the actor's (observation, then memory)."""

OFFSET_SCALE_M = 0.5
"""m: payloads span 0.3-1.5 m, so a core sits within about 0.2-0.8 m of the CoM."""

INTERNAL_FORCE_SCALE_N = 2.0
"""N: the internal forces measured on ``paper`` are 0.5-1.7 N (docs/results.md)."""

TEAM_SIZE_SCALE = 8.0


def _to_target_frame(xy: np.ndarray, heading: np.ndarray) -> np.ndarray:
    c, s = np.cos(heading), np.sin(heading)
    return np.stack([c * xy[:, 0] + s * xy[:, 1], -s * xy[:, 0] + c * xy[:, 1]], axis=1)


def _copies(slot_copy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(first slot of each copy, its size, the copy of each slot counted from 0)."""
    starts = np.flatnonzero(np.r_[True, slot_copy[1:] != slot_copy[:-1]])
    size = np.diff(np.r_[starts, len(slot_copy)])
    return starts, size, np.repeat(np.arange(len(starts)), size)


def internal_forces(team: dict[str, np.ndarray], slot_copy: np.ndarray) -> np.ndarray:
    """(S,) each slot's team's internal force, N: sum |F_xy| - |sum F_xy| over its grasps
    (``transport_env.benchmark.metrics.internal_force``), the horizontal force that
    squeezes the payload rather than moving it."""
    starts, _, per_copy = _copies(slot_copy)
    force_xy = team["grasp_forces"][:, :2]
    internal = (np.add.reduceat(np.linalg.norm(force_xy, axis=1), starts)
                - np.linalg.norm(np.add.reduceat(force_xy, starts), axis=1))
    return internal[per_copy]


def critic_features(team: dict[str, np.ndarray], obs: np.ndarray, slot_copy: np.ndarray,
                    internal: np.ndarray | None = None) -> np.ndarray:
    """(S, len(CRITIC_FIELDS)) float32 features of every slot.

    Args:
        team: ``TransportVectorEnv.team_state()`` (or its ``final_team_state``), per slot.
        obs: (S, >= 7) the slots' observations (their arm angles enter the team's).
        slot_copy: (S,) the copy of each slot, ascending (``TransportVectorEnv.slot_copy``).
        internal: ``internal_forces(team, slot_copy)``, where the caller has it already.
    """
    if internal is None:
        internal = internal_forces(team, slot_copy)
    heading = team["target_heading"]
    v_ref = np.maximum(team["target_speed"], V_REF_MIN)
    velocity = _to_target_frame(team["payload_velocity"], heading)
    offset = _to_target_frame(team["robot_positions"] - team["payload_com"], heading)
    force = _to_target_frame(team["grasp_forces"][:, :2], heading)
    starts, size, per_copy = _copies(slot_copy)
    arm = np.asarray(obs[:, OBS_INDEX["arm_angle"]], dtype=float)
    mean_arm = np.add.reduceat(arm, starts) / size
    max_arm = np.maximum.reduceat(np.abs(arm), starts)
    columns = [
        (velocity[:, 0] - team["target_speed"]) / v_ref, velocity[:, 1] / v_ref, team["payload_yaw_rate"],
        offset[:, 0] / OFFSET_SCALE_M, offset[:, 1] / OFFSET_SCALE_M, force[:, 0], force[:, 1],
        internal / INTERNAL_FORCE_SCALE_N, size[per_copy] / TEAM_SIZE_SCALE,
        mean_arm[per_copy], max_arm[per_copy],
    ]
    out = np.stack(columns, axis=1)
    # Never a NaN into the network, whatever a blown-up copy's last state held (its step
    # ends "unstable" and is held at the last observation; the critic's input is moot).
    return np.nan_to_num(out, nan=0.0, posinf=0.0, neginf=0.0).astype(np.float32)
