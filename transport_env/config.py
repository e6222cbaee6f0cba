"""Task configuration: one frozen dataclass, validated on construction.

A scenario file is a JSON object whose keys are ``TransportConfig`` fields. Angles are
in degrees here, at the user's edge; everything inside the package is in radians.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from transport_env.errors import (
    ConfigError,
    check_choice,
    check_fields,
    check_finite,
    check_int_range,
    check_positive,
    check_range,
)
from transport_env.robot import RobotSpec

MIN_ROBOTS = 2
MAX_ROBOTS = 32
PAYLOAD_SHAPES = ("disk", "rectangle", "polygon")
LAYOUTS = ("even", "random", "explicit")
MAX_TARGET_SPEED = 0.5
"""m/s. Above this the wheel motors (torque limit against axle friction) cannot follow."""

# Defaults that work for every N (v1): TransportConfig(n_robots=n) constructs and resets
# for every n in [MIN_ROBOTS, MAX_ROBOTS] with every other field at its default.
PAPER_PAYLOAD_MASS = 1.0
"""kg, the paper's payload (section VI)."""
DEFAULT_CAPACITY_SHARE = 0.75
"""The default payload mass is the paper's 1 kg, capped at this share of the team's
capacity (``robot.payload_capacity * n_robots``): 0.6 kg for N = 2, 0.9 kg for N = 3,
1 kg from N = 4 on."""
PAPER_PAYLOAD_RADIUS = 0.5
"""m, the paper's disk (radius 0.5 m for 8 robots)."""
RIM_PER_ROBOT = 2 * math.pi * PAPER_PAYLOAD_RADIUS / 8
"""m of payload boundary per robot in the paper's scenario (0.39 m). The default disk's
radius is the paper's 0.5 m, or larger so that each robot keeps this much rim (from
N = 9 on; 2 m at N = 32): otherwise robots placed around a 0.5 m disk touch from about
N = 12 on."""


def default_payload_mass(n_robots: int, robot: RobotSpec) -> float:
    """kg: ``min(PAPER_PAYLOAD_MASS, DEFAULT_CAPACITY_SHARE * capacity * n_robots)``."""
    return round(min(PAPER_PAYLOAD_MASS, DEFAULT_CAPACITY_SHARE * robot.payload_capacity * n_robots), 9)


def default_payload_radius(n_robots: int) -> float:
    """m: ``max(PAPER_PAYLOAD_RADIUS, n_robots * RIM_PER_ROBOT / (2 pi))``."""
    return round(max(PAPER_PAYLOAD_RADIUS, n_robots * RIM_PER_ROBOT / (2 * math.pi)), 9)


@dataclass(frozen=True)
class Placement:
    """One robot's explicit initial placement.

    Attributes:
        grasp_point: (x, y) of the grasp on the payload boundary, in the payload's
            geometric frame, m.
        arm_angle_deg: arm angle phi relative to the robot's heading, deg.
        heading_deg: the robot's heading in the world frame, deg.
    """

    grasp_point: tuple[float, float]
    arm_angle_deg: float
    heading_deg: float

    def __post_init__(self) -> None:
        if len(self.grasp_point) != 2:
            raise ConfigError("placements[].grasp_point must be [x, y]")
        for v in self.grasp_point:
            check_finite("placements[].grasp_point", v)
        check_finite("placements[].arm_angle_deg", self.arm_angle_deg)
        check_finite("placements[].heading_deg", self.heading_deg)


@dataclass(frozen=True)
class Segment:
    """One straight leg of a transport schedule (paper section II's extension).

    Attributes:
        start_s: time the leg begins, s; the first leg begins at 0.
        target_speed: v_des during the leg, m/s.
        target_heading_deg: gamma during the leg, deg.
    """

    start_s: float
    target_speed: float
    target_heading_deg: float

    def __post_init__(self) -> None:
        check_range("schedule[].start_s", self.start_s, 0.0, 1e5)
        check_range("schedule[].target_speed", self.target_speed, 0.0, MAX_TARGET_SPEED)
        check_finite("schedule[].target_heading_deg", self.target_heading_deg)


@dataclass(frozen=True)
class MotorFailure:
    """From ``time_s`` on, every motor of robot ``robot`` is limp (zero torque); its arm
    keeps holding the payload.

    Attributes:
        robot: index of the failing robot.
        time_s: time of the failure, s.
    """

    robot: int
    time_s: float

    def __post_init__(self) -> None:
        check_int_range("motor_failures[].robot", self.robot, 0, MAX_ROBOTS - 1)
        check_range("motor_failures[].time_s", self.time_s, 0.0, 1e5)


@dataclass(frozen=True)
class MassChange:
    """At ``time_s`` the payload's mass and inertia are multiplied by ``factor``.

    Attributes:
        time_s: time of the change, s.
        factor: multiplier of the payload's mass and inertia.
    """

    time_s: float
    factor: float

    def __post_init__(self) -> None:
        check_range("mass_change.time_s", self.time_s, 0.0, 1e5)
        check_range("mass_change.factor", self.factor, 0.1, 10.0)


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the named reward terms (see ``transport_env.task``).

    Attributes:
        speed: weight of the payload speed-tracking term.
        direction: weight of the payload direction-tracking term.
        yaw_rate: weight of the payload yaw-rate penalty.
        effort: weight of the mean squared normalised action penalty.
        action_rate: weight of the penalty on the mean squared change of the normalised
            actions from one control step to the next (0: off, the v0 default).
        arm_limit: weight of the penalty for arms near their joint limit.
        speed_scale: speed error, as a fraction of the target speed, at which the
            tracking terms have fallen to exp(-1).
        arm_margin: fraction of the arm range beyond which the arm-limit penalty
            starts.
        progress_saturation: fraction of the target speed at which the direction
            term's progress weight reaches 1, in [0.05, 1] (near 0 the weight would
            pay the whole direction term to a payload that barely moves, the loophole
            it exists to close). Default 0.5 (v1). At 1.0 (v0's default) the weight still
            rises as the payload reaches v_des, so the summed tracking terms are
            asymmetric about v_des: running slow by e loses e (linear), running fast
            loses only the speed kernel's (e/sigma)^2, and any speed spread puts a
            learner's optimum above v_des. Below 1 the weight is flat near v_des and
            the optimum is v_des itself.
    """

    speed: float = 1.0
    direction: float = 1.0
    yaw_rate: float = 1.0
    effort: float = 0.05
    action_rate: float = 0.0
    arm_limit: float = 0.5
    speed_scale: float = 0.25
    arm_margin: float = 0.8
    progress_saturation: float = 0.5

    def __post_init__(self) -> None:
        for name in ("speed", "direction", "yaw_rate", "effort", "action_rate", "arm_limit"):
            check_range(f"reward.{name}", getattr(self, name), 0.0, math.inf)
        check_positive("reward.speed_scale", self.speed_scale)
        check_range("reward.arm_margin", self.arm_margin, 0.0, 0.99)
        check_range("reward.progress_saturation", self.progress_saturation, 0.05, 1.0)


@dataclass(frozen=True)
class TransportConfig:
    """Everything that defines a transport task. Validated on construction.

    Attributes:
        n_robots: number of robots N, in [2, 32].
        payload_shape: "disk", "rectangle" or "polygon".
        payload_size: disk radius (m); [length, width] of a rectangle (m); or a
            convex polygon's vertex list [[x, y], ...] (m), about its own origin.
            Default (None, a disk only): ``default_payload_radius(n_robots)``, the
            paper's 0.5 m up to N = 8, then 0.39 m of rim per robot.
        payload_mass: payload mass, kg; at most ``robot.payload_capacity * n_robots``.
            Default (None): ``default_payload_mass``, the paper's 1 kg capped at 75% of
            that capacity.
        payload_inertia: payload yaw moment of inertia about its centre of mass, kg m^2.
        payload_com_offset: [x, y] of the centre of mass from the shape's origin, m.
            The controller never sees it.
        target_speed: desired payload speed v_des, m/s, in [0, 0.5].
        target_heading_deg: desired direction of transport gamma in the world
            frame, deg.
        layout: "even", "random" (seeded by ``reset(seed=...)``) or "explicit".
        placements: per-robot ``Placement``s; required for, and only for,
            ``layout="explicit"``.
        duration_s: episode length; the episode is truncated after it, s.
        control_dt: control period, s; a multiple of ``physics_dt``, at most 0.01
            (the adaptive controller chatters at 0.02).
        physics_dt: MuJoCo time step, s.
        obs_noise: scale of Gaussian sensor noise; 1.0 gives the standard deviations
            in ``transport_env.observation.OBS_NOISE_STD``; 0 disables noise.
        schedule: optional legs (``Segment``) of a piecewise-straight transport; the
            robots are told only the current leg's speed and heading. When given, it
            replaces ``target_speed``/``target_heading_deg``, which must equal its
            first leg.
        motor_failures: robots whose motors go limp at a given time
            (``MotorFailure``).
        mass_change: an optional change of the payload's mass (``MassChange``).
        grasp_enabled: attach the arms to the payload. False leaves the robots free
            (used to test kinematics and dynamics); the payload is then not built.
        tip_angle_deg: a robot tilted further than this from upright has tipped
            over and ends the episode, deg.
        payload_drop_m: the episode ends if the payload falls this far below its
            initial height, m.
        end_on_payload_grounded: a payload touching the floor ends the episode
            (termination reason ``payload_grounded``). False lets the episode go on; the
            share of steps in contact is measured either way
            (``EpisodeMetrics.payload_grounded_fraction``).
        robot: the robot design, ``RobotSpec``.
        reward: reward weights, ``RewardWeights``.
    """

    n_robots: int = 8
    payload_shape: str = "disk"
    payload_size: Any = None
    payload_mass: float | None = None
    payload_inertia: float = 0.33
    payload_com_offset: tuple[float, float] = (0.0, 0.0)
    target_speed: float = 0.2
    target_heading_deg: float = 30.0
    layout: str = "random"
    placements: tuple[Placement, ...] | None = None
    duration_s: float = 30.0
    control_dt: float = 0.01
    physics_dt: float = 0.002
    obs_noise: float = 0.0
    schedule: tuple[Segment, ...] | None = None
    motor_failures: tuple[MotorFailure, ...] = ()
    mass_change: MassChange | None = None
    grasp_enabled: bool = True
    tip_angle_deg: float = 30.0
    payload_drop_m: float = 0.05
    end_on_payload_grounded: bool = True
    robot: RobotSpec = field(default_factory=RobotSpec)
    reward: RewardWeights = field(default_factory=RewardWeights)

    def __post_init__(self) -> None:
        # The nested specs may come as dicts of their fields (keyword arguments, JSON).
        object.__setattr__(self, "robot", _coerce(RobotSpec, self.robot, "robot"))
        object.__setattr__(self, "reward", _coerce(RewardWeights, self.reward, "reward"))
        check_int_range("n_robots", self.n_robots, MIN_ROBOTS, MAX_ROBOTS)
        check_choice("payload_shape", self.payload_shape, PAYLOAD_SHAPES)
        if self.payload_size is None:
            if self.payload_shape != "disk":
                raise ConfigError(f"payload_size is required for payload_shape={self.payload_shape!r} "
                                  "(only a disk has a default size)")
            object.__setattr__(self, "payload_size", default_payload_radius(self.n_robots))
        object.__setattr__(self, "payload_size", _normalise_size(self.payload_shape, self.payload_size))
        if self.payload_mass is None:
            object.__setattr__(self, "payload_mass", default_payload_mass(self.n_robots, self.robot))
        check_positive("payload_mass", self.payload_mass)
        capacity = self.robot.payload_capacity * self.n_robots
        if self.payload_mass > capacity + 1e-12:
            raise ConfigError(
                f"payload_mass must be in (0, {capacity:g}] kg for n_robots={self.n_robots} "
                f"(robot.payload_capacity = {self.robot.payload_capacity} kg per robot), "
                f"got {self.payload_mass!r}"
            )
        check_positive("payload_inertia", self.payload_inertia)
        offset = _float_tuple("payload_com_offset", self.payload_com_offset, 2)
        object.__setattr__(self, "payload_com_offset", offset)
        check_range("target_speed", self.target_speed, 0.0, MAX_TARGET_SPEED)
        check_finite("target_heading_deg", self.target_heading_deg)
        check_choice("layout", self.layout, LAYOUTS)
        self._check_placements()
        check_range("physics_dt", self.physics_dt, 1e-4, 0.005)
        check_range("control_dt", self.control_dt, self.physics_dt, 0.01)
        ratio = self.control_dt / self.physics_dt
        if abs(ratio - round(ratio)) > 1e-9:
            raise ConfigError(
                f"control_dt must be a whole multiple of physics_dt={self.physics_dt}, "
                f"got {self.control_dt}"
            )
        check_range("duration_s", self.duration_s, self.control_dt, 1e5)
        check_range("obs_noise", self.obs_noise, 0.0, 100.0)
        for name in ("grasp_enabled", "end_on_payload_grounded"):
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(f"{name} must be true or false, got {getattr(self, name)!r}")
        self._check_events()
        check_range("tip_angle_deg", self.tip_angle_deg, 1.0, 90.0)
        check_positive("payload_drop_m", self.payload_drop_m)

    def _check_events(self) -> None:
        if self.schedule is not None:
            legs = tuple(_coerce(Segment, leg, "schedule[]") for leg in self.schedule)
            if not legs:
                raise ConfigError("schedule must have at least one leg, or be null")
            if legs[0].start_s != 0.0:
                raise ConfigError(f"schedule[0].start_s must be 0, got {legs[0].start_s}")
            starts = [leg.start_s for leg in legs]
            if any(b <= a for a, b in zip(starts, starts[1:], strict=False)):
                raise ConfigError(f"schedule start_s values must increase, got {starts}")
            first = legs[0]
            if (first.target_speed, first.target_heading_deg) != (self.target_speed, self.target_heading_deg):
                raise ConfigError(
                    "target_speed and target_heading_deg must equal schedule[0]'s "
                    f"({first.target_speed}, {first.target_heading_deg}); "
                    "TransportConfig.with_schedule(...) sets them"
                )
            object.__setattr__(self, "schedule", legs)
        failures = tuple(_coerce(MotorFailure, f, "motor_failures[]") for f in self.motor_failures)
        for f in failures:
            if f.robot >= self.n_robots:
                raise ConfigError(
                    f"motor_failures[].robot must be in [0, {self.n_robots - 1}], got {f.robot}"
                )
        object.__setattr__(self, "motor_failures", failures)
        if self.mass_change is not None:
            change = _coerce(MassChange, self.mass_change, "mass_change")
            capacity = self.robot.payload_capacity * self.n_robots
            if self.payload_mass * change.factor > capacity + 1e-12:
                raise ConfigError(
                    f"mass_change.factor must keep the payload within capacity {capacity:g} kg; "
                    f"{self.payload_mass} kg x {change.factor} is more"
                )
            object.__setattr__(self, "mass_change", change)

    @classmethod
    def with_schedule(cls, legs, **fields: Any) -> TransportConfig:
        """A config whose target follows ``legs`` (Segments or dicts)."""
        return cls(**schedule_fields(legs), **fields)

    def target_at(self, time_s: float) -> tuple[float, float]:
        """(v_des m/s, gamma rad) in force at ``time_s``."""
        if self.schedule is None:
            return self.target_speed, self.target_heading
        leg = self.schedule[0]
        for candidate in self.schedule:
            if candidate.start_s <= time_s + 1e-9:
                leg = candidate
        return leg.target_speed, math.radians(leg.target_heading_deg)

    def _check_placements(self) -> None:
        if self.layout != "explicit":
            if self.placements is not None:
                raise ConfigError("placements are only accepted with layout='explicit'")
            return
        if self.placements is None:
            raise ConfigError("layout='explicit' needs placements, one per robot")
        placements = tuple(
            p if isinstance(p, Placement) else Placement(**_as_placement_kwargs(p))
            for p in self.placements
        )
        if len(placements) != self.n_robots:
            raise ConfigError(
                f"placements must have n_robots={self.n_robots} entries, got {len(placements)}"
            )
        limit = self.robot.arm_limit_deg
        for i, p in enumerate(placements):
            check_range(f"placements[{i}].arm_angle_deg", p.arm_angle_deg, -limit, limit)
        object.__setattr__(self, "placements", placements)

    # Derived quantities, in SI and radians.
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
        """A copy with some fields changed, validated again.

        A payload mass or disk radius that equals its default for this config (the rule
        of ``default_payload_mass``/``default_payload_radius``) stays a default: it is
        derived again for the new ``n_robots``/``robot``, so that
        ``TransportConfig().replace(n_robots=2)`` is ``TransportConfig(n_robots=2)``.
        """
        check_fields("config", changes, TransportConfig)
        mass_is_default = self.payload_mass == default_payload_mass(self.n_robots, self.robot)
        if "payload_mass" not in changes and mass_is_default:
            changes["payload_mass"] = None
        size_is_default = (self.payload_shape == "disk"
                           and self.payload_size == default_payload_radius(self.n_robots))
        if ("payload_size" not in changes and size_is_default
                and changes.get("payload_shape", self.payload_shape) == "disk"):
            changes["payload_size"] = None
        return dataclasses.replace(self, **changes)

    # JSON round trip.
    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TransportConfig:
        """Build from a plain dict (a parsed scenario file); unknown keys are an error."""
        if not isinstance(data, dict):
            raise ConfigError(f"a scenario must be a JSON object, got {type(data).__name__}")
        check_fields("config", data, cls)
        kwargs = dict(data)
        for key in ("schedule", "motor_failures"):
            if isinstance(kwargs.get(key), list):
                kwargs[key] = tuple(kwargs[key])
        if kwargs.get("placements") is not None:
            kwargs["placements"] = tuple(
                Placement(**_as_placement_kwargs(p)) for p in kwargs["placements"]
            )
        for key in ("payload_com_offset",):
            if isinstance(kwargs.get(key), list):
                kwargs[key] = tuple(kwargs[key])
        return cls(**kwargs)

    @classmethod
    def from_json(cls, path: str | Path) -> TransportConfig:
        """Load a scenario file: a JSON object of ``TransportConfig`` fields."""
        try:
            data = json.loads(Path(path).read_text())
        except json.JSONDecodeError as exc:
            raise ConfigError(f"{path}: not valid JSON: {exc}") from exc
        return cls.from_dict(data)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict that ``from_dict`` turns back into an equal config."""
        return dataclasses.asdict(self)


def schedule_fields(legs) -> dict[str, Any]:
    """The config fields for a schedule of ``legs``: the legs and the first leg's target."""
    legs = tuple(_coerce(Segment, leg, "schedule[]") for leg in legs)
    if not legs:
        raise ConfigError("schedule must have at least one leg, or be null")
    return {"schedule": legs, "target_speed": legs[0].target_speed,
            "target_heading_deg": legs[0].target_heading_deg}


def _coerce(cls: type, value: Any, prefix: str) -> Any:
    """``value`` as a ``cls`` instance: kept if it is one, built if it is a dict."""
    if isinstance(value, cls):
        return value
    if isinstance(value, dict):
        return _nested(cls, value, prefix)
    raise ConfigError(f"{prefix} must be an object with keys "
                      f"{[f.name for f in dataclasses.fields(cls)]}, got {value!r}")


def _nested(cls: type, data: dict[str, Any], prefix: str) -> Any:
    check_fields(prefix, data, cls)
    return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in data.items()})


