"""Plane geometry of payload outlines: convex polygons and the yaw inertia of plates."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np

from transport_env.errors import ConfigError, check_range, convert


def convex_ccw(vertices: tuple[tuple[float, ...], ...],
               name: str = "payload_size") -> tuple[tuple[float, float], ...]:
    """Return the vertices counter-clockwise; reject a non-convex or degenerate polygon
    with a ``ConfigError`` naming the field ``name``."""
    n = len(vertices)
    area2 = sum(
        vertices[i][0] * vertices[(i + 1) % n][1] - vertices[(i + 1) % n][0] * vertices[i][1]
        for i in range(n)
    )
    if abs(area2) < 1e-6:
        raise ConfigError(f"{name} polygon has (near) zero area")
    ordered = vertices if area2 > 0 else tuple(reversed(vertices))
    for i in range(n):
        a, b, c = ordered[i], ordered[(i + 1) % n], ordered[(i + 2) % n]
        cross = (b[0] - a[0]) * (c[1] - b[1]) - (b[1] - a[1]) * (c[0] - b[0])
        if cross <= 0:
            raise ConfigError(f"{name} polygon must be strictly convex")
    return tuple((float(x), float(y)) for x, y in ordered)


def plate_inertia(shape: str, size, mass: float) -> float:
    """Yaw inertia of a uniform plate of the given outline about its centroid, kg m^2."""
    if shape == "disk":
        return 0.5 * mass * size * size
    if shape == "rectangle":
        length, width = size
        return mass * (length * length + width * width) / 12.0
    v = np.asarray(size, dtype=float)
    x, y = v[:, 0], v[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cross = x * yn - xn * y
    area = 0.5 * cross.sum()
    # Second moment of area about the origin (the vertex frame); polygons here are
    # drawn about their centre, so this is close to the centroidal value.
    jz = (cross * (x * x + x * xn + xn * xn + y * y + y * yn + yn * yn)).sum() / 12.0
    return mass * jz / area


def payload_outline(shape: str, size: Any) -> Any:
    """The config's ``payload_size`` checked and normalised for ``shape``: a disk's radius,
    a rectangle's (length, width), or a convex polygon's vertices counter-clockwise."""
    if shape == "disk":
        return check_range("payload_size", size, 0.05, 5.0)
    if shape == "rectangle":
        length, width = convert(tuple[float, float], size, "payload_size")
        check_range("payload_size[0] (length)", length, 0.05, 10.0)
        check_range("payload_size[1] (width)", width, 0.05, 10.0)
        return (length, width)
    if isinstance(size, str | bytes | dict) or not isinstance(size, Iterable):
        raise ConfigError(f"payload_size for a polygon must be a list of [x, y] vertices, got {size!r}")
    vertices = tuple(convert(tuple[float, float], v, "payload_size[]") for v in size)
    if len(vertices) < 3:
        raise ConfigError(f"payload_size for a polygon needs at least 3 vertices, got {len(vertices)}")
    return convex_ccw(vertices)
