"""Bad input gets a clear error naming the field and the allowed range."""

import json
import math

import numpy as np
import pytest

import transport_env
from transport_env import ActionError, ConfigError, TransportConfig


@pytest.mark.parametrize("fields, match", [
    ({"n_robots": 1}, r"n_robots must be an integer in \[2, 32\]"),
    ({"n_robots": 33}, r"n_robots must be an integer in \[2, 32\]"),
    ({"payload_mass": -1.0}, r"payload_mass must be > 0"),
    ({"payload_mass": float("nan")}, r"payload_mass must be finite"),
    ({"payload_mass": 10.0}, r"payload_mass must be in \(0, 3.2\] kg"),
    ({"payload_shape": "triangle"}, r"payload_shape must be one of \['disk', 'rectangle', 'polygon'\]"),
    ({"payload_shape": "rectangle", "payload_size": 0.5}, r"payload_size must be a list of 2"),
    ({"payload_shape": "polygon", "payload_size": [[0, 0], [1, 0], [0.5, 0.1], [1, 1], [0, 1]]},
     r"strictly convex"),
    ({"payload_inertia": 0.0}, r"payload_inertia must be > 0"),
    ({"target_speed": 2.0}, r"target_speed must be in \(0.0, 0.5\]"),
    ({"target_heading_deg": float("inf")}, r"target_heading_deg must be finite"),
    ({"layout": "grid"}, r"layout must be one of"),
    ({"layout": "explicit"}, r"needs placements"),
    ({"control_dt": 0.02}, r"control_dt must be in"),
    ({"control_dt": 0.005, "physics_dt": 0.002}, r"whole multiple"),
    ({"obs_noise": -0.1}, r"obs_noise must be in"),
    # Below the floor's coefficient a tyre's would not take effect (MuJoCo takes the larger).
    ({"robot": {"wheel_friction": 0.5}}, r"robot.wheel_friction must be in \[1.0, inf\]"),
    # With no grasp there is no payload to change or grasp force to weigh.
    ({"grasp_enabled": False, "mass_change": {"time_s": 1.0, "factor": 2.0}},
     r"mass_change needs grasp_enabled"),
    ({"grasp_enabled": False, "reward": {"grasp_force": 0.1}},
     r"reward.grasp_force must be 0 with grasp_enabled"),
])
def test_bad_config_values_are_refused_with_the_field_named(fields, match):
    with pytest.raises(ConfigError, match=match):
        TransportConfig(**fields)


@pytest.mark.parametrize("fields, match", [
    ({"target_speed": 0.0}, r"target_speed must be in \(0.0, 0.5\], got 0.0"),
    ({"target_speed": -0.1}, r"target_speed must be in \(0.0, 0.5\], got -0.1"),
    ({"schedule": [{"start_s": 0.0, "target_speed": 0.2, "target_heading_deg": 0.0},
                   {"start_s": 5.0, "target_speed": 0.0, "target_heading_deg": 0.0}],
      "target_speed": 0.2, "target_heading_deg": 0.0},
     r"schedule\[\].target_speed must be in \(0.0, 0.5\], got 0.0"),
])
def test_a_target_speed_of_zero_or_less_is_refused_by_name(fields, match):
    """The relative speed error (and the tolerance band) divide by v_des: a target of 0
    was taken, and the metrics then divided by it."""
    with pytest.raises(ConfigError, match=match):
        TransportConfig(**fields)


def test_a_training_target_speed_range_from_zero_is_refused_by_name():
    from agents.config_source import ConfigSource

    with pytest.raises(ConfigError, match=r"target_speed_range must be in \(0.0, 0.5\], got 0.0"):
        ConfigSource(target_speed_range=(0.0, 0.3))


TRIANGLE = [[0.4, 0.0], [-0.2, 0.3], [-0.2, -0.3]]


@pytest.mark.parametrize("fields, match", [
    ({"payload_size": 0.5, "payload_com_offset": (0.6, 0.6)},
     r"payload_com_offset must lie inside the payload, less than its radius 0.5 m from its centre, "
     r"got \(0.6, 0.6\) \(0.849 m\)"),
    ({"payload_size": 0.5, "payload_com_offset": (0.5, 0.0)}, r"payload_com_offset .* radius 0.5 m"),
    ({"payload_shape": "rectangle", "payload_size": (0.6, 0.4), "payload_com_offset": (0.1, 0.25)},
     r"payload_com_offset must lie inside the payload, \|x\| < 0.3 m and \|y\| < 0.2 m \(half its "
     r"length and width\), got \(0.1, 0.25\)"),
    ({"payload_shape": "polygon", "payload_size": TRIANGLE, "payload_com_offset": (0.0, 0.3)},
     r"payload_com_offset must lie inside the payload's convex polygon \(payload_size\), got \(0, 0.3\): "
     r"beyond its edge from \(0.4, 0\) to \(-0.2, 0.3\)"),
])
def test_a_centre_of_mass_outside_the_payload_is_refused_by_name(fields, match):
    """A CoM outside the outline (no plate has one) failed only at reset, in the random
    layout's tipping check, with a message that did not name payload_com_offset."""
    with pytest.raises(ConfigError, match=match):
        TransportConfig(n_robots=2, payload_mass=0.4, **fields)


@pytest.mark.parametrize("shape, size, offset", [
    ("disk", 0.5, (0.49, 0.0)),
    ("rectangle", (0.6, 0.4), (-0.29, 0.19)),
    ("polygon", TRIANGLE, (0.39, 0.0)),
])
def test_a_centre_of_mass_just_inside_the_payload_is_taken(shape, size, offset):
    config = TransportConfig(payload_shape=shape, payload_size=size, payload_com_offset=offset)
    assert config.payload_com_offset == offset


