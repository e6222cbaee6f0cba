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

from transport_env.defaults import payload_defaults, replace_changes
from transport_env.errors import (
    ConfigError,
    check_above,
    check_body,
    check_bool,
    check_choice,
    check_fields,
    check_finite,
    check_int_range,
    check_multiple,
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
_TARGET_SPEED = valid(check_above, 0.0, MAX_TARGET_SPEED)
"""v_des in (0, MAX_TARGET_SPEED]: the metrics' relative speed error and tolerance band are
relative to v_des, and a payload at rest has no direction to score (no scenario stops)."""
MAX_TIME_S = 1e5
EVENT_TIME_TOLERANCE_S = 1e-9
"""s. A time due from t is due from t minus this (the adaptive controller's adapt_until_s):
MuJoCo accumulates time step by step, so the step that reaches 2.5 s ends at 2.4999999999999.
Events do not use it: they compare step counts (``event_step``), since the accumulated time
drifts further than this (-3.3e-8 s at 2,000 s with 2 ms steps)."""


EVENT_STEP_TOLERANCE = 1e-6
"""Control steps. ``time_s / control_dt`` of an event on a step's boundary may come out a
rounding error above the whole step (25 / 0.01 = 2500.0000000000005 in some cases)."""


def event_step(time_s: float, control_dt: float) -> int | float:
    """The control step at which an event at ``time_s`` (a motor failure, a mass change, a
    schedule leg) fires: the first whose start time is at or after ``time_s``,
    ``ceil(time_s / control_dt - EVENT_STEP_TOLERANCE)``, as in transport_v2. A failure or
    mass change applies to the step taken after that many steps; a leg is the target from
    the observation after that many steps on. Step counts, not MuJoCo's accumulated
    ``data.time``, which drifts (-3.3e-8 s at 2,000 s with 2 ms steps). An event at
    ``inf`` (never) comes at step ``inf``, above every step count."""
    if math.isinf(time_s):
        return math.inf
    return math.ceil(time_s / control_dt - EVENT_STEP_TOLERANCE)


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
        target_speed: v_des during the leg, m/s, in (0, 0.5].
        target_heading_deg: gamma during the leg, deg.
    """

    start_s: float = field(metadata=_TIME)
    target_speed: float = field(metadata=_TARGET_SPEED)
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

    Attributes (defaults and ranges: the field table of the spec, ``docs/env.md``):
        n_robots: number of robots N, in [2, 32].
        payload_shape: "disk", "rectangle" or "polygon".
        payload_size: disk radius; [length, width] of a rectangle; or a convex polygon's
            vertex list [[x, y], ...] about its own origin; m. None: a disk, ``defaults``.
        payload_mass: kg, at most ``payload_capacity``. None: ``defaults``.
        payload_inertia: payload yaw moment of inertia about its centre of mass, kg m^2.
        payload_com_offset: [x, y] of the centre of mass from the shape's origin, m; strictly
            inside the outline.
        target_speed: desired payload speed v_des, m/s, in (0, 0.5].
        target_heading_deg: desired direction of transport, world frame, deg.
        layout: "even", "random" (seeded by ``reset(seed=...)``) or "explicit".
        placements: per-robot ``Placement``s; for, and only for, ``layout="explicit"``.
        duration_s: episode length; the episode is truncated after it, s.
        control_dt: control period, s; a multiple of ``physics_dt``, at most 0.01 (the
            adaptive controller chatters at 0.02).
        physics_dt: MuJoCo time step, s.
        obs_noise: sensor-noise scale; 1.0 gives ``observation.OBS_NOISE_STD``, 0 none.
        schedule: optional legs (``Segment``) of a piecewise-straight transport. It
            replaces ``target_speed``/``target_heading_deg``, which must equal its first leg.
        motor_failures: robots whose motors go limp at a given time (``MotorFailure``).
        mass_change: an optional change of the payload's mass (``MassChange``).
        grasp_enabled: attach the arms to the payload; False leaves the robots free.
        tip_angle_deg: a robot tilted further than this from upright ends the episode, deg.
        payload_drop_m: the episode ends if the payload falls this far below its start, m.
        end_on_payload_grounded: a payload touching the floor ends the episode.
        robot: the robot design, ``RobotSpec``.
        reward: reward weights, ``RewardWeights``.
    """

    n_robots: int = field(default=8, metadata=valid(check_int_range, MIN_ROBOTS, MAX_ROBOTS))
    payload_shape: str = field(default="disk", metadata=valid(check_choice, PAYLOAD_SHAPES))
    payload_size: Any = None  # None: defaults.payload_defaults
    payload_mass: float | None = None
    payload_inertia: float = field(default=0.33, metadata=valid(check_body, 1e-9))
    payload_com_offset: tuple[float, float] = (0.0, 0.0)
    target_speed: float = field(default=0.2, metadata=_TARGET_SPEED)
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
        size, mass = payload_defaults(self)
        object.__setattr__(self, "payload_size", payload_outline(self.payload_shape, size))
        object.__setattr__(self, "payload_mass", mass)
        check_body("payload_mass", self.payload_mass, 1e-6)
        self._check_com_offset()
        factor = max(1.0, self.mass_change.factor) if self.mass_change else 1.0  # to the heaviest mass
        if self.payload_mass * factor > self.payload_capacity + 1e-12:
            name = "payload_mass" if factor == 1.0 else f"payload_mass x mass_change.factor {factor:g}"
            raise ConfigError(f"{name} must be in (0, {self.payload_capacity:g}] kg for n_robots="
                              f"{self.n_robots} (robot.payload_capacity = {self.robot.payload_capacity} kg "
                              f"per robot), got {self.payload_mass * factor:g}")
        self._check_placements()
        check_range("control_dt", self.control_dt, self.physics_dt, 0.01)
        check_multiple("control_dt", self.control_dt, "physics_dt", self.physics_dt)
        check_range("duration_s", self.duration_s, self.control_dt, MAX_TIME_S)
        self._check_events()

    def _check_com_offset(self) -> None:
        """The centre of mass strictly inside the outline: a plate's CoM lies within it (and a
        CoM past the rim failed only at reset, in the layout's tipping check, unnamed)."""
        cx, cy = self.payload_com_offset
        got = f"got ({cx:g}, {cy:g})"
        if self.payload_shape == "disk":
            radius = self.payload_size
            if math.hypot(cx, cy) >= radius:
                raise ConfigError(f"payload_com_offset must lie inside the payload, less than its radius "
                                  f"{radius:g} m from its centre, {got} ({math.hypot(cx, cy):.3g} m)")
        elif self.payload_shape == "rectangle":
            half_length, half_width = 0.5 * self.payload_size[0], 0.5 * self.payload_size[1]
            if abs(cx) >= half_length or abs(cy) >= half_width:
                raise ConfigError(f"payload_com_offset must lie inside the payload, |x| < {half_length:g} m "
                                  f"and |y| < {half_width:g} m (half its length and width), {got}")
        else:
            vertices = self.payload_size  # counter-clockwise (convex_ccw): inside is left of each edge
            for (ax, ay), (bx, by) in zip(vertices, vertices[1:] + vertices[:1], strict=True):
                if (bx - ax) * (cy - ay) - (by - ay) * (cx - ax) <= 0.0:
                    raise ConfigError(f"payload_com_offset must lie inside the payload's convex polygon "
                                      f"(payload_size), {got}: beyond its edge from ({ax:g}, {ay:g}) to "
                                      f"({bx:g}, {by:g})")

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
        if not self.grasp_enabled:  # no grasp, no payload in the scene
            if self.mass_change is not None:
                raise ConfigError("mass_change needs grasp_enabled=true (with no grasp there is no payload), "
                                  f"got {self.mass_change}")
            if self.reward.grasp_force:
                raise ConfigError("reward.grasp_force must be 0 with grasp_enabled=false (no grasp, no grasp "
                                  f"force), got {self.reward.grasp_force}")

    @classmethod
    def with_schedule(cls, legs, **fields: Any) -> TransportConfig:
        """A config whose target follows ``legs`` (Segments or dicts)."""
        return cls(**schedule_fields(legs), **fields)

    def event_step(self, time_s: float) -> int | float:
        """The control step of an event at ``time_s`` (module ``event_step``)."""
        return event_step(time_s, self.control_dt)

    def target_at(self, time_s: float) -> tuple[float, float]:
        """(v_des m/s, gamma rad) in force at ``time_s``: at its control step."""
        return self.target_at_step(self.event_step(time_s))

    def target_at_step(self, step: int) -> tuple[float, float]:
        """(v_des m/s, gamma rad) in force after ``step`` control steps."""
        if self.schedule is None:
            return self.target_speed, self.target_heading
        leg = next((leg for leg in reversed(self.schedule) if self.event_step(leg.start_s) <= step),
                   self.schedule[0])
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
        """A copy with some fields changed, validated again; a payload mass or disk radius
        at its default stays a default (``defaults.replace_changes``)."""
        check_fields("config", changes, TransportConfig)
        return dataclasses.replace(self, **replace_changes(self, changes))

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TransportConfig:
        """Build from a plain dict (a parsed scenario file); unknown keys are an error."""
        return convert(cls, data, "config")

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

