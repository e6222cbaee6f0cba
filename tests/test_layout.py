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


# ---------------------------------------------------------------------- v1: static feasibility
def _two_robot_chord(d, radius=0.5):
    """Two robots gripping a disk at the ends of the chord x = d, arms along the inward normal."""
    y = math.sqrt(radius * radius - d * d)
    return tuple(Placement(grasp_point=(d, gy), arm_angle_deg=0.0,
                           heading_deg=math.degrees(math.atan2(-gy, -d))) for gy in (y, -y))


def test_a_layout_that_cannot_hold_the_payload_statically_is_refused_with_the_reason():
    """DESIGN's probe: with the chord 34 cm from the centre of mass both robots tip; no
    controller can carry that, so an explicit layout is refused, naming robot and load."""
    env = transport_env.parallel_env(n_robots=2, layout="explicit", payload_mass=0.8,
                                     placements=_two_robot_chord(0.34))
    with pytest.raises(ConfigError, match=r"cannot carry the payload.*robot_\d would keep only -?\d+% "
                                          r"of its tipping moment.*at least 60%"):
        env.reset(seed=0)
    # 11 cm from it (the probe's carried case) is accepted.
    transport_env.parallel_env(n_robots=2, layout="explicit", payload_mass=0.8,
                               placements=_two_robot_chord(0.11)).reset(seed=0)


def test_static_grasp_loads_balance_the_weight_and_random_layouts_keep_the_margin():
    from transport_env.layout import STATIC_TIP_MARGIN, grasp_loads, tip_margins

    for n in (2, 3, 5):
        env = transport_env.parallel_env(n_robots=n, payload_mass=0.4 * n, payload_com_offset=(0.08, -0.05))
        for seed in range(10):
            env.reset(seed=seed)
            force, moment = grasp_loads(env.config, env.layout)
            g = env.layout.grasp_points
            w = 0.4 * n * 9.81
            assert math.isclose(force.sum(), w, rel_tol=1e-9)
            assert math.isclose(float(g[:, 1] @ force + moment[:, 0].sum()), -0.05 * w, abs_tol=1e-9)
            assert math.isclose(float(-g[:, 0] @ force + moment[:, 1].sum()), -0.08 * w, abs_tol=1e-9)
            assert tip_margins(env.config, env.layout).min() >= STATIC_TIP_MARGIN
            if n >= 3:  # forces alone balance the weight when grasps surround the CoM
                assert np.abs(moment).max() < 0.05 * np.abs(force).max()


def test_a_payload_no_random_layout_carries_is_a_clear_error():
    # 0.8 kg with its centre of mass 0.85 m off centre, past the 0.5 m rim (as a long
    # handle would put it): no two-robot layout holds it. It failed at reset, in the
    # layout's tipping check; the config now refuses it by name (no plate has its CoM
    # outside its outline), and no CoM inside a disk was found that two robots cannot hold.
    with pytest.raises(ConfigError, match=r"payload_com_offset must lie inside the payload"):
        transport_env.parallel_env(n_robots=2, payload_mass=0.8, payload_com_offset=(0.6, 0.6))
