"""Probe of the v1 hinge grasp: two robots hold a 0.8 kg disk (radius 0.5 m) at the ends
of a chord ``d`` from its centre of mass, zero action for 60 s. Prints a markdown table
per physics setting (the transport_v1 entry of CHANGELOG.md).
Run: ``PYTHONPATH=. python scripts/v1_grasp_probe.py``.
"""

from __future__ import annotations

import importlib
import math

import numpy as np

import transport_env
from transport_env import scene
from transport_env.layout import make_layout, tip_margins

SETTINGS = {
    # name: (grasp solref, grasp solimp, contact solref, contact solimp)
    "default equality and contacts": ("0.02 1", "0.9 0.95 0.001", "0.02 1", "0.9 0.95 0.001"),
    "grasp solref 4 ms": ("0.004 1", "0.9 0.95 0.001", "0.02 1", "0.9 0.95 0.001"),
    "grasp 4 ms + solimp 0.99": ("0.004 1", "0.99 0.99 0.001", "0.02 1", "0.9 0.95 0.001"),
    "v1 (grasp and contacts stiff)": (scene.GRASP_SOLREF, scene.GRASP_SOLIMP, scene.CONTACT_SOLREF,
                                      scene.CONTACT_SOLIMP),
}
# ``transport_env.env`` is also the name of the AEC constructor; fetch the module itself.
env_module = importlib.import_module("transport_env.env")
CHORDS = (0.0, 0.02, 0.05, 0.11, 0.13, 0.2, 0.34)


def chord_placements(d: float, radius: float = 0.5):
    y = math.sqrt(radius * radius - d * d)
    return [dict(grasp_point=(d, gy), arm_angle_deg=0.0, heading_deg=math.degrees(math.atan2(-gy, -d)))
            for gy in (y, -y)]


def hold(d: float) -> dict:
    config = transport_env.TransportConfig(n_robots=2, payload_mass=0.8, layout="explicit",
                                           placements=chord_placements(d), duration_s=60.0,
                                           end_on_payload_grounded=False)
    margin = float(tip_margins(config, make_layout(config, np.random.default_rng(0))).min())
    env = transport_env.TransportEnv(config)
    # The probe holds infeasible chords too, on purpose: skip the env's static check.
    check, env_module.static_load_problem = env_module.static_load_problem, lambda *_: None
    try:
        env.reset(seed=0)
    finally:
        env_module.static_load_problem = check
    phys = env.physics
    start = phys.payload_com()
    zero = {a: np.zeros(3) for a in env.agents}
    tilt = robot_tilt = 0.0
    grounded = steps = 0
    while env.agents:
        env.step(zero)
        steps += 1
        tilt = max(tilt, phys.payload_tilt())
        robot_tilt = max(robot_tilt, math.acos(min(1.0, float(phys.uprightness().min()))))
        grounded += phys.payload_floor_contact()
    end = phys.payload_com()
    return dict(margin=margin, sink=1e3 * (start[2] - end[2]), tilt=math.degrees(tilt),
                robot_tilt=math.degrees(robot_tilt), grounded=grounded / steps,
                drift=1e3 * float(np.linalg.norm(end[:2] - start[:2])))


def main() -> None:
    saved = (scene.GRASP_SOLREF, scene.GRASP_SOLIMP, scene.CONTACT_SOLREF, scene.CONTACT_SOLIMP)
    for name, values in SETTINGS.items():
        scene.GRASP_SOLREF, scene.GRASP_SOLIMP, scene.CONTACT_SOLREF, scene.CONTACT_SOLIMP = values
        print(f"\n{name}: grasp solref {values[0]}, solimp {values[1]}; contacts solref {values[2]}, "
              f"solimp {values[3]}\n")
        print("| chord from CoM [m] | static tip margin | sink [mm] | payload tilt [deg] | "
              "robot tilt [deg] | on the floor | drift in 60 s [mm] |")
        print("|---|---|---|---|---|---|---|")
        for d in CHORDS:
            m = hold(d)
            print(f"| {d:.2f} | {m['margin']:.0%} | {m['sink']:.2f} | {m['tilt']:.3f} | "
                  f"{m['robot_tilt']:.3f} | {m['grounded']:.0%} | {m['drift']:.1f} |", flush=True)
    scene.GRASP_SOLREF, scene.GRASP_SOLIMP, scene.CONTACT_SOLREF, scene.CONTACT_SOLIMP = saved


if __name__ == "__main__":
    main()
