"""Property-based fuzzing of every public input edge (Hypothesis).

The property, everywhere: an input is either accepted (and the env then steps cleanly)
or refused with a ``ConfigError``/``ActionError`` whose message names the field (or
argparse exits with status 2). No other exception, and no hang (Hypothesis's deadline).

Failing examples Hypothesis found are kept as explicit ``@example``s above each test:
they are readable, reviewed with the code, and stay valid when a strategy changes,
which a database directory of opaque, hash-keyed blobs does not.
"""

from __future__ import annotations

import dataclasses
import json
import math
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

import transport_env
from agents.train_config import TrainConfig
from transport_env import ActionError, ConfigError, TransportConfig
from transport_env.benchmark.registry import load_policy
from transport_env.benchmark.scenarios import SCENARIOS, get_scenario
from transport_env.cli import main
from transport_env.config import MassChange, MotorFailure, Placement, RewardWeights, Segment
from transport_env.robot import RobotSpec

FUZZ = settings(max_examples=150, deadline=30_000, suppress_health_check=[HealthCheck.too_slow],
                database=None)
"""Bounded so that the whole file runs in about a minute; the deadline (30 s) is the hang
detector, far above the slowest accepted example (building and stepping N = 32)."""

CLASSES = (TransportConfig, RobotSpec, RewardWeights, Placement, Segment, MotorFailure, MassChange)
FIELD_NAMES = sorted({f.name for cls in CLASSES for f in dataclasses.fields(cls)})

scalars = st.one_of(
    st.none(), st.booleans(), st.integers(-10**6, 10**6),
    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=8),
    st.sampled_from([0, 1, 2, 0.5, -1.0, 1e-9, 1e9, "disk", "explicit", "random"]),
)
hostile = st.recursive(
    scalars,
    lambda inner: st.one_of(st.lists(inner, max_size=4),
                            st.dictionaries(st.sampled_from(FIELD_NAMES + ["bogus"]), inner, max_size=3)),
    max_leaves=8,
)


def nested(cls: type) -> st.SearchStrategy:
    """A dict of some of ``cls``'s fields, each valid-looking or hostile."""
    names = [f.name for f in dataclasses.fields(cls)]
    return st.dictionaries(st.sampled_from(names + ["bogus"]), hostile, max_size=3)


def listed(cls: type) -> st.SearchStrategy:
    return st.one_of(hostile, st.lists(st.one_of(nested(cls), hostile), max_size=3))


TOP = [f.name for f in dataclasses.fields(TransportConfig)]


def reals(low: float, high: float) -> st.SearchStrategy:
    return st.one_of(st.floats(low, high), st.sampled_from([low, high]))


