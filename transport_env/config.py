"""Task configuration: frozen dataclasses, validated on construction.

A scenario file is a JSON object whose keys are ``TransportConfig`` fields. Angles are in
degrees here, at the user's edge; inside the package they are radians. Validation follows
the fields: ``errors.coerce_fields`` gives each its annotated type (nested dataclasses from
dicts, tuples from lists) and runs its ``valid(...)`` check, so a new field is one line;
``__post_init__`` keeps only the checks that relate several fields.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from transport_env.defaults import default_payload_mass, default_payload_radius
from transport_env.errors import (
    ConfigError,
    check_body,
    check_bool,
    check_choice,
    check_fields,
    check_finite,
    check_int_range,
    check_positive,
    check_range,
    checked,
    coerce_fields,
    convert,
    valid,
)
from transport_env.geometry import payload_outline
from transport_env.robot import RobotSpec

MIN_ROBOTS = 2
MAX_ROBOTS = 32
PAYLOAD_SHAPES = ("disk", "rectangle", "polygon")
LAYOUTS = ("even", "random", "explicit")
MAX_TARGET_SPEED = 0.5
"""m/s. Above this the wheel motors (torque limit against axle friction) cannot follow."""
MAX_TIME_S = 1e5
_TIME = valid(check_range, 0.0, MAX_TIME_S)
_FINITE = valid(check_finite)
_NON_NEGATIVE = valid(check_range, 0.0, math.inf)


@checked("placements[].")
class Placement:
    """One robot's explicit initial placement.

    Attributes:
        grasp_point: (x, y) of the grasp on the payload boundary, payload frame, m.
        arm_angle_deg: arm angle phi relative to the robot's heading, deg.
        heading_deg: the robot's heading in the world frame, deg.
    """

    grasp_point: tuple[float, float]
    arm_angle_deg: float = field(metadata=_FINITE)
    heading_deg: float = field(metadata=_FINITE)


@checked("schedule[].")
class Segment:
    """One straight leg of a transport schedule (paper section II's extension).

    Attributes:
        start_s: time the leg begins, s; the first leg begins at 0.
        target_speed: v_des during the leg, m/s.
        target_heading_deg: gamma during the leg, deg.
    """

    start_s: float = field(metadata=_TIME)
    target_speed: float = field(metadata=valid(check_range, 0.0, MAX_TARGET_SPEED))
    target_heading_deg: float = field(metadata=_FINITE)


@checked("motor_failures[].")
class MotorFailure:
    """From ``time_s`` on, robot ``robot``'s motors are limp (zero torque); its arm holds on.

    Attributes:
        robot: index of the failing robot.
        time_s: time of the failure, s.
    """

    robot: int = field(metadata=valid(check_int_range, 0, MAX_ROBOTS - 1))
    time_s: float = field(metadata=_TIME)


@checked("mass_change.")
class MassChange:
    """At ``time_s`` the payload's mass and inertia are multiplied by ``factor``.

    Attributes:
        time_s: time of the change, s.
        factor: multiplier of the payload's mass and inertia.
    """

    time_s: float = field(metadata=_TIME)
    factor: float = field(metadata=valid(check_range, 0.1, 10.0))


@checked("reward.")
class RewardWeights:
    """Weights of the named reward terms (see ``transport_env.task``).

    Attributes:
        speed: weight of the payload speed-tracking term.
        direction: weight of the payload direction-tracking term.
        yaw_rate: weight of the payload yaw-rate penalty.
        effort: weight of the mean squared normalised action penalty.
        action_rate: weight of the penalty on the mean squared step-to-step change of
            the normalised actions (0: off, the v0 default).
        arm_limit: weight of the penalty for arms near their joint limit.
        speed_scale: speed error, as a fraction of the target speed, at which the
            tracking terms have fallen to exp(-1).
        arm_margin: fraction of the arm range beyond which the arm-limit penalty starts.
        progress_saturation: fraction of v_des at which the direction term's progress
            weight reaches 1, in [0.05, 1]. At 1.0 (v0's default) the weight still rises
            at v_des: running slow by e costs e, fast only (e/sigma)^2, so a learner's
            optimum lies above v_des; below 1 the weight is flat there and it is v_des.
            Default 0.5 since transport_v1 (symmetric about v_des).
        grasp_force: weight of the penalty on the team's peak horizontal grasp force, as
            a multiple of the even weight share m g / N (0: off, the default). Computed
            from the global state, for training only: the policy still sees its own
            observation. Serial env only (the vector env cannot read constraint forces).
    """

    speed: float = field(default=1.0, metadata=_NON_NEGATIVE)
    direction: float = field(default=1.0, metadata=_NON_NEGATIVE)
    yaw_rate: float = field(default=1.0, metadata=_NON_NEGATIVE)
    effort: float = field(default=0.05, metadata=_NON_NEGATIVE)
    action_rate: float = field(default=0.0, metadata=_NON_NEGATIVE)
    arm_limit: float = field(default=0.5, metadata=_NON_NEGATIVE)
    speed_scale: float = field(default=0.25, metadata=valid(check_positive))
    arm_margin: float = field(default=0.8, metadata=valid(check_range, 0.0, 0.99))
    progress_saturation: float = field(default=0.5, metadata=valid(check_range, 0.05, 1.0))
    grasp_force: float = field(default=0.0, metadata=_NON_NEGATIVE)


@dataclass(frozen=True)
class TransportConfig:
    """Everything that defines a transport task. Validated on construction.

    Attributes:
        n_robots: number of robots N, in [2, 32].
        payload_shape: "disk", "rectangle" or "polygon".
        payload_size: disk radius (m); [length, width] of a rectangle (m); or a
            convex polygon's vertex list [[x, y], ...] (m), about its own origin. None (a
            disk only): ``defaults.default_payload_radius(n_robots)``.
        payload_mass: payload mass, kg; at most ``robot.payload_capacity * n_robots``.
            None: ``defaults.default_payload_mass`` (1 kg, at most 75% of capacity).
        payload_inertia: payload yaw moment of inertia about its centre of mass, kg m^2.
        payload_com_offset: [x, y] of the centre of mass from the shape's origin, m (the
            controller never sees it).
        target_speed: desired payload speed v_des, m/s, in [0, 0.5].
        target_heading_deg: desired direction of transport gamma, world frame, deg.
        layout: "even", "random" (seeded by ``reset(seed=...)``) or "explicit".
        placements: per-robot ``Placement``s; for, and only for, ``layout="explicit"``.
        duration_s: episode length; the episode is truncated after it, s.
        control_dt: control period, s; a multiple of ``physics_dt``, at most 0.01 (the
            adaptive controller chatters at 0.02).
        physics_dt: MuJoCo time step, s.
        obs_noise: scale of Gaussian sensor noise; 1.0 gives the standard deviations
            in ``transport_env.observation.OBS_NOISE_STD``; 0 disables noise.
        schedule: optional legs (``Segment``) of a piecewise-straight transport; robots
            are told only the current leg's speed and heading. It replaces
            ``target_speed``/``target_heading_deg``, which must equal its first leg.
        motor_failures: robots whose motors go limp at a given time (``MotorFailure``).
        mass_change: an optional change of the payload's mass (``MassChange``).
        grasp_enabled: attach the arms to the payload; False leaves the robots free and
            builds no payload (to test kinematics and dynamics).
        tip_angle_deg: a robot tilted further than this from upright has tipped over
            and ends the episode, deg.
        payload_drop_m: the episode ends if the payload falls this far below its start, m.
        end_on_payload_grounded: a payload touching the floor ends the episode
            (``payload_grounded``); False lets it go on. The share of steps in contact is
            measured either way (``EpisodeMetrics.payload_grounded_fraction``).
        robot: the robot design, ``RobotSpec``.
        reward: reward weights, ``RewardWeights``.
    """

    n_robots: int = field(default=8, metadata=valid(check_int_range, MIN_ROBOTS, MAX_ROBOTS))
    payload_shape: str = field(default="disk", metadata=valid(check_choice, PAYLOAD_SHAPES))
    payload_size: Any = None  # None: transport_env.defaults.default_payload_radius (a disk)
    payload_mass: float | None = None  # None: transport_env.defaults.default_payload_mass
    payload_inertia: float = field(default=0.33, metadata=valid(check_body, 1e-9))
    payload_com_offset: tuple[float, float] = (0.0, 0.0)
    target_speed: float = field(default=0.2, metadata=valid(check_range, 0.0, MAX_TARGET_SPEED))
    target_heading_deg: float = field(default=30.0, metadata=_FINITE)
    layout: str = field(default="random", metadata=valid(check_choice, LAYOUTS))
    placements: tuple[Placement, ...] | None = None
    duration_s: float = 30.0  # checked with control_dt, in __post_init__
    control_dt: float = 0.01
    physics_dt: float = field(default=0.002, metadata=valid(check_range, 1e-4, 0.005))
    obs_noise: float = field(default=0.0, metadata=valid(check_range, 0.0, 100.0))
    schedule: tuple[Segment, ...] | None = None
    motor_failures: tuple[MotorFailure, ...] = ()
    mass_change: MassChange | None = None
    grasp_enabled: bool = field(default=True, metadata=valid(check_bool))
    tip_angle_deg: float = field(default=30.0, metadata=valid(check_range, 1.0, 90.0))
    payload_drop_m: float = field(default=0.05, metadata=valid(check_positive))
    end_on_payload_grounded: bool = field(default=True, metadata=valid(check_bool))
    robot: RobotSpec = field(default_factory=RobotSpec)
    reward: RewardWeights = field(default_factory=RewardWeights)

    def __post_init__(self) -> None:
        # Types and single-field ranges first (in field order), then what relates fields.
        coerce_fields(self)
        if self.payload_size is None:
            if self.payload_shape != "disk":
                raise ConfigError(f"payload_size is required for payload_shape={self.payload_shape!r}")
            object.__setattr__(self, "payload_size", default_payload_radius(self.n_robots))
        object.__setattr__(self, "payload_size", payload_outline(self.payload_shape, self.payload_size))
        if self.payload_mass is None:
            object.__setattr__(self, "payload_mass", default_payload_mass(self.n_robots, self.robot))
        check_body("payload_mass", self.payload_mass, 1e-6)
        capacity = self.payload_capacity
        if self.payload_mass > capacity + 1e-12:
            raise ConfigError(f"payload_mass must be in (0, {capacity:g}] kg for n_robots={self.n_robots} "
                              f"(robot.payload_capacity = {self.robot.payload_capacity} kg per robot), "
                              f"got {self.payload_mass!r}")
        self._check_placements()
        check_range("control_dt", self.control_dt, self.physics_dt, 0.01)
        ratio = self.control_dt / self.physics_dt
        if abs(ratio - round(ratio)) > 1e-9:
            raise ConfigError(f"control_dt must be a whole multiple of physics_dt={self.physics_dt}, "
                              f"got {self.control_dt}")
        check_range("duration_s", self.duration_s, self.control_dt, MAX_TIME_S)
        self._check_events()

    def _check_events(self) -> None:
        legs = self.schedule
        if legs is not None:
            if not legs:
                raise ConfigError("schedule must have at least one leg, or be null")
            starts = [leg.start_s for leg in legs]
            if starts[0] != 0.0:
                raise ConfigError(f"schedule[0].start_s must be 0, got {starts[0]}")
            if any(b <= a for a, b in zip(starts, starts[1:], strict=False)):
                raise ConfigError(f"schedule start_s values must increase, got {starts}")
            first = (legs[0].target_speed, legs[0].target_heading_deg)
            if first != (self.target_speed, self.target_heading_deg):
                raise ConfigError(f"target_speed and target_heading_deg must equal schedule[0]'s {first}; "
                                  "TransportConfig.with_schedule(...) sets them")
        for f in self.motor_failures:
            if f.robot >= self.n_robots:
                raise ConfigError(f"motor_failures[].robot must be in [0, {self.n_robots - 1}], "
                                  f"got {f.robot}")
        change = self.mass_change
        if change is not None and self.payload_mass * change.factor > self.payload_capacity + 1e-12:
            raise ConfigError(f"mass_change.factor must keep the payload within capacity "
                              f"{self.payload_capacity:g} kg; {self.payload_mass} kg x {change.factor} "
                              "is more")

    @classmethod
    def with_schedule(cls, legs, **fields: Any) -> TransportConfig:
        """A config whose target follows ``legs`` (Segments or dicts)."""
        return cls(**schedule_fields(legs), **fields)

    def target_at(self, time_s: float) -> tuple[float, float]:
        """(v_des m/s, gamma rad) in force at ``time_s``."""
        if self.schedule is None:
            return self.target_speed, self.target_heading
        leg = next((leg for leg in reversed(self.schedule) if leg.start_s <= time_s + 1e-9), self.schedule[0])
        return leg.target_speed, math.radians(leg.target_heading_deg)

    def _check_placements(self) -> None:
        if self.layout != "explicit":
            if self.placements is not None:
                raise ConfigError("placements are only accepted with layout='explicit'")
            return
        if self.placements is None:
            raise ConfigError("layout='explicit' needs placements, one per robot")
        if len(self.placements) != self.n_robots:
            raise ConfigError(f"placements must have n_robots={self.n_robots} entries, "
                              f"got {len(self.placements)}")
        limit = self.robot.arm_limit_deg
        for i, p in enumerate(self.placements):
            check_range(f"placements[{i}].arm_angle_deg", p.arm_angle_deg, -limit, limit)

    @property
    def payload_capacity(self) -> float:
        """The heaviest payload the robots carry: ``robot.payload_capacity * n_robots``, kg."""
        return self.robot.payload_capacity * self.n_robots

    @property
    def target_heading(self) -> float:
        """gamma, rad."""
        return math.radians(self.target_heading_deg)

    @property
    def frame_skip(self) -> int:
        """Physics steps per control step."""
        return int(round(self.control_dt / self.physics_dt))

    @property
    def max_steps(self) -> int:
        """Control steps per episode before truncation."""
        return int(round(self.duration_s / self.control_dt))

    def replace(self, **changes: Any) -> TransportConfig:
        """A copy with some fields changed, validated again. A payload mass or disk radius
        equal to its default (``transport_env.defaults``) stays a default: it is derived
        again, so ``TransportConfig().replace(n_robots=2)`` is ``TransportConfig(n_robots=2)``."""
        check_fields("config", changes, TransportConfig)
        if "payload_mass" not in changes and self.payload_mass == default_payload_mass(self.n_robots,
                                                                                       self.robot):
            changes["payload_mass"] = None
        disk = self.payload_shape == "disk" == changes.get("payload_shape", "disk")
        default_size = disk and self.payload_size == default_payload_radius(self.n_robots)
        if "payload_size" not in changes and default_size:
            changes["payload_size"] = None
        return dataclasses.replace(self, **changes)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TransportConfig:
        """Build from a plain dict (a parsed scenario file); unknown keys are an error."""
        if not isinstance(data, dict):
            raise ConfigError(f"a scenario must be a JSON object, got {type(data).__name__}")
        check_fields("config", data, cls)
        return cls(**data)

    @classmethod
    def from_json(cls, path: str | Path) -> TransportConfig:
        """Load a scenario file: a JSON object of ``TransportConfig`` fields."""
        try:
            data = json.loads(Path(path).read_text())
        except json.JSONDecodeError as exc:
            raise ConfigError(f"{path}: not valid JSON: {exc.msg} at line {exc.lineno} "
                              f"column {exc.colno}") from exc
        except (OSError, ValueError) as exc:  # ValueError: undecodable bytes, a NUL in the path
            raise ConfigError(f"{path!r}: cannot read the scenario file: {exc}") from exc
        return cls.from_dict(data)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict that ``from_dict`` turns back into an equal config."""
        return dataclasses.asdict(self)


def schedule_fields(legs) -> dict[str, Any]:
    """The config fields of a schedule of ``legs``: the legs and the first leg's target."""
    legs = convert(tuple[Segment, ...], legs, "schedule")
    target = {k: getattr(legs[0], k) for k in ("target_speed", "target_heading_deg")} if legs else {}
    return {"schedule": legs, **target}  # an empty schedule: TransportConfig refuses it

