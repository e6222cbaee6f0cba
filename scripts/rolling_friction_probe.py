"""Rolling resistance two ways: transport_v3's explicit moment against MuJoCo's rolling friction.

    python scripts/rolling_friction_probe.py

A free robot (``grasp_enabled=False``) drives straight on equal wheel commands until its
speed is steady (5 s). Its rolling drag is what the motors push beyond the viscous drag,
``2 tau / r - f_xi v`` (``baselines.dynamics.RobotParams``), and should be ``C_rr F_n``,
``F_n`` the two wheels' load. Two implementations:

* ``explicit``: the env's, ``TransportPhysics.rolling_moments_of`` (a moment
  ``C_rr r F_n`` against the spin, applied before every physics step);
* ``condim6``: MuJoCo's own, the wheels' floor contacts at ``condim`` 6 with rolling
  friction ``C_rr r`` (torsional 0, ``priority`` 1 so the wheel's coefficients are used),
  and no explicit moment.

docs/env.md ("Rolling resistance") quotes the range of the table this prints.
"""

from __future__ import annotations

import mujoco
import numpy as np

import transport_env.physics as physics_module
from baselines.dynamics import RobotParams
from transport_env.config import TransportConfig
from transport_env.layout import make_layout
from transport_env.physics import TransportPhysics
from transport_env.robot import RobotSpec
from transport_env.scene import build_xml

SETTLE_STEPS = 2500  # 5 s at 2 ms: 17 drag time constants
COMMANDS = (-0.2, -0.4, -0.6)
ROLLING = (0.05, 0.1)


def _condim6_model(c_rr: float):
    def build(config: TransportConfig):
        spec = config.robot
        rolling = f"{c_rr * spec.wheel_radius:.9g}"
        xml = build_xml(config).replace(
            f'condim="3"\n              friction="{spec.wheel_friction} 0 0"',
            f'condim="6" priority="1"\n              friction="{spec.wheel_friction} 0 {rolling}"')
        return mujoco.MjModel.from_xml_string(xml)
    return build


def steady(c_rr: float, command: float, how: str) -> dict:
    explicit = how == "explicit"
    spec = RobotSpec(wheel_rolling_resistance=c_rr if explicit else 0.0)
    config = TransportConfig(n_robots=2, layout="even", grasp_enabled=False, payload_mass=0.5, robot=spec)
    original = physics_module.build_model
    if not explicit:
        physics_module.build_model = _condim6_model(c_rr)
    try:
        physics = TransportPhysics(config)
    finally:
        physics_module.build_model = original
    physics.reset(make_layout(config, np.random.default_rng(0)))
    controls = np.zeros((2, 3))
    controls[:, :2] = command
    physics.set_controls(controls)
    physics.step(SETTLE_STEPS)
    speeds, loads = [], []
    for _ in range(500):  # 1 s more, averaged: condim 6 does not settle to one state
        physics.step(1)
        speeds.append(abs(float(physics.proprioception().forward_speed[0])))
        loads.append(float(physics.wheel_normal_forces()[0].sum()))
    speed, load = float(np.mean(speeds)), float(np.mean(loads))
    drive = 2 * abs(command) * spec.wheel_torque_limit / spec.wheel_radius
    drag = drive - RobotParams.from_spec(spec).f_xi * speed
    return {"speed": speed, "load": load, "drag": drag, "load_range": (min(loads), max(loads))}


def main() -> None:
    weight_share = steady(0.0, COMMANDS[0], "explicit")["load"]
    print(f"wheel load with no rolling resistance: {weight_share:.3f} N (two wheels)\n")
    print("| C_rr | command | implementation | speed, m/s | F_n, N | drag, N | drag / (C_rr F_n at rest) |")
    print("|---|---|---|---|---|---|---|")
    for c_rr in ROLLING:
        for command in COMMANDS:
            for how in ("explicit", "condim6"):
                r = steady(c_rr, command, how)
                lo, hi = r["load_range"]
                load = f"{r['load']:.3f}" if hi - lo < 1e-6 else f"{r['load']:.2f} ({lo:.2f}-{hi:.2f})"
                print(f"| {c_rr:g} | {command:g} | {how} | {r['speed']:.4f} | {load} | {r['drag']:.4f} | "
                      f"{r['drag'] / (c_rr * weight_share):.3f} |")


if __name__ == "__main__":
    main()