pair = st.lists(reals(-0.1, 0.1), min_size=2, max_size=2)
plausible = {  # in or near range, so that a good share of the configs is accepted and stepped
    "n_robots": st.integers(1, 33),
    "payload_shape": st.sampled_from(["disk", "rectangle", "polygon", "square"]),
    "payload_size": st.one_of(reals(0.0, 2.0), st.lists(reals(0.0, 3.0), min_size=2, max_size=2),
                              st.lists(st.lists(reals(-1.0, 1.0), min_size=2, max_size=2), max_size=6)),
    "payload_mass": reals(0.0, 4.0),
    "payload_inertia": reals(0.0, 3.0),
    "payload_com_offset": pair,
    "target_speed": reals(0.0, 0.6),
    "target_heading_deg": reals(-720.0, 720.0),
    "layout": st.sampled_from(["even", "random", "explicit"]),
    "duration_s": reals(0.0, 1.0),
    "control_dt": st.sampled_from([0.002, 0.004, 0.01, 0.003, 0.02]),
    "physics_dt": st.sampled_from([0.001, 0.002, 0.005, 0.01]),
    "obs_noise": reals(0.0, 120.0),
    "schedule": st.lists(st.fixed_dictionaries({"start_s": reals(0.0, 1.0), "target_speed": reals(0.0, 0.6),
                                                "target_heading_deg": reals(-90.0, 90.0)}), max_size=3),
    "motor_failures": st.lists(st.fixed_dictionaries({"robot": st.integers(-1, 33),
                                                      "time_s": reals(0.0, 0.05)}), max_size=3),
    "mass_change": st.fixed_dictionaries({"time_s": reals(0.0, 0.05), "factor": reals(0.0, 12.0)}),
    "grasp_enabled": st.booleans(),
    "tip_angle_deg": reals(0.0, 95.0),
    "payload_drop_m": reals(0.0, 0.2),
    "robot": st.fixed_dictionaries({}, optional={"wheel_rolling_resistance": reals(0.0, 0.3),
                                                 "arm_length": reals(0.0, 0.3),
                                                 "chassis_half_size": st.lists(reals(0.0, 0.1), max_size=4),
                                                 "payload_capacity": reals(0.0, 1.0),
                                                 "wheel_torque_limit": reals(0.0, 0.2)}),
    "reward": st.fixed_dictionaries({}, optional={"speed": reals(-1.0, 2.0), "arm_margin": reals(0.0, 1.0),
                                                  "progress_saturation": reals(0.0, 1.2)}),
}
wild = {
    "robot": st.one_of(nested(RobotSpec), hostile),
    "reward": st.one_of(nested(RewardWeights), hostile),
    "schedule": listed(Segment),
    "motor_failures": listed(MotorFailure),
    "placements": listed(Placement),
    "mass_change": st.one_of(nested(MassChange), hostile),
}
field_value = {k: st.one_of(plausible[k], plausible[k], wild.get(k, hostile)) if k in plausible
               else wild.get(k, hostile) for k in TOP}
config_dicts = st.dictionaries(st.sampled_from(TOP + ["bogus"]), st.none(), max_size=4).flatmap(
    lambda keys: st.fixed_dictionaries({k: field_value.get(k, hostile) for k in keys}))


def names_a_field(message: str) -> bool:
    return any(name in message for name in FIELD_NAMES + ["config", "scenario"])


def accepted_then_steps(config: TransportConfig) -> None:
    """Build, reset and step the env under full-torque actions; a refused layout is fine."""
    config = config.replace(duration_s=max(config.control_dt, 0.05))
    env = transport_env.TransportEnv(config)
    try:
        env.reset(seed=0)
    except ConfigError as exc:
        assert names_a_field(str(exc)), exc
        return
    rng = np.random.default_rng(0)
    while env.agents:
        obs, rew, *_ = env.step({a: rng.choice([-1.0, 1.0], 3) for a in env.agents})
        assert all(np.isfinite(o).all() for o in obs.values()) and all(map(math.isfinite, rew.values()))


def check(build) -> None:
    try:
        config = build()
    except ConfigError as exc:
        assert names_a_field(str(exc)), f"message names no field: {exc}"
        return
    accepted_then_steps(config)


# Found by Hypothesis (or by the hostile-user sweep of issue 18) and fixed:
@example({"schedule": 0.5})  # 'float' object is not iterable
@example({"motor_failures": None})
@example({"placements": True, "layout": "explicit"})
@example({"schedule": "ab"})  # a string is iterable: each character was a leg
@example({"robot": {"chassis_half_size": 1.0}})  # len() of a float
@example({"robot": {"grasp_height": "x"}})  # compared with a float
@example({"placements": [{"grasp_point": 3, "arm_angle_deg": 0, "heading_deg": 0}], "layout": "explicit"})
@example({"bogus": 1, 0: 2})  # keys of mixed types did not sort
@example({"payload_shape": "polygon", "payload_size": None})
@given(config_dicts)
@FUZZ
def test_from_dict_accepts_or_names_the_field(data):
    check(lambda: TransportConfig.from_dict(data))


# Found by Hypothesis in CI and fixed: MuJoCo's ValueError on a degenerate inertia (a
# chassis 1e-157 m thick); robot masses and sizes now have floors (robot.MIN_PART_*).
@example({"robot": {"chassis_half_size": [0.0625, 0.0625, 1.7880957707005383e-157]}})
@example({"robot": {"core_mass": 1e-300}})  # below mjMINVAL
@example({"robot": {"arm_length": 1e-300}})  # fromto points too close
@given(config_dicts)
@FUZZ
def test_keyword_fields_accept_or_name_the_field(data):
    data = {k: v for k, v in data.items() if isinstance(k, str)}
    try:
        env = transport_env.parallel_env(**data)
    except ConfigError as exc:
        assert names_a_field(str(exc)), exc
        return
    accepted_then_steps(env.config)


