"""Builds the MuJoCo model of the transport scene from a ``TransportConfig``.

The model is generated as MJCF text (readable with ``transport info --xml``) and
compiled once per env. Robot placements are not baked in: they are applied to
``qpos`` and to the payload's grasp sites at every reset, so one compiled model serves
every seeded layout.

Names (looked up by ``transport_env.physics``, never by index):
    payload, payload_root, payload_grasp_{i}: the payload body, its free joint and
        the grasp point of robot i on its boundary; payload_grasp_{i}_top the point
        ``GRASP_HINGE_SPAN`` above it.
    robot_{i}, robot_{i}_root: robot i's core body and free joint.
    robot_{i}_wheel_right / _left: wheel bodies, hinge joints and motors.
    robot_{i}_arm: the arm body, hinge joint and motor; robot_{i}_grasp its tip site,
        robot_{i}_grasp_top the point ``GRASP_HINGE_SPAN`` above it.
    grasp_{i}, grasp_{i}_top: the two ``connect`` equalities of robot i's grasp,
        robot_{i}_grasp to payload_grasp_{i} and robot_{i}_grasp_top to
        payload_grasp_{i}_top.

The grasp (v1). The paper's planar point grasp lets the payload turn about the grasp
point in the plane only; in 3D that is a hinge about the vertical through the grasp
point. MuJoCo has no hinge equality, and the payload must stay a free body (a kinematic
hinge would make it a child of one arm), so each grasp is two ``connect`` (ball-joint)
equalities stacked on that vertical, ``GRASP_HINGE_SPAN`` apart. Two coincident-axis
balls leave exactly the rotation about the line through them free: a vertical hinge.
The pair carries the moment that tips the payload as a couple of horizontal forces over
the span, so the couple's stiffness, set by the span and the equality ``solref``, is
the hinge's roll/pitch stiffness (``GRASP_SOLREF``). v0's single ``connect`` let the
payload swing about the line through two grasp points, and with N = 2 rest on the floor.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from transport_env.config import TransportConfig
from transport_env.robot import FLOOR_FRICTION, GRAVITY, RobotSpec

PAYLOAD_THICKNESS = 0.02
"""m. The payload is a plate whose mid-plane is the grasp plane."""
PAYLOAD_COM_DROP = 0.03
"""m. The payload's centre of mass sits this far below the grasp plane, as a load slung
under a carrying frame. With only two point grasps (N = 2) the payload could otherwise
roll freely about the line through them; hanging below it, it is a stable pendulum."""
GRASP_HINGE_SPAN = 0.03
"""m. Vertical distance between the two ``connect`` points of one grasp (a 3 cm tall
gripper). The hinge's tilt stiffness grows with its square."""
GRASP_SOLREF = "0.004 1"
"""``solref`` of the grasp equalities: time constant 4 ms (MuJoCo's floor for a 2 ms
step is 2 x timestep) instead of the default 20 ms; the couple over 3 cm is soft at
20 ms (``python scripts/v1_grasp_probe.py`` prints the probe's numbers)."""
GRASP_SOLIMP = "0.99 0.99 0.001"
"""``solimp`` of the grasp equalities: impedance 0.99 instead of MuJoCo's 0.9-0.95, so
the constraint's steady violation under load is about ten times smaller."""
CONTACT_SOLREF = "0.004 1"
CONTACT_SOLIMP = "0.95 0.99 0.001"
"""Contact ``solref``/``solimp`` of every geom (wheels, casters, chassis, payload,
floor). With hinge grasps a payload moment reaches the robots' cores; soft contacts let
the cores lean by it, a leaning arm axis turns the carried load into a torque about
the arm and wheel joints, and a robot team at zero action creeps. At MuJoCo's default
contacts (20 ms, 0.9-0.95) two robots holding a chord 11 cm from the centre of mass
crept 108 mm in 60 s; with these 1 mm (``scripts/v1_grasp_probe.py``)."""
ARM_STOP_COMPLIANCE = 0.01
"""rad (0.57 deg). MuJoCo's joint stops are soft: pressed by the arm motor and the
payload, the arm goes a few tenths of a degree past the modelled range. The range is
therefore compiled this much inside ``RobotSpec.arm_limit`` so that the arm itself
stays within +-arm_limit_deg."""
ARM_LIMIT_SOLREF = "0.004 1"
"""A stiffer joint limit than MuJoCo's default (0.02 s): under full arm torque the
default let the arm overshoot 81 deg by several degrees, towards the singularity."""
CASTER_CONDIM = 1
"""Casters are frictionless (normal force only); priority makes MuJoCo use their
contact parameters instead of mixing in the floor's friction."""

