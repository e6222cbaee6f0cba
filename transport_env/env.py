"""The PettingZoo adapter: ``TransportEnv``, a ``ParallelEnv`` named ``transport_v3``."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from transport_env import task
from transport_env.config import TransportConfig
from transport_env.errors import ActionError, ConfigError, check_fields, check_int_range, real_array
from transport_env.layout import Layout, make_layout, static_load_problem
from transport_env.observation import build_observations, observation_space
from transport_env.physics import Proprioception, TransportPhysics
from transport_env.rendering import display_available

RANDOM_LAYOUT_TRIES = 100
"""A random layout is redrawn until no two robots touch and the robots can hold the
payload statically (``layout.static_load_problem``), at most this often."""

ACTION_FIELDS: tuple[str, ...] = ("right_wheel_torque", "left_wheel_torque", "arm_torque")
"""Names of the action entries, each in [-1, 1] times its motor's torque limit."""


@dataclass(frozen=True)
class GlobalState:
    """Global quantities for critics and metrics; never part of an observation.

    Attributes (world frame, SI):
        time_s: simulated time.
        payload_position: (3,) payload centre of mass.
        payload_yaw: payload yaw, rad.
        payload_velocity: (2,) planar CoM velocity.
        payload_yaw_rate: rad/s.
        robot_positions: (N, 2) core centres.
        robot_headings: (N,) rad.
        grasp_forces: (N, 3) force each grasp applies to the payload, N.
    """

    time_s: float
    payload_position: np.ndarray
    payload_yaw: float
    payload_velocity: np.ndarray
    payload_yaw_rate: float
    robot_positions: np.ndarray
    robot_headings: np.ndarray
    grasp_forces: np.ndarray

    def flat(self) -> np.ndarray:
        """The layout of ``TransportEnv.state()``; see ``state_fields``."""
        return np.concatenate([
            self.payload_position,
            [self.payload_yaw],
            self.payload_velocity,
            [self.payload_yaw_rate],
            self.robot_positions.ravel(),
            self.robot_headings,
            self.grasp_forces.ravel(),
        ]).astype(np.float32)


def state_fields(n: int) -> tuple[str, ...]:
    """Names of the entries of ``state()`` for N robots."""
    names = ["payload_x", "payload_y", "payload_z", "payload_yaw", "payload_vx", "payload_vy",
             "payload_yaw_rate"]
    names += [f"robot_{i}_{c}" for i in range(n) for c in ("x", "y")]
    names += [f"robot_{i}_heading" for i in range(n)]
    names += [f"grasp_{i}_f{c}" for i in range(n) for c in ("x", "y", "z")]
    return tuple(names)


class TransportEnv(ParallelEnv):
    """N differential-drive robots with 1-DOF arms carry one payload (MuJoCo).

    ## Description
    Each robot point-grasps the payload's boundary with the tip of its arm: a hinge about
    the vertical through the grasp point, so the payload turns about the grasp in the
    plane only, as the paper's planar point grasp means in 3D (two MuJoCo ``connect``
    constraints stacked 3 cm apart; ``transport_env.scene``). The wheels roll on the floor
    through friction contacts (optionally with rolling resistance, below); four passive
    frictionless casters keep the core level. The payload
    is a free body held at grasp height by the robots alone: no weld, no applied force. The
    team must move the payload at ``target_speed`` along ``target_heading_deg`` without
    rotating it, with no communication and no knowledge of the payload or of N: the system of
    Farivarnejad & Berman, "Decentralized Collective Transport along Manifolds
    Compatible with Holonomic Constraints".

    ## Observation space (per agent, ``Box(7,)``, float32; names in ``OBS_FIELDS``)
    | idx | field         | meaning                                         | range          | unit  |
    |-----|---------------|-------------------------------------------------|----------------|-------|
    | 0   | cos_heading   | cos(theta - gamma), heading vs target direction | [-1, 1]        | 1     |
    | 1   | sin_heading   | sin(theta - gamma)                              | [-1, 1]        | 1     |
    | 2   | yaw_rate      | theta_dot of the core                           | [-20, 20]      | rad/s |
    | 3   | forward_speed | xi_dot, core velocity along its heading         | [-3, 3]        | m/s   |
    | 4   | arm_angle     | phi, arm angle relative to the heading          | [-pi/2, pi/2]  | rad   |
    | 5   | arm_rate      | phi_dot                                         | [-50, 50]      | rad/s |
    | 6   | target_speed  | v_des                                           | [0, 0.5]       | m/s   |

    Values are clipped to the bounds. With ``obs_noise > 0`` Gaussian noise with the
    standard deviations in ``observation.OBS_NOISE_STD`` (times ``obs_noise``) is
    added to the measured fields. Nothing about the payload, other robots or N is
    observed.

    ## Action space (per agent, ``Box(-1, 1, (3,))``, float32; names in ``ACTION_FIELDS``)
    | idx | field              | torque at +-1                     | unit |
    |-----|--------------------|-----------------------------------|------|
    | 0   | right_wheel_torque | ``robot.wheel_torque_limit`` (0.04) | N m  |
    | 1   | left_wheel_torque  | ``robot.wheel_torque_limit`` (0.04) | N m  |
    | 2   | arm_torque         | ``robot.arm_torque_limit`` (0.15)   | N m  |

    Out-of-range actions are clipped to [-1, 1]. An action that is not 3 finite
    numbers raises ``ActionError``. A live agent missing from the action dict applies
    zero torque.

    ## Reward (shared team reward, the same for every agent)
    With u the target direction, v the payload CoM velocity, a the actions and
    sigma = ``speed_scale`` * max(v_des, 0.05) (the formulas are ``task.reward_terms``):

    ```
    reward      = speed + direction + yaw_rate + effort + action_rate + arm_limit + grasp_force
    speed       =  w_speed       * exp(-((v.u - v_des)/sigma)^2)
    direction   =  w_direction   * exp(-((v x u)/sigma)^2) * clip(v.u / (p v_des), 0, 1)
    yaw_rate    = -w_yaw_rate    * omega_z^2
    effort      = -w_effort      * mean(a^2)
    action_rate = -w_action_rate * mean((a - a_prev)^2)    (0 on an episode's first step)
    arm_limit   = -w_arm_limit   * mean(clip((|phi|/phi_max - m)/(1 - m), 0, 1)^2)
    grasp_force = -w_grasp_force * max_i |F_i,xy| / (m_p g / N)
    ```

    The terms are returned in ``infos[agent]["reward_<term>"]`` (``task.info_reward_terms(info)``
    gathers them into a dict) and sum exactly to the reward. Their weights are
    ``TransportConfig.reward`` (``RewardWeights``: 1, 1, 1, 0.05, 0, 0.5, 0; ``speed_scale``
    0.25, margin m = 0.8, ``progress_saturation`` p = 0.5). The direction term is
    weighted by progress along u, so a payload at rest earns neither tracking term, and
    p = 0.5 makes their sum symmetric about v_des. The action-rate term (off by default)
    prices torque chatter.

    ## Episode end
    Termination (``infos[agent]["termination_code"]``: 0 while running or truncated, else
    ``TERMINATION_CODES[reason]``; the name is ``env.termination_reason``, and
    ``task.termination_name(code)``): ``"tip_over"`` (a core
    tilted beyond ``tip_angle_deg``), ``"payload_drop"`` (payload more than
    ``payload_drop_m`` below its start height), ``"payload_grounded"`` (the payload
    touches the floor, by MuJoCo's collision on the step's end state;
    ``end_on_payload_grounded=False`` turns this ending off, and the metric
    ``payload_grounded_fraction`` counts the steps in contact either way),
    ``"unstable"`` (non-finite state, MuJoCo's bad-acceleration warning, or any velocity
    above 50 m/s or rad/s, a wheel's spin counted as its rim speed; the last finite
    observation is returned, so no NaN is ever observed). Truncation: after
    ``duration_s`` of simulated time, or after ``max_cycles``
    control steps when that is given (it then wins over ``duration_s``). Either way every
    agent finishes at once.

    ## Layouts
    ``even`` spreads the grasp points evenly (by arc length) around the boundary, each arm
    along the inward normal, phi = 0. ``random`` (seeded by ``reset``) jitters them by up
    to 30% of the spacing, turns each arm up to +-45 deg off the inward normal and draws
    phi uniformly in +-60 deg; the heading follows. ``explicit`` takes ``placements``.
    The core is placed at grasp point - arm vector, so the holonomic constraint holds
    exactly at reset. A layout is accepted only if no two robots touch and, with the
    payload's weight shared over the grasps as on identical compliant supports, every
    robot keeps at least 60% (``layout.STATIC_TIP_MARGIN``) of its unloaded tipping moment
    (``layout.static_load_problem``). A random layout that fails is redrawn (up to 100
    times); an even or explicit one is refused with a ``ConfigError`` naming the robot.

    ## Infos
    Each agent gets its own dict, and every value in it is a plain number:
    ``reward_<term>`` (float) for each name in
    ``task.REWARD_TERMS`` and ``termination_code`` (int). ``reset`` returns the same keys,
    all zero.

    ## Arguments
    ``TransportEnv(config=None, render_mode=None, max_cycles=None, **fields)``: ``fields``
    are ``TransportConfig`` fields; given with ``config`` they override it. ``max_cycles``
    is PettingZoo's name for the episode length in control steps; when given it sets
    ``duration_s = max_cycles * control_dt`` and so wins over any ``duration_s``.
    ``render_mode="rgb_array"`` makes ``render()`` return an (H, W, 3) uint8 frame;
    ``"human"`` opens and refreshes a MuJoCo viewer, held to real time (without a display
    ``render()`` raises ``RuntimeError``, and ``metadata["render_modes"]`` omits it).

    Angles are in degrees at this edge and in radians inside.

    | field | default | meaning |
    |---|---|---|
    | ``n_robots`` | 8 | N, 2-32 |
    | ``payload_shape`` | ``"disk"`` | ``"disk"``, ``"rectangle"`` or ``"polygon"`` |
    | ``payload_size`` | 0.5 to N = 8, then N x 0.0625 | disk radius; ``[l, w]``; or ``[[x, y], ...]`` (m) |
    | ``payload_mass`` | min(1, 0.75 x 0.4 x N) | kg, at most 0.4 kg x N (the carrying capacity) |
    | ``payload_inertia`` | 0.33 | yaw inertia about the CoM, kg m^2 (independent of the shape) |
    | ``payload_com_offset`` | [0, 0] | CoM from the shape's origin, m (unknown to the controller) |
    | ``target_speed`` | 0.2 | m/s, in (0, 0.5] |
    | ``target_heading_deg`` | 30 | direction of transport, deg |
    | ``layout`` | ``"random"`` | ``"even"``, ``"random"`` (seeded by ``reset``), ``"explicit"`` |
    | ``placements`` | none | ``"explicit"``: ``grasp_point``, ``arm_angle_deg``, ``heading_deg`` per robot|
    | ``duration_s`` | 30 | episode length, s |
    | ``control_dt`` | 0.01 | control period, s (<= 0.01; a multiple of ``physics_dt``) |
    | ``physics_dt`` | 0.002 | MuJoCo step, s (implicitfast, elliptic cones) |
    | ``obs_noise`` | 0 | sensor-noise scale |
    | ``schedule`` | none | legs of ``start_s``, ``target_speed``, ``target_heading_deg`` (first: the start) |
    | ``motor_failures`` | [] | ``[{"robot": i, "time_s": t}]``: robot i's motors go limp at t |
    | ``mass_change`` | none | ``{"time_s": t, "factor": k}``: payload mass and inertia x k at t |
    | ``grasp_enabled`` | true | false leaves the robots free (kinematics tests) |
    | ``tip_angle_deg``, ``payload_drop_m`` | 30, 0.05 | termination thresholds |
    | ``end_on_payload_grounded`` | true | a payload touching the floor ends the episode |
    | ``robot`` | ``RobotSpec()`` | the robot design (below) |
    | ``reward`` | ``RewardWeights()`` | reward weights |

    The ``payload_size`` default is a disk's; a rectangle or polygon must give its own.
    Every value is validated; a bad one raises ``ConfigError`` naming the field and the
    allowed range. ``TransportConfig.from_json(path)`` loads a JSON object of these
    fields; an unknown key is an error.

    ## The robot (``RobotSpec``, SI)
    | quantity | value | quantity | value |
    |---|---|---|---|
    | wheel radius r | 0.03 m | half track (centre to wheel) | 0.075 m |
    | core mass | 1.0 kg | wheel mass | 0.04 kg each |
    | arm length l (pivot to grasp) | 0.10 m | arm mass (uniform rod) | 0.06 kg |
    | chassis | 0.16 x 0.12 x 0.04 m | casters | 4, at (+-0.07, +-0.05) m |
    | grasp height | 0.08 m | arm range | +-81 deg (0.9 x 90 deg) |
    | wheel / arm torque limit | 0.04 / 0.15 N m | wheel / arm viscous friction | 0.002 / 0.01 N m s/rad |
    | tyre friction | 1.0 | payload capacity | 0.4 kg per robot |
    | wheel rolling resistance C_rr | 0 (off) | | |

    The arm's joint stop is compiled ``scene.ARM_STOP_COMPLIANCE`` (0.57 deg) inside
    +-81 deg, because MuJoCo's soft stops let a pressed arm go a little past its range.
    The robots hold the payload's weight on their arm tips (no gravity compensation); the
    config refuses a payload above 0.4 kg x N.

    ## Rolling resistance
    With ``robot.wheel_rolling_resistance`` C_rr > 0 each drive wheel feels a moment
    ``C_rr r F_n`` against its rolling, applied before every physics step, with ``F_n``
    the wheel's vertical contact force of the step before (from ``cfrc_ext``), faded out
    below a 5 mm/s rim speed and never more than stops the wheel within the step. No
    controller model includes it.
    ``tests/test_rolling_resistance.py`` holds the steady drag of a driven robot to
    ``C_rr F_n`` within 0.1% from 0.08 to 0.32 m/s (measured: within 0.07%).

    MuJoCo's own rolling friction (``condim`` 6) is not used: it raises a rolling wheel's
    normal force, and the drag with it, to 2.8-6.2 times ``C_rr F_n``
    (``python scripts/rolling_friction_probe.py``).

    ## Events
    ``schedule`` switches the target (speed and direction) at given times; the
    observations and the reward follow the leg in force. ``motor_failures`` zero a
    robot's motor commands from a given time (the agent still acts; its commands are
    ignored, and its arm keeps holding on). ``mass_change`` scales the payload's mass and
    inertia at a given time; ``reset`` restores them.

    ## Global state
    ``state()`` is a flat float32 vector named by ``state_fields(N)`` (payload pose
    and velocity, robot poses, grasp forces); ``global_state()`` returns the same as a
    ``GlobalState``. ``model`` and ``data`` expose MuJoCo's structures for reading.

    ## Version History
    One line a version; what changed and why: [CHANGELOG.md](../CHANGELOG.md).

    * v3: grasp forces and wheel loads from MuJoCo's ``cfrc_ext``, so the vector env runs
      rolling resistance and every reward term; a wheel's load is its vertical contact
      force only; events fire by control-step count.
    * v2: the rolling-resistance moment cannot reverse a wheel; ``unstable`` compares a
      wheel's spin as its rim speed.
    * v1: hinge grasps and stiffer contacts, layouts checked for static load,
      ``payload_grounded``, defaults for every N, per-agent info dicts of numbers.
    * v0: initial release.
    """

    metadata = {"name": "transport_v3", "render_modes": ["human", "rgb_array"], "render_fps": 100,
                "is_parallelizable": True}

    def __init__(self, config: TransportConfig | None = None, render_mode: str | None = None,
                 max_cycles: int | None = None, **fields: Any):
        if config is None:
            check_fields("config", fields, TransportConfig)
            config = TransportConfig(**fields)
        elif not isinstance(config, TransportConfig):
            raise ConfigError(f"config must be a TransportConfig (TransportConfig.from_dict and from_json "
                              f"build one; or pass its fields as keywords), got {type(config).__name__}")
        elif fields:
            config = config.replace(**fields)
        if max_cycles is not None:
            config = config.replace(duration_s=_max_cycles_duration(max_cycles, config.control_dt))
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ConfigError(f"render_mode must be None, 'human' or 'rgb_array', got {render_mode!r}")
        self.config = config
        self.render_mode = render_mode
        self.metadata = {
            **self.metadata,
            "render_fps": round(1.0 / config.control_dt),
            "render_modes": ["human", "rgb_array"] if display_available() else ["rgb_array"],
        }
        self.physics = TransportPhysics(config)
        self.possible_agents = [f"robot_{i}" for i in range(config.n_robots)]
        self.agents: list[str] = []
        self._agent_index = {a: i for i, a in enumerate(self.possible_agents)}
        self._obs_space = observation_space(config)
        self._action_spaces = {
            a: spaces.Box(-1.0, 1.0, (len(ACTION_FIELDS),), dtype=np.float32)
            for a in self.possible_agents
        }
        self._observation_spaces = {a: self._obs_space for a in self.possible_agents}
        self.state_space = spaces.Box(-np.inf, np.inf, (len(state_fields(config.n_robots)),),
                                      dtype=np.float32)
        self._rng = np.random.default_rng()
        # Derived constants of the hot path, computed once.
        self._frame_skip = config.frame_skip
        self._max_steps = config.max_steps
        self._target_speed, self._target_heading = config.target_at(0.0)
        self._events = bool(config.motor_failures or config.mass_change)
        if config.mass_change is not None:
            body = self.physics.payload_body
            self._payload_mass0 = float(self.model.body_mass[body])
            self._payload_inertia0 = self.model.body_inertia[body].copy()
        self._tip_cos = math.cos(math.radians(config.tip_angle_deg))
        self._drop_limit = config.payload_drop_m if config.grasp_enabled else math.inf
        self._end_on_ground = config.grasp_enabled and config.end_on_payload_grounded
        self._arm_limit = config.robot.arm_limit
        self._renderer = None
        self._termination_reason: str | None = None
        self._step_count = 0
        self._last_obs: np.ndarray | None = None
        self._last_act: np.ndarray | None = None  # for the action-rate reward term
        self.layout: Layout | None = None

    # --------------------------------------------------------------- PettingZoo API
    @property
    def model(self) -> mujoco.MjModel:
        return self.physics.model

    @property
    def data(self) -> mujoco.MjData:
        return self.physics.data

    def observation_space(self, agent: str) -> spaces.Box:
        # Spaces are built once in __init__: the same object comes back every call.
        return self._observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Box:
        return self._action_spaces[agent]

    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._rng = np.random.default_rng(check_int_range("seed", seed, 0))
        self._place_robots()
        self._target_speed, self._target_heading = self.config.target_at(0.0)
        if self.config.mass_change is not None:  # undo a change made last episode
            self._set_payload_mass_factor(1.0)
        self.agents = list(self.possible_agents)
        self._step_count = 0
        self._last_act = None
        self._bad_acc = self.physics.warning_count(mujoco.mjtWarning.mjWARN_BADQACC)
        self._termination_reason = None
        obs = self._observe()
        info = task.step_info(dict.fromkeys(task.REWARD_TERMS, 0.0), None)
        # A dict per agent: wrappers write into them (SuperSuit's terminal_observation).
        return self._per_agent(obs), {a: dict(info) for a in self.agents}

    def step(self, actions: dict[str, Any]):
        if not self.agents:
            raise RuntimeError("step() called on a finished episode; call reset() first")
        act = self._action_array(actions)
        phys = self.physics
        if self._events:
            self._apply_events(act)
        phys.set_controls(act)
        phys.step(self._frame_skip)
        self._step_count += 1
        if self.config.schedule is not None:
            self._target_speed, self._target_heading = self.config.target_at_step(self._step_count)

        bad_acc = phys.warning_count(mujoco.mjtWarning.mjWARN_BADQACC)
        finite = phys.is_finite()
        proprio = phys.proprioception() if finite else None
        reason = task.termination_reason(
            finite,
            peak_speed=float(phys.peak_speed_of(phys.data.qvel)) if finite else math.inf,
            new_bad_acc_warnings=bad_acc - self._bad_acc,
            min_uprightness=float(proprio.uprightness.min()) if finite else -1.0,
            payload_height_drop=phys.payload_drop() if finite else 0.0,
            tip_cos=self._tip_cos,
            payload_drop_limit=self._drop_limit,
            payload_grounded=finite and self._end_on_ground and phys.payload_floor_contact(),
        )
        self._bad_acc = bad_acc
        if reason == task.UNSTABLE:
            obs = self._last_obs
            terms = dict.fromkeys(task.REWARD_TERMS, 0.0)
        else:
            obs = self._observe(proprio)
            terms = self._reward_terms(act, proprio.arm_angle)
        self._last_act = act
        reward = task.sum_terms(terms)
        terminated = reason is not None
        truncated = not terminated and self._step_count >= self._max_steps
        self._termination_reason = reason
        info = task.step_info(terms, reason)
        agents = self.agents
        result = (
            self._per_agent(obs),
            dict.fromkeys(agents, reward),
            dict.fromkeys(agents, terminated),
            dict.fromkeys(agents, truncated),
            {a: dict(info) for a in agents},  # one dict per agent, never shared
        )
        if terminated or truncated:
            self.agents = []
        return result

    def state(self) -> np.ndarray:
        return self.global_state().flat()

    def render(self):
        if self.render_mode is None:
            return None
        if self._renderer is None:
            from transport_env.rendering import FrameRenderer, HumanViewer

            if self.render_mode == "human":
                self._renderer = HumanViewer(self.model, self.data)
            else:
                self._renderer = FrameRenderer(self.model)
        return self._renderer.render(self.data)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def observe(self) -> dict[str, np.ndarray]:
        """Observations of the current MuJoCo state, e.g. after editing ``data`` by hand
        and calling ``mujoco.mj_forward``. Noise, if configured, is drawn afresh."""
        return dict(zip(self.possible_agents, self._observe(), strict=True))

    # --------------------------------------------------------------- global quantities
    def global_state(self) -> GlobalState:
        p = self.physics
        n = self.config.n_robots
        if self.config.grasp_enabled:
            com = p.payload_com()
            yaw = p.payload_yaw()
            vel = p.payload_com_velocity()[:2]
            yaw_rate = float(p.payload_angular_velocity()[2])
            forces = p.grasp_forces()
        else:
            com, yaw, vel, yaw_rate, forces = np.zeros(3), 0.0, np.zeros(2), 0.0, np.zeros((n, 3))
        return GlobalState(
            time_s=float(p.data.time),
            payload_position=com,
            payload_yaw=yaw,
            payload_velocity=vel,
            payload_yaw_rate=yaw_rate,
            robot_positions=p.core_positions()[:, :2],
            robot_headings=p.headings(),
            grasp_forces=forces,
        )

    @property
    def termination_reason(self) -> str | None:
        """Name of the reason the last step terminated the episode (None: it did not).

        The infos carry it as the number ``termination_code``; this is the readable form."""
        return self._termination_reason

    @property
    def target_heading(self) -> float:
        """The direction every robot is told to transport along, now, rad (the paper's gamma)."""
        return self._target_heading

    @property
    def target_speed(self) -> float:
        """v_des, m/s, in force now (it changes along a ``schedule``)."""
        return self._target_speed

    # --------------------------------------------------------------- internals
    def _apply_events(self, act: np.ndarray) -> None:
        """Scheduled faults: limp motors (their commands are zeroed) and payload mass."""
        k = self._step_count  # steps taken before this one (config.event_step)
        for failure in self.config.motor_failures:
            if k >= self.config.event_step(failure.time_s):
                act[failure.robot] = 0.0
        change = self.config.mass_change
        if change is not None and k >= self.config.event_step(change.time_s) and not self._mass_changed:
            self._set_payload_mass_factor(change.factor)

    def _set_payload_mass_factor(self, factor: float) -> None:
        # MuJoCo recomputes composite inertias from body_mass/body_inertia every step.
        body = self.physics.payload_body
        self.model.body_mass[body] = self._payload_mass0 * factor
        self.model.body_inertia[body] = self._payload_inertia0 * factor
        self._mass_changed = factor != 1.0

    def _place_robots(self) -> None:
        """Draw a layout whose robots do not touch (MuJoCo's collision check decides) and
        can hold the payload statically (``layout.static_load_problem``). A random layout
        is redrawn; an even or explicit one that fails is refused with the reason."""
        tries = RANDOM_LAYOUT_TRIES if self.config.layout == "random" else 1
        problem = None
        for _ in range(tries):
            self.layout = make_layout(self.config, self._rng)
            if self.config.grasp_enabled:
                problem = static_load_problem(self.config, self.layout)
                if problem is not None:
                    continue
            self.physics.reset(self.layout)
            contacts = self.physics.robot_contacts()
            if not contacts:
                return
            problem = None
        if problem is not None:
            raise ConfigError(f"layout={self.config.layout!r} cannot carry the payload "
                              f"({self.config.payload_mass:g} kg, n_robots={self.config.n_robots})"
                              + (f" in {tries} draws; last draw: " if tries > 1 else ": ") + problem)
        raise_overlap(self.config, contacts)

    def _per_agent(self, obs: np.ndarray) -> dict[str, np.ndarray]:
        # All agents live and finish together, so agents == possible_agents here.
        return dict(zip(self.agents, obs, strict=True))

    def _observe(self, proprio: Proprioception | None = None) -> np.ndarray:
        own = proprio if proprio is not None else self.physics.proprioception()
        obs = build_observations(
            heading_rel=own.heading - self.target_heading,
            yaw_rate=own.yaw_rate,
            forward_speed=own.forward_speed,
            arm_angle=own.arm_angle,
            arm_rate=own.arm_rate,
            target_speed=self.target_speed,
            space=self._obs_space,
            noise_scale=self.config.obs_noise,
            rng=self._rng,
        )
        self._last_obs = obs
        return obs

    def _reward_terms(self, act: np.ndarray, arm_angles: np.ndarray) -> dict[str, float]:
        if self.config.grasp_enabled:
            v, w = self.physics.payload_motion()
            motion = task.PayloadMotion(v[:2], float(w[2]))
        else:
            motion = task.PayloadMotion(np.zeros(2), 0.0)
        share = None
        if self.config.reward.grasp_force:
            # Read only when asked for: the constraint rows cost a few us per robot.
            share = (np.linalg.norm(self.physics.grasp_forces()[:, :2], axis=-1)
                     / self.physics.payload_weight_share())
        terms = task.reward_terms(
            motion, self._target_speed, self._target_heading, act, arm_angles,
            self._arm_limit, self.config.reward, previous_actions=self._last_act, grasp_share=share,
        )
        return {name: float(value) for name, value in terms.items()}

    def _action_array(self, actions: dict[str, Any]) -> np.ndarray:
        n_fields = len(ACTION_FIELDS)
        if len(actions) == len(self.possible_agents) and all(
            a == b for a, b in zip(actions, self.possible_agents, strict=True)
        ):
            # Fast path: every agent, in order (what training loops send).
            try:
                act = real_array(list(actions.values()))  # a new array: clipped in place below
            except (TypeError, ValueError):  # the slow path below names the agent
                act = None
            if act is not None and act.shape == (len(actions), n_fields) and math.isfinite(act.sum()):
                np.minimum(np.maximum(act, -1.0, out=act), 1.0, out=act)
                return act
        act = np.zeros((self.config.n_robots, n_fields))
        for agent, a in actions.items():
            i = self._agent_index.get(agent)
            if i is None:
                raise ActionError(f"unknown agent {agent!r}; agents are {self.possible_agents}")
            try:
                arr = real_array(a)
            except (TypeError, ValueError):
                raise ActionError(f"action for {agent} must be {n_fields} numbers "
                                  f"({', '.join(ACTION_FIELDS)}), got {a!r}") from None
            if arr.shape != (n_fields,):
                raise ActionError(
                    f"action for {agent} must have shape ({n_fields},) "
                    f"({', '.join(ACTION_FIELDS)}), got shape {arr.shape}"
                )
            if not np.isfinite(arr).all():
                raise ActionError(f"action for {agent} must be finite, got {arr.tolist()}")
            act[i] = arr
        np.clip(act, -1.0, 1.0, out=act)
        return act


def _max_cycles_duration(max_cycles: Any, control_dt: float) -> float:
    """``duration_s`` for an episode of ``max_cycles`` control steps."""
    if isinstance(max_cycles, bool) or not isinstance(max_cycles, int | np.integer) or max_cycles < 1:
        raise ConfigError(f"max_cycles must be a whole number of control steps >= 1, got {max_cycles!r}")
    return int(max_cycles) * control_dt


def raise_overlap(config: TransportConfig, contacts: list[tuple[int, int]]) -> None:
    pairs = ", ".join(f"robot_{a}/robot_{b}" for a, b in contacts[:4])
    raise ConfigError(
        f"layout={config.layout!r} puts robots in contact ({pairs}) for n_robots={config.n_robots}; "
        f"the payload boundary is too short for them: increase payload_size or lower n_robots"
    )
