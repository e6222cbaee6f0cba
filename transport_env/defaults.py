"""Defaults that work for every team size (transport_v1 on).

``TransportConfig(n_robots=n)`` constructs and resets for every n in [2, 32] with every
other field at its default; the payload's mass and disk radius follow these rules when
they are left out (None). The functions take a ``TransportConfig`` (which imports this
module) by its fields.
"""

from __future__ import annotations

import math
from typing import Any

from transport_env.errors import ConfigError
from transport_env.robot import RobotSpec

PAPER_PAYLOAD_MASS = 1.0
"""kg, the paper's payload (section VI)."""
DEFAULT_CAPACITY_SHARE = 0.75
"""The default payload mass is the paper's 1 kg, capped at this share of the team's
capacity (``robot.payload_capacity * n_robots``): 0.6 kg for N = 2, 0.9 kg for N = 3,
1 kg from N = 4 on. (v0's fixed 1 kg was above the capacity of two robots.)"""
PAPER_PAYLOAD_RADIUS = 0.5
"""m, the paper's disk (radius 0.5 m for 8 robots)."""
RIM_PER_ROBOT = 2 * math.pi * PAPER_PAYLOAD_RADIUS / 8
"""m of payload boundary per robot in the paper's scenario (0.39 m). The default disk's
radius is the paper's 0.5 m, or larger so that each robot keeps this much rim (from
N = 9 on; 2 m at N = 32): around a 0.5 m disk robots touch from about N = 12 on."""


def default_payload_mass(n_robots: int, robot: RobotSpec) -> float:
    """kg: ``min(PAPER_PAYLOAD_MASS, DEFAULT_CAPACITY_SHARE * capacity * n_robots)``."""
    return round(min(PAPER_PAYLOAD_MASS, DEFAULT_CAPACITY_SHARE * robot.payload_capacity * n_robots), 9)


def default_payload_radius(n_robots: int) -> float:
    """m: ``max(PAPER_PAYLOAD_RADIUS, n_robots * RIM_PER_ROBOT / (2 pi))``."""
    return round(max(PAPER_PAYLOAD_RADIUS, n_robots * RIM_PER_ROBOT / (2 * math.pi)), 9)


def payload_defaults(config) -> tuple[Any, float]:
    """``config``'s (payload_size, payload_mass), each None replaced by its default for
    ``config.n_robots``. Only a disk has a default size."""
    size, mass = config.payload_size, config.payload_mass
    if size is None:
        if config.payload_shape != "disk":
            raise ConfigError(f"payload_size is required for payload_shape={config.payload_shape!r}")
        size = default_payload_radius(config.n_robots)
    return size, default_payload_mass(config.n_robots, config.robot) if mass is None else mass


def replace_changes(config, changes: dict[str, Any]) -> dict[str, Any]:
    """``changes`` for ``config.replace``, plus None for the payload mass and disk radius
    that ``config`` has at their defaults and ``changes`` does not set: they are derived
    again, so ``TransportConfig().replace(n_robots=2)`` is ``TransportConfig(n_robots=2)``."""
    again = {}
    if config.payload_mass == default_payload_mass(config.n_robots, config.robot):
        again["payload_mass"] = None
    disk = config.payload_shape == "disk" == changes.get("payload_shape", "disk")
    if disk and config.payload_size == default_payload_radius(config.n_robots):
        again["payload_size"] = None
    return {**again, **changes}
