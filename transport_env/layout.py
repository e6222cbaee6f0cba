"""Initial placement of the robots around the payload boundary.

A placement fixes, for each robot, the grasp point on the payload boundary (payload
frame), the arm angle phi and the heading theta. The core position follows from the
holonomic constraint, eq. (9) of the paper with the payload at the origin and unrotated:
``core = grasp - arm_length * [cos(theta + phi), sin(theta + phi)]``.

Static feasibility (v1, ``static_load_check``). With hinge grasps the payload's weight
loads the robots with vertical forces and with moments about horizontal axes (with N = 2
the whole moment of the weight about the chord between the grasp points). A layout is
accepted only if the robots can hold that statically:

1. Grasp loads: vertical forces ``F_i`` and horizontal moments ``M_i`` at the grasp
   points in equilibrium with the payload's weight (at its centre of mass, the heaviest
   mass a ``mass_change`` gives), chosen to minimise ``sum F_i^2 + |M_i|^2 / a^2``,
   ``a`` the distance from a robot's centre to its nearest support edge. That is the
   load sharing of a rigid payload on identical compliant supports: the forces vary
   linearly over the grasp points, and moments appear only where forces cannot balance
   the weight (N = 2, or grasps on one line).
2. Tipping: each robot's support polygon is the convex hull of its wheel and caster
   contact points. About every edge, the restoring moment of the robot's own weight
   (core and wheels at its centre, arm at the arm's centre) and of its grasp load must
   stay at least ``STATIC_TIP_MARGIN`` of the robot's unloaded restoring moment about
   that edge. Less leaves no margin for the inertial loads of carrying.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from transport_env.config import TransportConfig
from transport_env.errors import ConfigError
from transport_env.robot import GRAVITY, RobotSpec

RANDOM_ARM_DIRECTION_SPREAD = math.radians(45.0)
"""layout='random': the arm points inward within this angle of the inward normal."""
RANDOM_ARM_ANGLE_SPREAD = math.radians(60.0)
"""layout='random': the arm angle phi is drawn uniformly within +- this."""
RANDOM_JITTER_FRACTION = 0.3
"""layout='random': each grasp point moves along the boundary by up to this fraction
of the even spacing, either way."""
BOUNDARY_TOLERANCE = 1e-3
"""m. An explicit grasp point must lie this close to the payload boundary."""
STATIC_TIP_MARGIN = 0.6
"""Share of a robot's unloaded tipping moment (about each edge of its support polygon)
that must remain under the static grasp load for a layout to be accepted."""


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


def support_points(spec: RobotSpec) -> np.ndarray:
    """(6, 2) floor contact points of one robot in its own frame: wheels, then casters."""
    cx, cy = spec.caster_offset
    b = spec.half_track
    return np.array([(0.0, -b), (0.0, b), (cx, cy), (cx, -cy), (-cx, cy), (-cx, -cy)])


def _hull(points: np.ndarray) -> np.ndarray:
    """Convex hull of 2-D points, counter-clockwise (Andrew's monotone chain)."""
    pts = sorted(map(tuple, points))

    def half(seq):
        out: list[tuple[float, float]] = []
        for p in seq:
            while len(out) >= 2 and ((out[-1][0] - out[-2][0]) * (p[1] - out[-2][1])
                                     - (out[-1][1] - out[-2][1]) * (p[0] - out[-2][0])) <= 1e-12:
                out.pop()
            out.append(p)
        return out

    lower, upper = half(pts), half(reversed(pts))
    return np.array(lower[:-1] + upper[:-1])


def grasp_loads(config: TransportConfig, layout: Layout) -> tuple[np.ndarray, np.ndarray]:
    """(F (N,), M (N, 2)): the static grasp loads on the payload (module docstring, step 1), N and N m."""
    n = layout.n
    factor = max(1.0, config.mass_change.factor) if config.mass_change is not None else 1.0
    weight = config.payload_mass * factor * GRAVITY
    cx, cy = config.payload_com_offset
    x, y = layout.grasp_points[:, 0], layout.grasp_points[:, 1]
    # Equilibrium of the payload: sum F = W; moments about the origin (x and y).
    A = np.zeros((3, 3 * n))
    A[0, :n] = 1.0
    A[1, :n], A[1, n:2 * n] = y, 1.0
    A[2, :n], A[2, 2 * n:] = -x, 1.0
    b = np.array([weight, cy * weight, -cx * weight])
    a = _edge_distance(config.robot)
    w_inv = np.concatenate([np.ones(n), np.full(2 * n, a * a)])  # inverse cost weights
    u = w_inv * (A.T @ np.linalg.solve((A * w_inv) @ A.T, b))
    return u[:n], np.stack([u[n:2 * n], u[2 * n:]], axis=1)


def _edge_distance(spec: RobotSpec) -> float:
    hull = _hull(support_points(spec))
    edges = np.roll(hull, -1, axis=0) - hull
    normals = np.stack([edges[:, 1], -edges[:, 0]], axis=1) / np.linalg.norm(edges, axis=1)[:, None]
    return float(np.min(np.sum(hull * normals, axis=1)))


def tip_margins(config: TransportConfig, layout: Layout) -> np.ndarray:
    """(N,) each robot's smallest ratio, over its support edges, of restoring moment
    under the static grasp load to restoring moment unloaded (module docstring, step 2)."""
    spec = config.robot
    force, moment = grasp_loads(config, layout)
    hull = _hull(support_points(spec))
    edges = np.roll(hull, -1, axis=0) - hull
    normals = np.stack([edges[:, 1], -edges[:, 0]], axis=1) / np.linalg.norm(edges, axis=1)[:, None]
    body_weight = (spec.core_mass + 2 * spec.wheel_mass) * GRAVITY
    arm_weight = spec.arm_mass * GRAVITY
    margins = np.zeros(layout.n)
    for i in range(layout.n):
        c, s = math.cos(layout.headings[i]), math.sin(layout.headings[i])
        rot = np.array([[c, -s], [s, c]])
        q = layout.core_positions[i] + hull @ rot.T  # support polygon, world frame
        nrm = normals @ rot.T
        arm_dir = np.array([math.cos(layout.headings[i] + layout.arm_angles[i]),
                            math.sin(layout.headings[i] + layout.arm_angles[i])])
        arm_com = layout.core_positions[i] + spec.arm_com * arm_dir

        def reach(point, q=q, nrm=nrm):  # per edge: how far inside the edge ``point`` is
            return np.sum((q - point) * nrm, axis=1)

        unloaded = body_weight * reach(layout.core_positions[i]) + arm_weight * reach(arm_com)
        # The robot carries F_i down at the grasp point and the moment -M_i; a moment m
        # tips it over edge k by m . (z x n_k).
        tip_axis = np.stack([-nrm[:, 1], nrm[:, 0]], axis=1)
        loaded = unloaded + force[i] * reach(layout.grasp_points[i]) + tip_axis @ moment[i]
        margins[i] = float(np.min(loaded / unloaded))
    return margins


def static_load_problem(config: TransportConfig, layout: Layout) -> str | None:
    """Why ``layout`` cannot hold the payload statically (module docstring), or None."""
    margins = tip_margins(config, layout)
    worst = int(np.argmin(margins))
    if margins[worst] >= STATIC_TIP_MARGIN:
        return None
    force, moment = grasp_loads(config, layout)
    return (f"robot_{worst} would keep only {margins[worst]:.0%} of its tipping moment under the "
            f"payload's static load (grasp force {force[worst]:.2f} N, moment "
            f"{float(np.linalg.norm(moment[worst])):.2f} N m; at least {STATIC_TIP_MARGIN:.0%} is "
            f"required): move the grasp points so that the line or polygon through them surrounds "
            f"the payload's centre of mass, or lighten the payload")
