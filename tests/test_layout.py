"""Layouts: the holonomic constraint holds exactly at reset; the placement rules hold."""

import math

import numpy as np
import pytest

import transport_env
from transport_env import ConfigError, Placement
from transport_env.layout import RANDOM_ARM_ANGLE_SPREAD, RANDOM_ARM_DIRECTION_SPREAD, Boundary

SHAPES = [
    ("disk", 0.5),
    ("rectangle", (1.0, 0.6)),
    ("polygon", ((0.6, 0.0), (0.2, 0.55), (-0.5, 0.4), (-0.55, -0.3), (0.1, -0.5))),
]


def test_grasp_points_coincide_with_arm_tips_for_100_random_layouts():
    worst = 0.0
    count = 0
    for k, (shape, size) in enumerate(SHAPES):
        for n in (2, 4, 6, 8):
            env = transport_env.parallel_env(
                n_robots=n, payload_shape=shape, payload_size=size, payload_mass=0.1 * n,
                payload_com_offset=(0.05, -0.03),
            )
            for seed in range(9):
                env.reset(seed=100 * k + 10 * n + seed)
                worst = max(worst, float(env.physics.grasp_residuals().max()))
                count += 1
    assert count >= 100
    assert worst < 1e-6, worst


def _inward_normal_angle(boundary, grasp):
    best = None
    for s in np.linspace(0, boundary.perimeter, 4000, endpoint=False):
        p, n = boundary.point_and_inward_normal(s)
        d = np.linalg.norm(p - grasp)
        if best is None or d < best[0]:
            best = (d, math.atan2(n[1], n[0]))
    return best[1]


def _wrap(a):
    return (a + math.pi) % (2 * math.pi) - math.pi


def test_even_layout_points_arms_along_inward_normal():
    env = transport_env.parallel_env(n_robots=6, layout="even", payload_shape="rectangle",
                                     payload_size=(1.2, 0.8), payload_mass=1.0)
    env.reset(seed=0)
    lay = env.layout
    boundary = Boundary(env.config)
    assert np.allclose(lay.arm_angles, 0.0)
    for i in range(6):
        arm_dir = lay.headings[i] + lay.arm_angles[i]
        assert abs(_wrap(arm_dir - _inward_normal_angle(boundary, lay.grasp_points[i]))) < 1e-3
    gaps = np.diff(np.sort(np.arctan2(lay.grasp_points[:, 1], lay.grasp_points[:, 0])))
    assert gaps.min() > 0.3  # spread around, not bunched


def test_random_layout_respects_its_spreads_and_keeps_robots_apart():
    env = transport_env.parallel_env(n_robots=8, layout="random", payload_size=0.5, payload_mass=1.0)
    boundary = Boundary(env.config)
    for seed in range(10):
        env.reset(seed=seed)
        lay = env.layout
        assert np.all(np.abs(lay.arm_angles) <= RANDOM_ARM_ANGLE_SPREAD + 1e-12)
        for i in range(8):
            arm_dir = lay.headings[i] + lay.arm_angles[i]
            dev = _wrap(arm_dir - _inward_normal_angle(boundary, lay.grasp_points[i]))
            assert abs(dev) <= RANDOM_ARM_DIRECTION_SPREAD + 2e-3
        assert env.physics.robot_contacts() == []
        cores = lay.core_positions
        d = np.linalg.norm(cores[:, None] - cores[None], axis=-1) + np.eye(8)
        assert d.min() > 0.1


def test_explicit_placements_are_used_exactly():
    placements = (
        Placement(grasp_point=(0.5, 0.0), arm_angle_deg=20.0, heading_deg=160.0),
        Placement(grasp_point=(-0.5, 0.0), arm_angle_deg=-30.0, heading_deg=30.0),
        Placement(grasp_point=(0.0, 0.5), arm_angle_deg=0.0, heading_deg=-90.0),
    )
    env = transport_env.parallel_env(n_robots=3, layout="explicit", placements=placements, payload_mass=1.0)
    env.reset(seed=0)
    assert np.allclose(np.degrees(env.physics.arm_angles()), [20, -30, 0])
    assert np.allclose(np.degrees(env.physics.headings()), [160, 30, -90])
    assert env.physics.grasp_residuals().max() < 1e-9


@pytest.mark.parametrize("bad, match", [
    ({"grasp_point": (0.3, 0.0), "arm_angle_deg": 0.0, "heading_deg": 0.0}, "boundary"),
    ({"grasp_point": (0.5, 0.0), "arm_angle_deg": 85.0, "heading_deg": 0.0}, "arm_angle_deg"),
])
def test_bad_explicit_placements_are_refused(bad, match):
    good = {"grasp_point": (-0.5, 0.0), "arm_angle_deg": 0.0, "heading_deg": 0.0}
    with pytest.raises(ConfigError, match=match):
        env = transport_env.parallel_env(n_robots=2, layout="explicit", payload_mass=0.5,
                                         placements=(Placement(**bad), Placement(**good)))
        env.reset(seed=0)


def test_too_many_robots_for_the_payload_is_a_clear_error():
    env = transport_env.parallel_env(n_robots=16, layout="even", payload_size=0.2, payload_mass=1.0)
    with pytest.raises(ConfigError, match="payload_size"):
        env.reset(seed=0)


def test_thirty_two_robots_fit_a_large_payload():
    env = transport_env.parallel_env(n_robots=32, layout="even", payload_size=1.0, payload_mass=4.0)
    obs, _ = env.reset(seed=0)
    assert len(obs) == 32