json_texts = st.one_of(
    config_dicts.map(json.dumps),
    config_dicts.map(lambda d: json.dumps(d)[: max(1, len(json.dumps(d)) // 2)]),  # truncated
    st.text(max_size=30),
).map(str.encode) | st.binary(max_size=30)


@example(b'{"n_robots": 4,\n "payload_mass": }')  # syntax error on line 2
@example(b"\xff\xfe")  # not UTF-8
@given(json_texts)
@FUZZ
def test_from_json_accepts_or_names_the_file_or_field(text):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "scenario.json"
        path.write_bytes(text)
        try:
            config = TransportConfig.from_json(path)
        except ConfigError as exc:
            assert str(path) in str(exc) or names_a_field(str(exc)), exc
            return
    accepted_then_steps(config)


def test_json_syntax_error_names_the_file_and_line(tmp_path):
    path = tmp_path / "bad.json"
    path.write_text('{\n  "n_robots": 4,\n  "payload_mass": ,\n}\n')
    with pytest.raises(ConfigError, match=rf"{path}: not valid JSON: .* at line 3 column"):
        TransportConfig.from_json(path)


@pytest.fixture(scope="module")
def env2():
    return transport_env.parallel_env(n_robots=2, payload_mass=0.5)


action_values = st.one_of(
    hostile,
    st.lists(st.floats(allow_nan=True, allow_infinity=True, width=32), min_size=0, max_size=5),
    st.builds(np.asarray, st.lists(st.floats(-1e6, 1e6), min_size=3, max_size=3)),
    st.builds(lambda n: np.zeros(n), st.integers(0, 6)),
)


@example({"robot_0": [1.0, 2.0, 3.0], "robot_1": "abc"})
@example({"robot_0": {"a": 1}})
@given(st.dictionaries(st.sampled_from(["robot_0", "robot_1", "robot_2", "", "x"]), action_values,
                       min_size=1, max_size=3))
@settings(FUZZ, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
def test_actions_step_or_name_the_agent(env2, actions):
    if not env2.agents:
        env2.reset(seed=0)
    try:
        obs, rew, *_ = env2.step(actions)
    except ActionError as exc:
        assert any(a in str(exc) for a in actions), exc
        return
    assert all(np.isfinite(o).all() for o in obs.values()) and all(map(math.isfinite, rew.values()))


names = st.one_of(st.text(max_size=12), st.sampled_from(sorted(SCENARIOS)),
                  st.text(max_size=8).map(lambda s: s + ".json"))


@given(names)
@FUZZ
def test_scenario_names_resolve_or_are_refused(name):
    try:
        scenario = get_scenario(name)
    except ConfigError as exc:
        assert "scenario" in str(exc), exc
        return
    scenario.config(0)


SAFE_MODULES = ["transport_env.policy", "transport_env.config", "baselines.adaptive", "math", "builtins",
                "json", "transport_env", "agents.sb3.policy"]
policy_specs = st.one_of(
    st.text(max_size=12).filter(lambda s: ":" not in s),
    st.builds(lambda n, a: f"{n}:{a}", st.sampled_from(["adaptive", "calibrated", "fixed-gain", "naive",
                                                        "ppo", "zero", "random"]),
              st.one_of(st.text(max_size=10), st.sampled_from(["paper", "fixed", "nan", "-1", "1e9",
                                                               "agents/models/ppo.zip", "README.md"]))),
    st.builds(lambda m, c: f"{m}:{c}", st.sampled_from(SAFE_MODULES + ["", ".rel", "no_such_mod"]),
              st.one_of(st.sampled_from(["ZeroPolicy", "RandomPolicy", "TransportConfig", "pi", "loads",
                                         "int", "AdaptiveController", "PPOPolicy", "object"]),
                        st.text(max_size=6))),
)


@example("calibrated:nan")
@example(":ZeroPolicy")  # ValueError: empty module name
@example(".rel:X")  # TypeError: relative import without a package
@example("math:pi")  # not a class
@example("json:loads")
@example("naive:paper")  # the string reached NaiveController as its gains
@example("ppo:README.md")  # not a zip
@given(policy_specs)
@settings(FUZZ, max_examples=40)
def test_policy_specs_build_or_name_the_policy(env2, spec):
    try:
        policy = load_policy(spec)(env2)
    except ConfigError as exc:
        name, _, arg = spec.partition(":")
        assert any(part in str(exc) for part in ("policy", name, repr(arg)[1:-1])), exc
        return
    obs, _ = env2.reset(seed=0)
    policy.reset(0)
    env2.step(policy.act(obs))


cli_values = st.one_of(st.text(max_size=6), st.sampled_from(["0", "-1", "1", "2", "nan", "1e9", "2-8",
                                                             "2,4", "x.json", "paper", "zero", ""]))
cli_argv = st.one_of(
    st.lists(st.one_of(cli_values, st.sampled_from(["--steps", "--robots", "--json", "--seed", "-h"])),
             max_size=5),
    st.tuples(st.just("evaluate"), st.just("--policy"), st.sampled_from(["zero", "nope", "math:pi"]),
              st.just("--scenario"), cli_values, st.just("--episodes"),
              st.sampled_from(["0", "-1", "x"])).map(list),
    st.tuples(st.just("info"), st.just("--config"), cli_values).map(list),
    st.tuples(st.just("bench"), st.just("--robots"), cli_values, st.just("--steps"),
              st.sampled_from(["0", "1", "-5", "q"]), st.just("--json"), st.just("-")).map(list),
    st.tuples(st.just("soak"), st.just("--steps"), st.sampled_from(["0", "3", "-2", "x", "1e3"]),
              st.just("--no-progress"), st.just("--json"), st.just("-")).map(list),
    st.tuples(st.just("train"), st.sampled_from(["--robots", "--timesteps", "--envs", "--seed",
                                                  "--config", "--scenario", "--resume"]),
              cli_values, st.just("--timesteps"), st.just("0")).map(list),
)


@example(["bench", "--robots", "x", "--steps", "1", "--json", "-"])  # int("x") escaped
@example(["bench", "--robots", "40", "--steps", "1", "--json", "-"])
@example(["soak", "--steps", "-2", "--no-progress", "--json", "-"])
@example(["train", "--robots", "8-2", "--timesteps", "0"])
@example(["train", "--config", "0", "--timesteps", "0"])  # FileNotFoundError escaped
@example(["info", "--config", "\x00"])  # ValueError: embedded null byte
@given(cli_argv)
@settings(FUZZ, max_examples=40, suppress_health_check=[HealthCheck.too_slow,
                                                         HealthCheck.function_scoped_fixture])
def test_cli_arguments_run_or_exit_2(capsys, argv):
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse: --help exits 0, a bad argument 2
        assert exc.code in (0, 2), exc
        return
    assert code in (0, 2), (argv, code)
    if code == 2:
        assert "error" in capsys.readouterr().err


train_fields = st.dictionaries(
    st.sampled_from([f.name for f in dataclasses.fields(TrainConfig)] + ["bogus"]),
    st.one_of(hostile, st.sampled_from([[2, 8], [8, 2], [0, 3], [2.5, 3], 64, [64, 64], [], "random",
                                        [["speed", 1.0]], {"speed": 2.0}])),
    max_size=3,
)


@example({"n_range": 5})  # 'int' object is not iterable
@example({"net_arch": ["a"]})  # int("a")
@example({"workers": "2"})  # a removed field, refused by name
@example({"gamma": None})
@example({"reward": None})
@given(train_fields)
@FUZZ
def test_train_config_accepts_or_names_the_field(data):
    from agents.train_config import TrainConfig

    names = {f.name for f in dataclasses.fields(TrainConfig)} | set(FIELD_NAMES) | {"TrainConfig"}
    try:
        TrainConfig.from_dict(data)
    except ConfigError as exc:
        assert any(n in str(exc) for n in names), exc
