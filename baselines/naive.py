"""A naive decentralized controller: every robot just drives along the target direction.

Each robot, on its own observation only:
    * heading: a PD loop turns it to face the target direction — or, if it starts facing
      away (more than 90 deg off it), to face the opposite way and drive backwards,
      so no robot has to turn around under the payload;
    * speed: a PI loop holds its forward speed at +-v_des (the integral absorbs axle
      friction, which a pure PD loop would leave as a steady offset);
    * arm: a PD loop holds the arm at the angle it started with.

It ignores the holonomic constraint entirely: robots whose arm angles are not zero are
asked for a motion the payload cannot follow, and the arms fight the payload. That is the
point of this baseline: it is the floor the manifold controller should beat.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from transport_env.errors import ConfigError
from transport_env.observation import OBS_INDEX
from transport_env.robot import RobotSpec


@dataclass(frozen=True)
class NaiveGains:
    """Gains in SI (force N per m/s, moment N m per rad, torque N m per rad).

    Chosen by hand on the paper scenario: fast enough to reach speed in ~2 s, slow
    enough not to saturate the wheels in steady state.
    """

    heading_kp: float = 0.6
    heading_kd: float = 0.08
    speed_kp: float = 8.0
    speed_ki: float = 6.0
    arm_kp: float = 0.6
    arm_kd: float = 0.02
    integral_limit: float = 0.3


class NaiveController:
    """PD heading, PI speed and PD arm hold, per robot, from its own observation."""

    def __init__(self, robot: RobotSpec, control_dt: float, gains: NaiveGains | None = None):
        self.robot = robot
        self.dt = control_dt
        self.gains = gains or NaiveGains()
        self._state: dict[str, dict] = {}

    @classmethod
    def for_env(cls, env, gains: NaiveGains | None = None) -> NaiveController:
        """Built from the env's public robot spec and control period only."""
        if gains is not None and not isinstance(gains, NaiveGains):
            raise ConfigError(f"policy naive takes no argument (or NaiveGains), got {gains!r}")
        return cls(env.config.robot, env.config.control_dt, gains)

    def reset(self, seed: int | None = None) -> None:
        self._state = {}

    def act(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        return {agent: self._act_one(agent, obs) for agent, obs in observations.items()}

    def _act_one(self, agent: str, obs: np.ndarray) -> np.ndarray:
        g, spec = self.gains, self.robot
        heading = math.atan2(obs[OBS_INDEX["sin_heading"]], obs[OBS_INDEX["cos_heading"]])
        state = self._state.get(agent)
        if state is None:  # first observation of the episode: choose a direction, keep the arm
            state = {"reverse": abs(heading) > math.pi / 2,
                     "arm_hold": float(obs[OBS_INDEX["arm_angle"]]), "integral": 0.0}
            self._state[agent] = state
        target_heading = math.pi if state["reverse"] else 0.0
        error = (heading - target_heading + math.pi) % (2 * math.pi) - math.pi
        v_des = float(obs[OBS_INDEX["target_speed"]]) * (-1.0 if state["reverse"] else 1.0)
        speed_error = v_des - float(obs[OBS_INDEX["forward_speed"]])
        state["integral"] = float(np.clip(state["integral"] + speed_error * self.dt,
                                          -g.integral_limit, g.integral_limit))
        force = g.speed_kp * speed_error + g.speed_ki * state["integral"]
        moment = -g.heading_kp * error - g.heading_kd * float(obs[OBS_INDEX["yaw_rate"]])
        arm = g.arm_kp * (state["arm_hold"] - float(obs[OBS_INDEX["arm_angle"]])) \
            - g.arm_kd * float(obs[OBS_INDEX["arm_rate"]])
        # Wheel torques that give forward force F and yaw moment Mz: tau_R + tau_L = F r,
        # tau_R - tau_L = Mz r / half_track.
        r, b = spec.wheel_radius, spec.half_track
        tau_r = 0.5 * r * (force + moment / b)
        tau_l = 0.5 * r * (force - moment / b)
        action = np.array([tau_r / spec.wheel_torque_limit, tau_l / spec.wheel_torque_limit,
                           arm / spec.arm_torque_limit])
        return np.clip(action, -1.0, 1.0).astype(np.float32)