def test_a_config_that_is_not_a_transport_config_is_refused_by_name():
    for config in ({"n_robots": 2}, "scenario.json"):
        with pytest.raises(ConfigError, match="config must be a TransportConfig"):
            transport_env.parallel_env(config=config)


def test_unknown_json_key_is_refused(tmp_path):
    path = tmp_path / "scenario.json"
    path.write_text(json.dumps({"n_robots": 4, "payload_colour": "red"}))
    with pytest.raises(ConfigError, match=r"unknown config key\(s\) \['payload_colour'\]"):
        TransportConfig.from_json(path)


def test_unknown_nested_key_is_refused():
    with pytest.raises(ConfigError, match=r"unknown robot key\(s\) \['wheels'\]"):
        TransportConfig.from_dict({"robot": {"wheels": 3}})


def test_keyword_fields_are_checked_like_json_ones():
    """parallel_env(**fields) takes the nested specs as dicts too, and refuses what
    from_dict refuses, with the same messages."""
    env = transport_env.parallel_env(n_robots=2, payload_mass=0.5, robot={"wheel_rolling_resistance": 0.05},
                                     reward={"action_rate": 1.0})
    assert env.config.robot.wheel_rolling_resistance == 0.05 and env.config.reward.action_rate == 1.0
    assert env.config.robot == transport_env.RobotSpec(wheel_rolling_resistance=0.05)
    for fields, match in (
        ({"payload_colour": "red"}, r"unknown config key\(s\) \['payload_colour'\]"),
        ({"robot": {"wheels": 3}}, r"unknown robot key\(s\) \['wheels'\]"),
        ({"robot": 3}, r"robot must be an object with keys \['wheel_radius'"),
        ({"schedule": [{"start_s": 0.0}]},
         r"schedule\[\] is missing the key\(s\) \['target_speed', 'target_heading_deg'\]"),
    ):
        with pytest.raises(ConfigError, match=match):
            transport_env.parallel_env(**fields)


def test_json_round_trip(tmp_path):
    config = TransportConfig(n_robots=5, payload_shape="polygon",
                             payload_size=[[0.5, 0], [0, 0.5], [-0.5, 0], [0, -0.5]],
                             payload_com_offset=[0.05, 0.0], payload_mass=1.5)
    path = tmp_path / "c.json"
    path.write_text(json.dumps(config.to_dict()))
    assert TransportConfig.from_json(path) == config


def test_config_is_frozen():
    config = TransportConfig()
    with pytest.raises(AttributeError):
        config.n_robots = 3


@pytest.mark.parametrize("bad, match", [
    (np.array([np.nan, 0, 0]), "must be finite"),
    (np.array([np.inf, 0, 0]), "must be finite"),
    (np.zeros(2), r"must have shape \(3,\)"),
    (["fast", 0, 0], r"must be 3 numbers \(right_wheel_torque, left_wheel_torque, arm_torque\)"),
    (["1", "-0.5", "0"], r"must be 3 numbers"),  # numpy would parse the text
    (np.array([1 + 1j, 0, 0]), r"must be 3 numbers"),  # numpy would drop the imaginary part
])
def test_bad_actions_are_refused(bad, match):
    env = transport_env.parallel_env(n_robots=2, payload_mass=0.5)
    env.reset(seed=0)
    actions = {a: np.zeros(3) for a in env.agents}
    actions["robot_1"] = bad
    with pytest.raises(ActionError, match=f"robot_1 {match}"):
        env.step(actions)


def test_actions_of_exact_numbers_are_taken():
    """Fraction and Decimal are numbers (numpy holds them as objects), not text."""
    from decimal import Decimal
    from fractions import Fraction

    env = transport_env.parallel_env(n_robots=2, payload_mass=0.5)
    env.reset(seed=0)
    env.step({"robot_0": [Fraction(1, 2), 0, 0], "robot_1": [Decimal("0.5"), 0, 0]})
    assert env.agents == ["robot_0", "robot_1"]


def test_unknown_agent_is_refused():
    env = transport_env.parallel_env(n_robots=2, payload_mass=0.5)
    env.reset(seed=0)
    with pytest.raises(ActionError, match="unknown agent 'robot_7'"):
        env.step({"robot_7": np.zeros(3)})


def test_out_of_range_actions_are_clipped():
    env = transport_env.parallel_env(n_robots=2, payload_mass=0.5)
    env.reset(seed=0)
    env.step({"robot_0": np.array([5.0, -5.0, 2.0]), "robot_1": np.zeros(3)})
    ctrl = env.data.ctrl[env.physics.actuators[0]]
    assert np.array_equal(ctrl, [1.0, -1.0, 1.0])
    wheel_torque = env.data.qfrc_actuator[env.physics.wheel_dof[0][0]]
    assert math.isclose(wheel_torque, env.config.robot.wheel_torque_limit)


@pytest.mark.parametrize("n", range(2, 33))
def test_every_default_works_for_every_team_size(n):
    """Issue 12, Done 2: every field but n_robots at its default constructs and resets."""
    env = transport_env.parallel_env(n_robots=n)
    obs, infos = env.reset(seed=0)
    assert len(obs) == n and env.physics.payload_floor_contact() is False
    assert env.config.payload_mass == pytest.approx(min(1.0, 0.75 * 0.4 * n))
    assert env.config.payload_size == pytest.approx(max(0.5, n * 0.0625))
    assert env.config == transport_env.TransportConfig().replace(n_robots=n)  # a default stays one