CONSTRAINT_FORCE_SENSOR = "constraint_forces"
"""An accelerometer, read by nothing: a sensor of the acceleration stage makes every
``mj_step`` (and ``mujoco.batch``'s step) run ``mj_rnePostConstraint``, which fills
``cfrc_ext``, each body's external force from contacts and equality constraints. The
grasp forces (the arms' ``cfrc_ext``) and the wheel loads of the rolling resistance (the
wheels') are read from it, in the serial env and from the batch alike (``mujoco.batch``
binds ``cfrc_ext`` but not ``efc_force``)."""

# Collision bits: the floor touches everything, robots touch each other, and the
# payload, which rides above the robots, touches only the floor.
_FLOOR_BITS = 'contype="1" conaffinity="0"'
_ROBOT_BITS = 'contype="2" conaffinity="3"'
_PAYLOAD_BITS = 'contype="4" conaffinity="1"'
_NO_COLLISION = 'contype="0" conaffinity="0"'

_ROBOT_RGBA = "0.25 0.45 0.85 1"
_WHEEL_RGBA = "0.1 0.1 0.1 1"
_ARM_RGBA = "0.95 0.6 0.1 1"
_PAYLOAD_RGBA = "0.8 0.3 0.3 0.85"


def _vec(values) -> str:
    return " ".join(f"{float(v):.9g}" for v in values)


def _box_inertia(mass: float, half: tuple[float, float, float]) -> tuple[float, float, float]:
    x, y, z = (2 * h for h in half)
    return (mass * (y * y + z * z) / 12, mass * (x * x + z * z) / 12, mass * (x * x + y * y) / 12)


def wheel_inertia(spec: RobotSpec) -> tuple[float, float, float]:
    """Diagonal inertia of a wheel (a solid disk), axle along local y, kg m^2."""
    m, r, w = spec.wheel_mass, spec.wheel_radius, spec.wheel_width
    spin = 0.5 * m * r * r
    across = m * (3 * r * r + w * w) / 12
    return (across, spin, across)


def arm_inertia(spec: RobotSpec) -> tuple[float, float, float]:
    """Diagonal inertia of the arm (a thin uniform rod along local x) about its CoM."""
    m, length = spec.arm_mass, spec.arm_length
    transverse = m * length * length / 12
    # The axial value only keeps the diagonal positive; capped by the transverse one so that
    # a very short arm still satisfies MuJoCo's triangle inequality (found by test_fuzz.py).
    return (min(1e-7, transverse), transverse, transverse)


def core_inertia(spec: RobotSpec) -> tuple[float, float, float]:
    """Diagonal inertia of the core body (a solid box) about its CoM, kg m^2."""
    return _box_inertia(spec.core_mass, spec.chassis_half_size)


def _robot_xml(i: int, spec: RobotSpec) -> str:
    r, b = spec.wheel_radius, spec.half_track
    hx, hy, hz = spec.chassis_half_size
    cz = spec.chassis_height_offset
    caster_z = spec.caster_radius - r
    cx, cy = spec.caster_offset
    casters = "\n".join(
        f'      <geom name="robot_{i}_caster_{k}" type="sphere" size="{spec.caster_radius}" '
        f'pos="{sx * cx} {sy * cy} {caster_z}" priority="1" condim="{CASTER_CONDIM}" '
        f'friction="0 0 0" {_ROBOT_BITS} rgba="0.6 0.6 0.6 1"/>'
        for k, (sx, sy) in enumerate(((1, 1), (1, -1), (-1, 1), (-1, -1)))
    )
    wheels = []
    for side, y in (("right", -b), ("left", b)):
        wheels.append(f"""
      <body name="robot_{i}_wheel_{side}" pos="0 {y} 0">
        <joint name="robot_{i}_wheel_{side}" type="hinge" axis="0 1 0" damping="{spec.wheel_damping}"/>
        <inertial pos="0 0 0" mass="{spec.wheel_mass}" diaginertia="{_vec(wheel_inertia(spec))}"/>
        <geom name="robot_{i}_wheel_{side}" type="sphere" size="{r}" condim="3"
              friction="{spec.wheel_friction} 0 0" {_ROBOT_BITS} rgba="0 0 0 0"/>
        <geom type="cylinder" size="{r} {0.5 * spec.wheel_width}" zaxis="0 1 0" {_NO_COLLISION}
              mass="0" rgba="{_WHEEL_RGBA}"/>
      </body>""")
    arm_z = spec.grasp_height - r
    limit = spec.arm_limit - ARM_STOP_COMPLIANCE
    return f"""
    <body name="robot_{i}" pos="0 0 {r}">
      <freejoint name="robot_{i}_root"/>
      <inertial pos="0 0 0" mass="{spec.core_mass}" diaginertia="{_vec(core_inertia(spec))}"/>
      <geom name="robot_{i}_chassis" type="box" size="{hx} {hy} {hz}" pos="0 0 {cz}"
            {_ROBOT_BITS} rgba="{_ROBOT_RGBA}"/>
      <geom type="cylinder" size="0.008 {0.5 * (arm_z - cz)}" pos="0 0 {0.5 * (arm_z + cz)}"
            {_NO_COLLISION} mass="0" rgba="0.3 0.3 0.3 1"/>
      <geom type="box" size="0.02 0.01 0.004" pos="{hx - 0.02} 0 {cz + hz}"
            {_NO_COLLISION} mass="0" rgba="1 1 1 1"/>
{casters}{"".join(wheels)}
      <body name="robot_{i}_arm" pos="0 0 {arm_z}">
        <joint name="robot_{i}_arm" type="hinge" axis="0 0 1" range="{-limit} {limit}"
               damping="{spec.arm_damping}" solreflimit="{ARM_LIMIT_SOLREF}"/>
        <inertial pos="{spec.arm_com} 0 0" mass="{spec.arm_mass}" diaginertia="{_vec(arm_inertia(spec))}"/>
        <geom type="capsule" fromto="0 0 0 {spec.arm_length} 0 0" size="0.006" {_NO_COLLISION}
              mass="0" rgba="{_ARM_RGBA}"/>
        <site name="robot_{i}_grasp" pos="{spec.arm_length} 0 0" size="0.008"/>
        <site name="robot_{i}_grasp_top" pos="{spec.arm_length} 0 {GRASP_HINGE_SPAN}" size="0.005"/>
      </body>
    </body>"""


