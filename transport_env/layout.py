"""Initial placement of the robots around the payload boundary.

A placement fixes, for each robot, the grasp point on the payload boundary (payload
frame), the arm angle phi and the heading theta. The core position follows from the
holonomic constraint, eq. (9) of the paper with the payload at the origin and unrotated:
``core = grasp - arm_length * [cos(theta + phi), sin(theta + phi)]``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from transport_env.config import TransportConfig
from transport_env.errors import ConfigError

RANDOM_ARM_DIRECTION_SPREAD = math.radians(45.0)
"""layout='random': the arm points inward within this angle of the inward normal."""
RANDOM_ARM_ANGLE_SPREAD = math.radians(60.0)
"""layout='random': the arm angle phi is drawn uniformly within +- this."""
RANDOM_JITTER_FRACTION = 0.3
"""layout='random': each grasp point moves along the boundary by up to this fraction
of the even spacing, either way."""
BOUNDARY_TOLERANCE = 1e-3
"""m. An explicit grasp point must lie this close to the payload boundary."""


@dataclass(frozen=True)
class Layout:
    """Per-robot initial placement, arrays of length N (SI, radians)."""

    grasp_points: np.ndarray  # (N, 2), payload frame
    arm_angles: np.ndarray  # (N,) phi
    headings: np.ndarray  # (N,) theta, world frame
    core_positions: np.ndarray  # (N, 2), world frame

    @property
    def n(self) -> int:
        return len(self.arm_angles)


class Boundary:
    """The payload outline in its own frame: a disk or a convex CCW polygon."""

    def __init__(self, config: TransportConfig):
        self.shape = config.payload_shape
        if self.shape == "disk":
            self.radius = float(config.payload_size)
            self.vertices = None
            self.perimeter = 2 * math.pi * self.radius
        else:
            if self.shape == "rectangle":
                hl, hw = 0.5 * config.payload_size[0], 0.5 * config.payload_size[1]
                verts = [(hl, -hw), (hl, hw), (-hl, hw), (-hl, -hw)]
            else:
                verts = config.payload_size
            self.vertices = np.asarray(verts, dtype=float)
            edges = np.roll(self.vertices, -1, axis=0) - self.vertices
            self.edge_lengths = np.linalg.norm(edges, axis=1)
            self.cumulative = np.concatenate([[0.0], np.cumsum(self.edge_lengths)])
            self.perimeter = float(self.cumulative[-1])

    def point_and_inward_normal(self, s: float) -> tuple[np.ndarray, np.ndarray]:
        """Boundary point at arc length ``s`` (mod perimeter) and the inward unit normal."""
        s = s % self.perimeter
        if self.vertices is None:
            a = s / self.radius
            outward = np.array([math.cos(a), math.sin(a)])
            return self.radius * outward, -outward
        k = int(np.searchsorted(self.cumulative, s, side="right") - 1)
        k = min(k, len(self.vertices) - 1)
        a, b = self.vertices[k], self.vertices[(k + 1) % len(self.vertices)]
        t = (s - self.cumulative[k]) / self.edge_lengths[k]
        tangent = (b - a) / self.edge_lengths[k]
        # CCW polygon: the inward normal is the tangent turned +90 deg.
        return a + t * (b - a), np.array([-tangent[1], tangent[0]])

    def distance(self, p: np.ndarray) -> float:
        """Distance from point ``p`` to the boundary."""
        if self.vertices is None:
            return abs(float(np.linalg.norm(p)) - self.radius)
        best = math.inf
        n = len(self.vertices)
        for k in range(n):
            a, b = self.vertices[k], self.vertices[(k + 1) % n]
            t = np.clip(np.dot(p - a, b - a) / np.dot(b - a, b - a), 0.0, 1.0)
            best = min(best, float(np.linalg.norm(p - (a + t * (b - a)))))
        return best


def make_layout(config: TransportConfig, rng: np.random.Generator) -> Layout:
    """Placements for ``config.layout``; 'random' draws from ``rng``."""
    n = config.n_robots
    boundary = Boundary(config)
    spacing = boundary.perimeter / n
    if config.layout == "explicit":
        grasp = np.array([p.grasp_point for p in config.placements], dtype=float)
        for i, g in enumerate(grasp):
            d = boundary.distance(g)
            if d > BOUNDARY_TOLERANCE:
                raise ConfigError(
                    f"placements[{i}].grasp_point {tuple(g)} is {d:.4f} m from the payload "
                    f"boundary; it must lie on it (within {BOUNDARY_TOLERANCE} m)"
                )
        phi = np.radians([p.arm_angle_deg for p in config.placements])
        theta = np.radians([p.heading_deg for p in config.placements])
        return _from_grasp(grasp, phi, theta, config.robot.arm_length)

    if config.layout == "even":
        s = spacing * np.arange(n)
        arm_offset = np.zeros(n)
        phi = np.zeros(n)
    else:
        s = rng.uniform(0.0, boundary.perimeter) + spacing * np.arange(n)
        s = s + rng.uniform(-RANDOM_JITTER_FRACTION, RANDOM_JITTER_FRACTION, n) * spacing
        arm_offset = rng.uniform(-RANDOM_ARM_DIRECTION_SPREAD, RANDOM_ARM_DIRECTION_SPREAD, n)
        phi = rng.uniform(-RANDOM_ARM_ANGLE_SPREAD, RANDOM_ARM_ANGLE_SPREAD, n)
    grasp = np.zeros((n, 2))
    arm_dir = np.zeros(n)
    for i in range(n):
        point, normal = boundary.point_and_inward_normal(float(s[i]))
        grasp[i] = point
        arm_dir[i] = math.atan2(normal[1], normal[0]) + arm_offset[i]
    theta = _wrap(arm_dir - phi)
    return _from_grasp(grasp, phi, theta, config.robot.arm_length)


def _from_grasp(grasp: np.ndarray, phi: np.ndarray, theta: np.ndarray, arm_length: float) -> Layout:
    arm = arm_length * np.stack([np.cos(theta + phi), np.sin(theta + phi)], axis=1)
    return Layout(grasp_points=grasp, arm_angles=phi, headings=theta, core_positions=grasp - arm)


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi
