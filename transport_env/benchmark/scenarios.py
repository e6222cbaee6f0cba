"""Named, seeded scenarios: each maps an episode seed to a ``TransportConfig``.

A fixed scenario returns the same config for every seed (the seed then only drives
the random layout and noise); a suite draws the config itself from the seed, so the
same (suite, seed) is the same episode for every policy.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from transport_env.config import TransportConfig, schedule_fields
from transport_env.errors import ConfigError, check_int_range
from transport_env.geometry import plate_inertia
from transport_env.robot import RobotSpec


@dataclass(frozen=True)
class Scenario:
    """A named source of episode configs.

    Attributes:
        name: registry key.
        description: one line for ``transport scenarios``.
        make: seed -> TransportConfig.
    """

    name: str
    description: str
    make: Callable[[int], TransportConfig]

    def config(self, seed: int) -> TransportConfig:
        return self.make(check_int_range("seed", seed, 0))


def paper_config() -> TransportConfig:
    """Section VI of the paper: 8 robots, 1 kg and 0.33 kg m^2 payload, 0.2 m/s at 30 deg,
    150 s, robots in an arbitrary (seeded random) configuration as in Fig. 1."""
    return TransportConfig(
        n_robots=8,
        payload_shape="disk",
        payload_size=0.5,
        payload_mass=1.0,
        payload_inertia=0.33,
        target_speed=0.2,
        target_heading_deg=30.0,
        layout="random",
        duration_s=150.0,
    )


def _random_payload(rng: np.random.Generator, n: int) -> dict:
    """A payload shape, size, mass and CoM offset for n robots."""
    scale = max(0.35, 0.055 * n + 0.1)  # boundary long enough for n robots
    shape = str(rng.choice(["disk", "rectangle", "polygon"]))
    if shape == "disk":
        size = float(scale * rng.uniform(1.0, 1.3))
    elif shape == "rectangle":
        aspect = rng.uniform(1.0, 1.8)
        size = (float(2 * scale * math.sqrt(aspect)), float(2 * scale / math.sqrt(aspect)))
    else:
        # Vertices on an ellipse, in angular order, are always strictly convex.
        k = int(rng.integers(5, 9))
        angles = np.linspace(0, 2 * math.pi, k, endpoint=False) + rng.uniform(-0.25, 0.25, k)
        a, b = scale * rng.uniform(1.1, 1.4), scale * rng.uniform(1.0, 1.2)
        size = tuple((float(a * math.cos(t)), float(b * math.sin(t))) for t in angles)
    mass = float(n * rng.uniform(0.1, 0.4))
    com = rng.uniform(-0.25, 0.25, 2) * scale
    return {
        "payload_shape": shape,
        "payload_size": size,
        "payload_mass": mass,
        "payload_inertia": plate_inertia(shape, size, mass),
        "payload_com_offset": (float(com[0]), float(com[1])),
    }


def random_config(seed: int, n_range: tuple[int, int], duration_s: float = 40.0) -> TransportConfig:
    """A randomised episode: N, payload shape/mass/CoM, heading and layout from ``seed``."""
    rng = np.random.default_rng([check_int_range("seed", seed, 0), n_range[0], n_range[1]])
    n = int(rng.integers(n_range[0], n_range[1] + 1))
    return TransportConfig(
        n_robots=n,
        target_speed=0.2,
        target_heading_deg=float(rng.uniform(-180.0, 180.0)),
        layout="random",
        duration_s=duration_s,
        **_random_payload(rng, n),
    )


FULL_SPEED_RANGE = (0.05, 0.4)
"""m/s: the target speeds of ``random-full``."""
FULL_EVENT_WINDOW_S = (4.0, 16.0)
"""s: when ``random-full``'s events and second legs happen. Inside the first 20 s, so that
a training episode cut to 20 s still meets them."""


def random_full_config(seed: int, n_range: tuple[int, int] = (2, 16), duration_s: float = 40.0
                       ) -> TransportConfig:
    """``random_config``, then each of: a target speed in ``FULL_SPEED_RANGE``; sensor noise
    (half the episodes); a second leg of a random speed and heading (a third of them); one
    robot's motors failing (a fifth, N >= 4); the payload's mass changing by 0.5-2x, within
    capacity (a fifth). The draws have a generator of their own, so the team, payload and
    heading are ``random_config``'s for the same seed."""
    config = random_config(seed, n_range, duration_s)
    rng = np.random.default_rng([seed, n_range[0], n_range[1], 1])
    n = config.n_robots
    changes: dict = {"target_speed": float(rng.uniform(*FULL_SPEED_RANGE))}
    if rng.random() < 0.5:
        changes["obs_noise"] = float(rng.uniform(0.0, 1.0))
    if rng.random() < 1 / 3:
        changes.update(schedule_fields((
            {"start_s": 0.0, "target_speed": changes["target_speed"],
             "target_heading_deg": config.target_heading_deg},
            {"start_s": float(rng.uniform(*FULL_EVENT_WINDOW_S)),
             "target_speed": float(rng.uniform(*FULL_SPEED_RANGE)),
             "target_heading_deg": float(config.target_heading_deg + rng.uniform(-90.0, 90.0))},
        )))
    if n >= 4 and rng.random() < 0.2:
        changes["motor_failures"] = ({"robot": int(rng.integers(n)),
                                      "time_s": float(rng.uniform(*FULL_EVENT_WINDOW_S))},)
    if rng.random() < 0.2:
        factor = float(rng.uniform(0.5, min(2.0, config.payload_capacity / config.payload_mass)))
        changes["mass_change"] = {"time_s": float(rng.uniform(*FULL_EVENT_WINDOW_S)), "factor": factor}
    return config.replace(**changes)


SCENARIOS: dict[str, Scenario] = {}


def register(scenario: Scenario) -> Scenario:
    if scenario.name in SCENARIOS:
        raise ConfigError(f"scenario {scenario.name!r} is already registered")
    SCENARIOS[scenario.name] = scenario
    return scenario


register(Scenario("paper", "the paper's section VI run: N=8, 1 kg, 0.2 m/s at 30 deg, 150 s",
                  lambda seed: paper_config()))
register(Scenario("random-small", "N=2-4, random payload shape/mass/CoM/heading, 40 s",
                  lambda seed: random_config(seed, (2, 4))))
register(Scenario("random-medium", "N=5-8, random payload shape/mass/CoM/heading, 40 s",
                  lambda seed: random_config(seed, (5, 8))))
register(Scenario("random-large", "N=9-16, random payload shape/mass/CoM/heading, 40 s",
                  lambda seed: random_config(seed, (9, 16))))
for _n in (12, 16, 24):
    register(Scenario(f"random-n{_n}", f"N={_n} exactly, otherwise as random-large, 40 s",
                      lambda seed, n=_n: random_config(seed, (n, n))))
register(Scenario("robust", "N=2-16, every payload shape, 0.1-0.4 kg per robot, CoM offsets, "
                  "any heading, random layouts, 40 s (the controller's robustness suite)",
                  lambda seed: random_config(seed, (2, 16))))

register(Scenario("random-full", "as robust, and 0.05-0.4 m/s, sensor noise, a second leg, a motor "
                  "failure or a mass change drawn per episode, 40 s (the training distribution)",
                  random_full_config))


STRESS_DURATION_S = 60.0
WAYPOINT_LEGS = (
    {"start_s": 0.0, "target_speed": 0.2, "target_heading_deg": 30.0},
    {"start_s": 30.0, "target_speed": 0.15, "target_heading_deg": 90.0},
    {"start_s": 60.0, "target_speed": 0.2, "target_heading_deg": -30.0},
)


def _stress(**changes) -> Callable[[int], TransportConfig]:
    base = paper_config().replace(duration_s=STRESS_DURATION_S)
    config = base.replace(**changes)
    return lambda seed: config


_CAPACITY = paper_config().payload_capacity
register(Scenario("heavy", f"paper scenario with the payload at the robots' capacity "
                  f"({_CAPACITY:g} kg for 8), inertia scaled alike, 60 s",
                  _stress(payload_mass=_CAPACITY, payload_inertia=0.33 * _CAPACITY)))
register(Scenario("noisy", "paper scenario with sensor noise (obs_noise=1: heading 1 deg, yaw rate "
                  "0.02 rad/s, speed 0.005 m/s, arm 0.5 deg, arm rate 0.02 rad/s), 60 s",
                  _stress(obs_noise=1.0)))
register(Scenario("robot-failure", "paper scenario; robot_0's motors go limp at t=20 s, it keeps "
                  "holding the payload, 60 s",
                  _stress(motor_failures=({"robot": 0, "time_s": 20.0},))))
MASS_CHANGE_ROLLING_RESISTANCE = 0.1
"""``C_rr`` of the ``mass-change`` scenario's wheels. The payload is carried, so at
constant speed its mass needs no force; only a load-dependent drag makes the doubling
felt at steady state. It is large enough that the doubling moves a fixed law outside the
5% band (docs/results.md, ``mass-change``, has the measurement at 0.05 and 0.1)."""
register(Scenario("mass-change", f"paper scenario at half capacity ({_CAPACITY / 2:g} kg) on wheels "
                  f"with rolling resistance C_rr={MASS_CHANGE_ROLLING_RESISTANCE:g}; the payload's mass "
                  f"and inertia double at t=30 s, 60 s",
                  _stress(payload_mass=_CAPACITY / 2, payload_inertia=0.33 * _CAPACITY / 2,
                          robot=RobotSpec(wheel_rolling_resistance=MASS_CHANGE_ROLLING_RESISTANCE),
                          mass_change={"time_s": 30.0, "factor": 2.0})))
register(Scenario("waypoints", "three straight legs: 0.2 m/s at 30 deg, 0.15 m/s at 90 deg from "
                  "t=30 s, 0.2 m/s at -30 deg from t=60 s; 90 s",
                  _stress(duration_s=90.0, **schedule_fields(WAYPOINT_LEGS))))


def get_scenario(name_or_path: str) -> Scenario:
    """A registered scenario by name, or a JSON scenario file (TransportConfig fields)."""
    if name_or_path in SCENARIOS:
        return SCENARIOS[name_or_path]
    if name_or_path.endswith(".json"):
        if not Path(name_or_path).is_file():
            raise ConfigError(f"scenario file {name_or_path!r} does not exist")
        config = TransportConfig.from_json(name_or_path)
        return Scenario(name_or_path, f"scenario file {name_or_path}", lambda seed: config)
    raise ConfigError(
        f"unknown scenario {name_or_path!r}; known: {sorted(SCENARIOS)} or a path to a .json file"
    )
