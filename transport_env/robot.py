"""The robot's geometry, masses and motor limits, in one place.

The robot is Pheeno-class: a small differential-drive core with one revolute arm
about its vertical axis (Wilson et al., RA-L 2016, ref. [1] of the paper). Pheeno's
published footprint is about 12.7 cm across; this robot is larger (16 x 16 cm
footprint, 1.14 kg) so that it can carry a real share of the payload's weight on its
arm tip without tipping (see ``RobotSpec.payload_capacity``). Every number below is a
design choice stated in SI units, not a measurement of a physical Pheeno.

How the design was sized: a robot tips when the moment of the load it holds, about
the edge of its support polygon, beats the moment of its own weight. The load is the
payload share hanging 0.10 m out (vertical) plus the horizontal grasp force a
neighbour's full wheel torque can push through the payload (up to ~2.7 N), acting at
grasp height. A low grasp (8 cm), a wide track (15 cm), casters 7 cm fore and aft and
a 1 kg core keep the worst tilt under 10 deg with 0.4 kg per robot while every motor
switches between full forward and full reverse torque at random
(``tests/test_carrying.py``); the earlier 0.12 m grasp height and 0.7 kg core tipped
in that test.

Frames. The core body's origin is the midpoint between the wheel centres, at axle
height. Its x axis is the heading (forward), z is up. The arm pivot is on the core's
vertical axis; the arm angle phi is measured from the core's x axis about z, so
phi = 0 points the arm straight ahead.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from transport_env.errors import (
    ConfigError,
    check_body,
    check_finite,
    check_positive,
    check_range,
    coerce_fields,
)

GRAVITY = 9.81
"""Standard gravity used by the scene, m/s^2."""

MAX_ROLLING_RESISTANCE = 0.2
"""Largest accepted ``RobotSpec.wheel_rolling_resistance``; soft rubber on carpet is
about 0.05, a tyre on hard floor 0.01."""

MIN_PART_MASS = 1e-3
"""kg. Lightest accepted robot part (``wheel_mass``, ``core_mass``, ``arm_mass``): MuJoCo
refuses a moving body whose mass or inertia is below mjMINVAL."""
FLOOR_FRICTION = 1.0
"""Sliding friction coefficient of the floor. MuJoCo gives a contact the larger of its two
geoms' coefficients, so a tyre (``RobotSpec.wheel_friction``) below this would not take
effect; the spec refuses one."""

MIN_PART_SIZE = 1e-3
"""m. Smallest accepted robot dimension (radii, track, widths, arm length, chassis half
sizes): at a few orders below it a part's inertia fails MuJoCo's checks (a flat chassis
meets ``A + B >= C`` only with equality, which rounding breaks)."""

ARM_SAFE_FRACTION = 0.9
"""The arm's range is this fraction of +-90 deg: +-90 deg is singular for the controller
(cos(phi) appears in a denominator of the paper's manifold, eq. 20)."""


@dataclass(frozen=True)
class RobotSpec:
    """Geometry, inertia and actuation of one robot. All values SI.

    Attributes:
        wheel_radius: rolling radius ``r`` of each drive wheel, m.
        half_track: lateral distance ``b`` from the core's centre to each wheel's
            contact point, m. The full wheel separation is ``2*half_track``. (The
            paper's eq. (1) uses ``b`` for the full separation, eqs. (38), (41) for the
            half; this name leaves no doubt.)
        wheel_mass: mass of one wheel, kg.
        wheel_width: visual width of a wheel, m. The wheel touches the floor at a
            single point (its collision shape is a sphere), so the width is cosmetic.
        core_mass: mass of the core body (chassis, battery, electronics), kg.
        chassis_half_size: half-extents (x, y, z) of the chassis box, m.
        chassis_height_offset: height of the chassis box centre above the axle, m.
        caster_radius: radius of the four passive ball casters, m.
        caster_offset: (x, y) of the casters from the core centre, m; the four casters
            sit at (+-x, +-y).
        arm_length: distance ``l`` from the arm pivot to the grasp point, m.
        arm_mass: mass of the arm link, kg; a uniform rod, so its centre of mass is
            at ``arm_length/2``.
        grasp_height: height of the arm and the grasp points above the floor, m.
        arm_limit_deg: arm joint range, +-deg. Default ``0.9*90``.
        wheel_torque_limit: torque limit of each wheel motor, N m.
        arm_torque_limit: torque limit of the arm motor, N m.
        wheel_damping: viscous friction of each wheel axle, N m s/rad.
        arm_damping: viscous friction of the arm joint, N m s/rad.
        wheel_friction: sliding friction coefficient of the tyres on the floor, at least
            the floor's own ``FLOOR_FRICTION`` (1.0): MuJoCo takes the larger of the two.
        wheel_rolling_resistance: rolling-resistance coefficient ``C_rr`` of the drive
            wheels, dimensionless, in [0, 0.2]. Each wheel feels a moment
            ``C_rr * r * F_n`` against its rolling, ``F_n`` being its normal load, so
            the payload's weight shows up as drag at constant speed. 0 (the default,
            and the paper's model, whose only friction is viscous joint friction)
            turns it off. No controller model includes it.
        payload_capacity: payload mass per robot the design carries without tipping,
            kg. Measured by ``tests/test_carrying.py`` with zero action for 60 s and
            under full-torque manoeuvres; the config refuses heavier payloads.
    """

    wheel_radius: float = 0.03
    half_track: float = 0.075
    wheel_mass: float = 0.04
    wheel_width: float = 0.015
    core_mass: float = 1.0
    chassis_half_size: tuple[float, float, float] = (0.08, 0.06, 0.02)
    chassis_height_offset: float = 0.01
    caster_radius: float = 0.01
    caster_offset: tuple[float, float] = (0.07, 0.05)
    arm_length: float = 0.10
    arm_mass: float = 0.06
    grasp_height: float = 0.08
    arm_limit_deg: float = ARM_SAFE_FRACTION * 90.0
    wheel_torque_limit: float = 0.04
    arm_torque_limit: float = 0.15
    wheel_damping: float = 0.002
    arm_damping: float = 0.01
    wheel_friction: float = 1.0
    wheel_rolling_resistance: float = 0.0
    payload_capacity: float = 0.4

    def __post_init__(self) -> None:
        coerce_fields(self, "robot.")  # tuples from lists, of the right length, of numbers
        for name in ("wheel_mass", "core_mass", "arm_mass"):
            check_body(f"robot.{name}", getattr(self, name), MIN_PART_MASS)
        for name in ("wheel_radius", "half_track", "wheel_width", "caster_radius", "arm_length"):
            check_body(f"robot.{name}", getattr(self, name), MIN_PART_SIZE)
        for name in ("wheel_torque_limit", "arm_torque_limit", "wheel_friction", "payload_capacity"):
            check_positive(f"robot.{name}", getattr(self, name))
        if self.wheel_friction < FLOOR_FRICTION:
            raise ConfigError(f"robot.wheel_friction must be in [{FLOOR_FRICTION}, inf] (the floor's "
                              f"coefficient: MuJoCo takes the larger of the two), "
                              f"got {self.wheel_friction!r}")
        for name in ("wheel_damping", "arm_damping"):
            check_range(f"robot.{name}", getattr(self, name), 0.0, math.inf)
        check_range("robot.wheel_rolling_resistance", self.wheel_rolling_resistance, 0.0,
                    MAX_ROLLING_RESISTANCE)
        check_range("robot.arm_limit_deg", self.arm_limit_deg, 1.0, 89.0)
        for v in self.chassis_half_size:
            check_body("robot.chassis_half_size", v, MIN_PART_SIZE)
        for name in ("chassis_height_offset", "grasp_height"):
            check_finite(f"robot.{name}", getattr(self, name))
        if self.grasp_height <= self.wheel_radius + self.chassis_height_offset:
            raise ConfigError(
                f"robot.grasp_height must be above the chassis centre "
                f"({self.wheel_radius + self.chassis_height_offset:.3f} m), "
                f"got {self.grasp_height}"
            )

    @property
    def arm_limit(self) -> float:
        """Arm joint limit, rad."""
        return math.radians(self.arm_limit_deg)

    @property
    def arm_com(self) -> float:
        """Distance from the arm pivot to the arm's centre of mass, m."""
        return 0.5 * self.arm_length

    @property
    def total_mass(self) -> float:
        """Mass of one robot: core, two wheels and arm, kg."""
        return self.core_mass + 2.0 * self.wheel_mass + self.arm_mass