def _payload_xml(config: TransportConfig) -> tuple[str, str]:
    """(asset xml, body xml) of the payload."""
    t = PAYLOAD_THICKNESS
    asset = ""
    if config.payload_shape == "disk":
        geom = f'type="cylinder" size="{config.payload_size} {0.5 * t}"'
    elif config.payload_shape == "rectangle":
        length, width = config.payload_size
        geom = f'type="box" size="{0.5 * length} {0.5 * width} {0.5 * t}"'
    else:
        verts = [(x, y, z) for x, y in config.payload_size for z in (-0.5 * t, 0.5 * t)]
        asset = f'<mesh name="payload_mesh" vertex="{_vec(np.ravel(verts))}"/>'
        geom = 'type="mesh" mesh="payload_mesh"'
    inertia = config.payload_inertia
    # Only the yaw inertia is specified; a thin plate's roll and pitch inertias add to
    # its yaw inertia (perpendicular-axis theorem), split evenly here.
    cx, cy = config.payload_com_offset
    sites = "\n".join(
        f'      <site name="payload_grasp_{i}" pos="0 0 0" size="0.01" rgba="0 1 0 1"/>\n'
        f'      <site name="payload_grasp_{i}_top" pos="0 0 0" size="0.005" rgba="0 1 0 1"/>'
        for i in range(config.n_robots)
    )
    body = f"""
    <body name="payload" pos="0 0 {config.robot.grasp_height}">
      <freejoint name="payload_root"/>
      <inertial pos="{cx} {cy} {-PAYLOAD_COM_DROP}" mass="{config.payload_mass}"
                diaginertia="{0.5 * inertia} {0.5 * inertia} {inertia}"/>
      <geom name="payload_geom" {geom} {_PAYLOAD_BITS} mass="0" rgba="{_PAYLOAD_RGBA}"/>
      <site name="payload_com" pos="{cx} {cy} 0" size="0.015" rgba="1 1 0 1"/>
      <camera name="track" mode="track" pos="0 -2.0 1.7" xyaxes="1 0 0 0 0.65 0.76"/>
{sites}
    </body>"""
    return asset, body


def build_xml(config: TransportConfig) -> str:
    """The scene's MJCF text for ``config``."""
    robots = "".join(_robot_xml(i, config.robot) for i in range(config.n_robots))
    payload_asset, payload_body = ("", "")
    equality = ""
    if config.grasp_enabled:
        payload_asset, payload_body = _payload_xml(config)
        connects = "\n".join(
            f'    <connect name="grasp_{i}{end}" site1="robot_{i}_grasp{end}" '
            f'site2="payload_grasp_{i}{end}" solref="{GRASP_SOLREF}" solimp="{GRASP_SOLIMP}"/>'
            for i in range(config.n_robots)
            for end in ("", "_top")
        )
        equality = f"  <equality>\n{connects}\n  </equality>"
    actuators = "\n".join(
        f'    <motor name="robot_{i}_{part}" joint="robot_{i}_{part}" gear="{gear}" ctrlrange="-1 1"/>'
        for i in range(config.n_robots)
        for part, gear in (
            ("wheel_right", config.robot.wheel_torque_limit),
            ("wheel_left", config.robot.wheel_torque_limit),
            ("arm", config.robot.arm_torque_limit),
        )
    )
    return f"""<mujoco model="transport_v3">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{config.physics_dt}" integrator="implicitfast" cone="elliptic"
          gravity="0 0 {-GRAVITY}"/>
  <visual>
    <global offwidth="1280" offheight="720"/>
    <quality shadowsize="2048"/>
  </visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.85 0.85 0.85" rgb2="0.7 0.7 0.7"
             width="256" height="256"/>
    <material name="grid" texture="grid" texrepeat="1 1" texuniform="true"/>
    {payload_asset}
  </asset>
  <default>
    <geom solref="{CONTACT_SOLREF}" solimp="{CONTACT_SOLIMP}"/>
  </default>
  <worldbody>
    <light name="sun" pos="0 0 6" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="0 0 0.05" material="grid" friction="{FLOOR_FRICTION} 0.005 0.0001"
          {_FLOOR_BITS}/>
    <camera name="overview" pos="0 -6 6" xyaxes="1 0 0 0 0.7 0.7"/>
{payload_body}{robots}
  </worldbody>
{equality}
  <actuator>
{actuators}
  </actuator>
  <sensor>
    <accelerometer name="{CONSTRAINT_FORCE_SENSOR}" site="robot_0_grasp"/>
  </sensor>
</mujoco>
"""


def build_model(config: TransportConfig) -> mujoco.MjModel:
    """Compile the scene for ``config``."""
    return mujoco.MjModel.from_xml_string(build_xml(config))


def yaw_quat(yaw: float) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a rotation by ``yaw`` about world z."""
    return np.array([math.cos(0.5 * yaw), 0.0, 0.0, math.sin(0.5 * yaw)])
