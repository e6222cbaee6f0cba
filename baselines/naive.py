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
    """PD heading, PI speed and PD arm hold, per robot, from its own observation; every
    robot's state is a row of arrays, so one set of numpy operations serves them all."""

    def __init__(self, robot: RobotSpec, control_dt: float, gains: NaiveGains | None = None):
        self.robot = robot
        self.dt = control_dt
        self.gains = gains or NaiveGains()
        self.reset()

    @classmethod
    def for_env(cls, env, gains: NaiveGains | None = None) -> NaiveController:
        """Built from the env's public robot spec and control period only."""
        if gains is not None and not isinstance(gains, NaiveGains):
            raise ConfigError(f"policy naive takes no argument (or NaiveGains), got {gains!r}")
        return cls(env.config.robot, env.config.control_dt, gains)

    def reset(self, seed: int | None = None) -> None:
        self._rows: dict[str, int] = {}
        self._reverse = np.zeros(0, dtype=bool)
        self._arm_hold = np.zeros(0)
        self._integral = np.zeros(0)
        self._known = np.zeros(0, dtype=bool)

    def act(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        agents = list(observations)
        if not agents:
            return {}
        for a in agents:
            self._rows.setdefault(a, len(self._rows))
        rows = np.fromiter((self._rows[a] for a in agents), dtype=np.int64, count=len(agents))
        obs = np.asarray([observations[a] for a in agents], dtype=float)
        return dict(zip(agents, self.act_rows(obs, rows), strict=True))

    def act_rows(self, obs: np.ndarray, rows: np.ndarray | None = None) -> np.ndarray:
        """(M, 3) float32 actions of the robots in ``rows`` (default 0 .. M-1) from their
        (M, 7) observations, all robots in one set of numpy operations. Every row is a
        robot of this controller's ``robot`` spec and ``dt`` (copies whose configs differ
        in them need a controller each)."""
        obs = np.asarray(obs, dtype=float)
        if rows is None:
            rows = np.arange(len(obs))
        if rows.size and rows.max() >= len(self._known):
            m = int(rows.max()) + 1
            pad = m - len(self._known)
            self._reverse = np.concatenate([self._reverse, np.zeros(pad, dtype=bool)])
            self._arm_hold = np.concatenate([self._arm_hold, np.zeros(pad)])
            self._integral = np.concatenate([self._integral, np.zeros(pad)])
            self._known = np.concatenate([self._known, np.zeros(pad, dtype=bool)])
        g, spec = self.gains, self.robot
        heading = np.arctan2(obs[:, OBS_INDEX["sin_heading"]], obs[:, OBS_INDEX["cos_heading"]])
        # First observation of the episode: choose a direction, keep the arm.
        fresh = rows[~self._known[rows]]
        first = ~self._known[rows]
        self._reverse[fresh] = np.abs(heading[first]) > math.pi / 2
        self._arm_hold[fresh] = obs[first, OBS_INDEX["arm_angle"]]
        self._integral[fresh] = 0.0
        self._known[fresh] = True
        reverse = self._reverse[rows]
        target_heading = np.where(reverse, math.pi, 0.0)
        error = (heading - target_heading + math.pi) % (2 * math.pi) - math.pi
        v_des = obs[:, OBS_INDEX["target_speed"]] * np.where(reverse, -1.0, 1.0)
        speed_error = v_des - obs[:, OBS_INDEX["forward_speed"]]
        integral = np.clip(self._integral[rows] + speed_error * self.dt, -g.integral_limit, g.integral_limit)
        self._integral[rows] = integral
        force = g.speed_kp * speed_error + g.speed_ki * integral
        moment = -g.heading_kp * error - g.heading_kd * obs[:, OBS_INDEX["yaw_rate"]]
        arm = g.arm_kp * (self._arm_hold[rows] - obs[:, OBS_INDEX["arm_angle"]]) \
            - g.arm_kd * obs[:, OBS_INDEX["arm_rate"]]
        # Wheel torques that give forward force F and yaw moment Mz: tau_R + tau_L = F r,
        # tau_R - tau_L = Mz r / half_track.
        r, b = spec.wheel_radius, spec.half_track
        tau_r = 0.5 * r * (force + moment / b)
        tau_l = 0.5 * r * (force - moment / b)
        action = np.stack([tau_r / spec.wheel_torque_limit, tau_l / spec.wheel_torque_limit,
                           arm / spec.arm_torque_limit], axis=1)
        return np.clip(action, -1.0, 1.0).astype(np.float32)

    def forget(self, rows: np.ndarray) -> None:
        """Start the robots in ``rows`` afresh at their next ``act_rows``."""
        self._known[rows] = False