def _as_placement_kwargs(p: Any) -> dict[str, Any]:
    if isinstance(p, Placement):
        return dataclasses.asdict(p)
    if not isinstance(p, dict):
        raise ConfigError(f"each placement must be an object, got {p!r}")
    allowed = {"grasp_point", "arm_angle_deg", "heading_deg"}
    unknown = sorted(set(p) - allowed)
    missing = sorted(allowed - set(p))
    if unknown or missing:
        raise ConfigError(
            f"placement keys must be {sorted(allowed)}; unknown {unknown}, missing {missing}"
        )
    return {**p, "grasp_point": tuple(p["grasp_point"])}


def _float_tuple(name: str, value: Any, n: int) -> tuple[float, ...]:
    try:
        items = tuple(value)
    except TypeError:
        raise ConfigError(f"{name} must be a list of {n} numbers, got {value!r}") from None
    if len(items) != n:
        raise ConfigError(f"{name} must be a list of {n} numbers, got {value!r}")
    return tuple(check_finite(name, v) for v in items)


def _normalise_size(shape: str, size: Any) -> Any:
    if shape == "disk":
        return check_range("payload_size", size, 0.05, 5.0)
    if shape == "rectangle":
        length, width = _float_tuple("payload_size", size, 2)
        check_range("payload_size[0] (length)", length, 0.05, 10.0)
        check_range("payload_size[1] (width)", width, 0.05, 10.0)
        return (length, width)
    try:
        vertices = tuple(_float_tuple("payload_size[]", v, 2) for v in size)
    except TypeError:
        raise ConfigError(
            f"payload_size for a polygon must be a list of [x, y] vertices, got {size!r}"
        ) from None
    if len(vertices) < 3:
        raise ConfigError(f"payload_size for a polygon needs at least 3 vertices, got {len(vertices)}")
    return _convex_ccw(vertices)


def _convex_ccw(vertices: tuple[tuple[float, ...], ...]) -> tuple[tuple[float, float], ...]:
    """Return the vertices counter-clockwise; reject a non-convex or degenerate polygon."""
    n = len(vertices)
    area2 = sum(
        vertices[i][0] * vertices[(i + 1) % n][1] - vertices[(i + 1) % n][0] * vertices[i][1]
        for i in range(n)
    )
    if abs(area2) < 1e-6:
        raise ConfigError("payload_size polygon has (near) zero area")
    ordered = vertices if area2 > 0 else tuple(reversed(vertices))
    for i in range(n):
        a, b, c = ordered[i], ordered[(i + 1) % n], ordered[(i + 2) % n]
        cross = (b[0] - a[0]) * (c[1] - b[1]) - (b[1] - a[1]) * (c[0] - b[0])
        if cross <= 0:
            raise ConfigError("payload_size polygon must be strictly convex")
    return tuple((float(x), float(y)) for x, y in ordered)
