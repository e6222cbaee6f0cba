"""The decentralized adaptive controller (``baselines.adaptive``): locality, the control and
adaptation laws, and closed-loop transport on the paper's scenario (sec. VI)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

import transport_env
from baselines.adaptive import AdaptiveController
from baselines.dynamics import RobotParams, motor_torques, regressor
from baselines.gains import DEFAULT_GAINS, PAPER_GAINS, Gains
from transport_env import OBS_FIELDS, OBS_INDEX, Policy, TransportConfig
from transport_env.benchmark.evaluation import run_episode
from transport_env.benchmark.metrics import SPEED_TOLERANCE, direction_error_deg, settling_time
from transport_env.benchmark.registry import load_policy
from transport_env.benchmark.scenarios import get_scenario

PAPER = dict(n_robots=8, payload_mass=1.0, payload_inertia=0.33, target_speed=0.2,
             target_heading_deg=30.0, layout="random")
SEED = 0
"""The seed ``transport demo`` uses (5 pullers, 3 pushers). Of seeds 0-9, 9 converge; the
other drives an arm to its joint limit (README, robustness suite)."""


def _obs(theta=0.3, yaw_rate=0.1, speed=0.05, phi=0.2, phi_rate=-0.3, v=0.2):
    o = np.zeros(len(OBS_FIELDS), dtype=np.float32)
    o[OBS_INDEX["cos_heading"]] = math.cos(theta)
    o[OBS_INDEX["sin_heading"]] = math.sin(theta)
    o[OBS_INDEX["yaw_rate"]] = yaw_rate
    o[OBS_INDEX["forward_speed"]] = speed
    o[OBS_INDEX["arm_angle"]] = phi
    o[OBS_INDEX["arm_rate"]] = phi_rate
    o[OBS_INDEX["target_speed"]] = v
    return o


def _random_obs(rng):
    return _obs(theta=rng.uniform(-math.pi, math.pi), yaw_rate=rng.normal(0, 0.5),
                speed=rng.normal(0, 0.1), phi=rng.uniform(-1.2, 1.2), phi_rate=rng.normal(0, 0.5))


def _stub_env(config: TransportConfig):
    """Only what ``for_env`` may read: ``config.robot`` and ``config.control_dt``."""
    return SimpleNamespace(config=SimpleNamespace(robot=config.robot, control_dt=config.control_dt))


# ---------------------------------------------------------------------- unit checks
def test_implements_policy_and_builds_from_config_only():
    config = TransportConfig(**PAPER)
    ctrl = AdaptiveController.for_env(_stub_env(config))
    assert isinstance(ctrl, Policy)
    ctrl.reset(seed=0)
    actions = ctrl.act({"robot_0": _obs(), "robot_1": _obs(theta=2.5)})
    assert set(actions) == {"robot_0", "robot_1"}
    for a in actions.values():
        assert a.shape == (3,) and a.dtype == np.float32
        assert np.all(np.abs(a) <= 1.0)
    assert ctrl.role("robot_0") == "pusher" and ctrl.role("robot_1") == "puller"


def test_drives_the_env_from_observations_only():
    env = transport_env.parallel_env(**PAPER, duration_s=0.5)
    ctrl = AdaptiveController.for_env(env)
    obs, _ = env.reset(seed=SEED)
    ctrl.reset(seed=SEED)
    while env.agents:
        obs, _, term, trunc, _ = env.step(ctrl.act(obs))
    assert not any(term.values())


def test_each_robot_uses_only_its_own_observation():
    """Agent 0's actions do not change when the other agents' observations are altered,
    permuted or left out: the controller is decentralized."""
    config = TransportConfig(**PAPER)
    rng = np.random.default_rng(0)
    mine = [_random_obs(rng) for _ in range(30)]
    runs = []
    for variant in range(4):
        ctrl = AdaptiveController.for_env(_stub_env(config))
        ctrl.reset()
        other_rng = np.random.default_rng(100 + variant)
        out = []
        for k, o in enumerate(mine):
            others = {f"robot_{j}": _random_obs(other_rng) for j in range(1, 8)}
            if variant == 0:
                batch = {"robot_0": o, **others}
            elif variant == 1:
                batch = {**dict(reversed(list(others.items()))), "robot_0": o}
            elif variant == 2:
                batch = {"robot_0": o}
            else:
                batch = {"robot_0": o, **{a: -v for a, v in others.items()}} if k % 2 else {"robot_0": o}
            out.append(ctrl.act(batch)["robot_0"])
        runs.append((np.array(out), ctrl.estimate("robot_0")))
    for actions, theta in runs[1:]:
        np.testing.assert_array_equal(actions, runs[0][0])
        np.testing.assert_array_equal(theta, runs[0][1])


@pytest.mark.parametrize("gains", ["default", "paper"])
def test_a_robots_action_is_the_same_to_the_bit_in_any_batch(gains):
    """``act_rows`` on M robots at once gives each row exactly what that robot alone gets,
    for every M up to 40 (P = 7 and P = 3): no operation rounds a row by the batch it
    sits in (BLAS's (M, k) @ (k, k) products do)."""
    config = TransportConfig(**PAPER)
    rng = np.random.default_rng(3)
    for m in range(1, 41):
        steps = [np.stack([_random_obs(rng) for _ in range(m)]) for _ in range(3)]
        batch = AdaptiveController.for_env(_stub_env(config), gains)
        alone = [AdaptiveController.for_env(_stub_env(config), gains) for _ in range(m)]
        for obs in steps:
            together = batch.act_rows(obs)
            for i, ctrl in enumerate(alone):
                assert ctrl.act_rows(obs[i:i + 1]).tobytes() == together[i].tobytes(), (m, i)
        for i, ctrl in enumerate(alone):
            assert ctrl._estimate[0].tobytes() == batch._estimate[i].tobytes(), (m, i)


@pytest.mark.parametrize("seed", range(4))
def test_shortcuts_give_what_the_general_paths_give(seed, monkeypatch):
    """A team on one clock whose headings agree with its estimates takes ``act_rows``'
    shortcuts (the speed ramp in floats, past it no ramp terms; the replan detector's
    common case), also when a robot's heading jitters across +-pi. The same robots beside
    a robot that joins later and whose heading jumps every step take the general paths
    (array clocks; the outlier bookkeeping). Their actions, estimates and heading filters
    are equal, in the ramp and past it."""
    import baselines.adaptive as adaptive

    outliers = {"alone": 0, "beside": 0}
    general = adaptive.AdaptiveController._outliers
    who = ["alone"]
    monkeypatch.setattr(adaptive.AdaptiveController, "_outliers",
                        lambda self, *args: (outliers.__setitem__(who[0], outliers[who[0]] + 1),
                                             general(self, *args))[1])
    config = TransportConfig(**PAPER)
    rng = np.random.default_rng(seed)
    headings = rng.uniform(-math.pi, math.pi, 4)
    headings[0] = math.pi - 0.005  # a puller's heading, whose jitter crosses +-pi
    jitter = math.radians(0.5)  # well within the 10 deg threshold: the filter moves, no outlier
    alone = AdaptiveController(config.robot, config.control_dt, ramp_s=0.2)
    beside = AdaptiveController(config.robot, config.control_dt, ramp_s=0.2)
    for step in range(40):  # the ramp is 20 steps
        team = {f"robot_{i}": _obs(theta=headings[i] + rng.normal(0, jitter), yaw_rate=0.0,
                                   speed=rng.normal(0, 0.1), phi=rng.uniform(-1.2, 1.2),
                                   phi_rate=rng.normal(0, 0.5))
                for i in range(4)}
        who[0] = "alone"
        mine = alone.act(team)
        who[0] = "beside"
        jumper = {"robot_9": _random_obs(rng)} if step >= 5 else {}
        theirs = beside.act({**team, **jumper})
        for a in team:
            np.testing.assert_array_equal(mine[a], theirs[a])
            np.testing.assert_array_equal(alone.estimate(a), beside.estimate(a))
        # The team is rows 0-3 of both (the jumper joins later).
        assert alone._heading_est.tobytes() == beside._heading_est[:4].tobytes()
        assert np.array_equal(alone._jump_steps, beside._jump_steps[:4])
    # The general detector ran beside the jumper only: on its 34 steps less the few where
    # its random heading fell within the threshold (about 1 in 18).
    assert outliers["alone"] == 0 and outliers["beside"] >= 28, outliers


def test_control_law_matches_eq_27_with_transpose_torque_map():
    """tau = -K s + Y Theta_hat, tau* = T^T tau, normalised and clipped (no ramp, step 0)."""
    spec = TransportConfig().robot
    gains = Gains(K=(3.0, 0.3, 0.02), adaptation_rate=0.0, initial_factor=1.3)
    ctrl = AdaptiveController(spec, 0.01, gains=gains, ramp_s=0.0, friction="measured")
    theta, yaw_rate, speed, phi, phi_rate, v = 0.4, 0.2, 0.05, -0.3, 0.1, 0.2
    u = ctrl.act({"a": _obs(theta, yaw_rate, speed, phi, phi_rate, v)})["a"]
    l = spec.arm_length
    A = math.cos(theta + phi) / math.cos(phi)
    B = math.sin(theta) / math.cos(phi)
    q_dot = np.array([speed, yaw_rate, phi_rate])
    q_dot_r = np.array([v * A, -v * B / l, 0.0])
    A_dot = (-math.sin(theta + phi) * (yaw_rate + phi_rate) * math.cos(phi)
             + math.cos(theta + phi) * math.sin(phi) * phi_rate) / math.cos(phi) ** 2
    B_dot = (math.cos(theta) * yaw_rate * math.cos(phi)
             + math.sin(theta) * math.sin(phi) * phi_rate) / math.cos(phi) ** 2
    q_ddot_r = np.array([v * A_dot, -v * B_dot / l, 0.0])
    estimate = 1.3 * RobotParams.from_spec(spec).vector
    tau = -np.array(gains.K) * (q_dot - q_dot_r) + regressor(phi, q_dot, q_dot_r, q_ddot_r) @ estimate
    tau_star = motor_torques(tau, spec.wheel_radius, spec.half_track)
    limits = np.array([spec.wheel_torque_limit, spec.wheel_torque_limit, spec.arm_torque_limit])
    np.testing.assert_allclose(u, np.clip(tau_star / limits, -1, 1), rtol=2e-5, atol=1e-6)


def test_paper_parameterisation_gives_the_full_law_at_the_matching_estimate():
    """P = 3 with Theta_hat = nominal acts as P = 7 with the full nominal vector: the known
    part (y0) enters the torques."""
    spec = TransportConfig().robot
    rng = np.random.default_rng(7)
    obs = {f"r{k}": _random_obs(rng) for k in range(6)}
    paper = AdaptiveController(spec, 0.01, gains=PAPER_GAINS.replace(initial_factor=1.0), ramp_s=0.0)
    full = AdaptiveController(spec, 0.01, gains=DEFAULT_GAINS.replace(K=PAPER_GAINS.K, initial_factor=1.0),
                              ramp_s=0.0)
    mine, theirs = paper.act(obs), full.act(obs)
    for a in obs:
        np.testing.assert_allclose(paper.last[a]["tau"], full.last[a]["tau"], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(mine[a], theirs[a], rtol=1e-6, atol=1e-7)


def test_adaptation_law_and_switches():
    spec = TransportConfig().robot
    rng = np.random.default_rng(1)
    obs = [_random_obs(rng) for _ in range(20)]
    common = dict(bounds=None, freeze_margin_deg=None, freeze_on_saturation=False)
    on = AdaptiveController(spec, 0.01, gains=DEFAULT_GAINS, **common)
    off = AdaptiveController(spec, 0.01, gains=DEFAULT_GAINS.replace(adaptation_rate=0.0), **common)
    frozen = AdaptiveController(spec, 0.01, gains=DEFAULT_GAINS, adapt=False, **common)
    estimate0 = on.initial_estimate.copy()
    np.testing.assert_allclose(estimate0, DEFAULT_GAINS.initial_factor * RobotParams.from_spec(spec).vector)
    # One step of eq. (28) by hand.
    on.act({"a": obs[0]})
    last = on.last["a"]
    phi = float(obs[0][OBS_INDEX["arm_angle"]])
    q_dot = np.array([obs[0][OBS_INDEX[k]] for k in ("forward_speed", "yaw_rate", "arm_rate")], dtype=float)
    Y = regressor(phi, q_dot, last["q_dot_r"], last["q_ddot_r"])
    np.testing.assert_allclose(on.estimate("a"), estimate0 - 0.01 * on.adaptation_gain * (Y.T @ last["s"]),
                               rtol=1e-9)
    for o in obs[1:]:
        on.act({"a": o})
        off.act({"a": o})
        frozen.act({"a": o})
    assert not np.allclose(on.estimate("a"), estimate0)
    np.testing.assert_array_equal(off.estimate("a"), estimate0)
    np.testing.assert_array_equal(frozen.estimate("a"), estimate0)
    # Relative gains are scaled by each parameter's nominal magnitude squared.
    nominal = RobotParams.from_spec(spec).vector
    np.testing.assert_allclose(on.adaptation_gain, DEFAULT_GAINS.adaptation_rate * nominal**2)
    on.reset()
    on.act({"a": obs[0]})
    assert on.estimate("a").shape == estimate0.shape  # fresh estimate after reset


def test_calibrated_controller_adapts_then_holds_its_estimate():
    spec = TransportConfig().robot
    rng = np.random.default_rng(2)
    obs = [_random_obs(rng) for _ in range(20)]
    common = dict(bounds=None, freeze_margin_deg=None, freeze_on_saturation=False)
    calibrated = AdaptiveController(spec, 0.01, adapt_until_s=0.1, **common)
    adaptive = AdaptiveController(spec, 0.01, **common)
    for k, o in enumerate(obs):
        calibrated.act({"a": o})
        adaptive.act({"a": o})
        if k == 9:  # ten steps of 10 ms: the calibration is over
            held = calibrated.estimate("a")
            np.testing.assert_array_equal(held, adaptive.estimate("a"))
    np.testing.assert_array_equal(calibrated.estimate("a"), held)
    assert not np.allclose(adaptive.estimate("a"), held)
    calibrated.reset()
    calibrated.act({"a": obs[0]})
    assert not np.array_equal(calibrated.estimate("a"), calibrated.initial_estimate)  # adapts again
    with pytest.raises(ValueError, match="adapt_until_s"):
        AdaptiveController(spec, 0.01, adapt_until_s=-1.0)


def test_roles_and_backward_modes():
    spec = TransportConfig().robot
    facing_away, facing = _obs(theta=2.6), _obs(theta=-0.4)
    stabilised = AdaptiveController(spec, 0.01)
    stabilised.act({"p": facing_away, "q": facing})
    assert stabilised.role("p") == "puller" and stabilised.role("q") == "pusher"
    # With replanning off the role is fixed by the first observation only.
    fixed = AdaptiveController(spec, 0.01, replan="off")
    fixed.act({"p": facing_away, "q": facing})
    fixed.act({"p": facing, "q": facing_away})
    assert fixed.role("p") == "puller" and fixed.role("q") == "pusher"
    literal = AdaptiveController(spec, 0.01, backward="literal")
    literal.act({"p": facing_away})
    assert literal.role("p") == "pusher"
    # Puller heading reference stabilises theta = pi; the xi reference is unchanged.
    th = 2.6
    stabilised.reset()
    stabilised.act({"p": _obs(theta=th, phi=0.3)})
    q_dot_r = stabilised.last["p"]["q_dot_r"]
    assert q_dot_r[0] == pytest.approx(0.0, abs=1e-12)  # speed ramp: v(0) = 0
    assert q_dot_r[1] != 0.0  # a puller turns at once
    no_ramp = {"ramp_s": 0.0}
    for mode, sign in (("stabilised", -1.0), ("literal", 1.0)):
        ctrl = AdaptiveController(spec, 0.01, backward=mode, **no_ramp)
        ctrl.act({"p": _obs(theta=th, phi=0.3, v=0.2)})
        q_dot_r = ctrl.last["p"]["q_dot_r"]
        c = 0.2 / (spec.arm_length * math.cos(0.3))
        assert q_dot_r[0] == pytest.approx(0.2 * math.cos(th + 0.3) / math.cos(0.3), rel=1e-5)
        assert q_dot_r[1] == pytest.approx(-sign * c * math.sin(th), rel=1e-5)


def test_replans_roles_when_the_target_moves_and_only_then():
    spec = TransportConfig().robot
    dt = 0.01
    ctrl = AdaptiveController(spec, dt)  # default replan="restart"
    for _ in range(50):
        ctrl.act({"p": _obs(theta=2.6, yaw_rate=0.0), "q": _obs(theta=-0.4, yaw_rate=0.0)})
    assert ctrl.role("p") == "puller" and ctrl.role("q") == "pusher"
    # The robot's own fast turn (what its yaw rate explains) is no target change: at
    # 5 rad/s theta moves 0.05 rad per step, and q turns until it faces away.
    for k in range(1, 50):
        ctrl.act({"p": _obs(theta=2.6, yaw_rate=0.0), "q": _obs(theta=-0.4 - 0.05 * k, yaw_rate=-5.0)})
    assert ctrl.role("q") == "pusher"
    # Nor is a single-sample spike far beyond the threshold.
    ctrl.act({"p": _obs(theta=2.6 - 1.0, yaw_rate=0.0), "q": _obs(theta=-2.85, yaw_rate=0.0)})
    ctrl.act({"p": _obs(theta=2.6, yaw_rate=0.0), "q": _obs(theta=-2.85, yaw_rate=0.0)})
    assert ctrl.role("p") == "puller" and ctrl._steps[ctrl._rows["p"]] > 100
    # Give p an estimate far from its initial one, to see that a replan keeps it.
    ctrl._estimate[ctrl._rows["p"]] = 3.0 * ctrl.initial_estimate
    # A target turned by 180 deg, seen for 3 steps: both now face it, so both push, and
    # their clocks (the ramp) restart.
    turned = {"p": _obs(theta=2.6 - math.pi, yaw_rate=0.0), "q": _obs(theta=-2.85 + math.pi, yaw_rate=0.0)}
    for _ in range(3):
        ctrl.act(turned)
    assert ctrl.role("p") == "pusher" and ctrl.role("q") == "pusher"
    assert ctrl._steps[ctrl._rows["p"]] == ctrl._steps[ctrl._rows["q"]] == 1
    assert ctrl.last["p"]["q_dot_r"][0] == pytest.approx(0.0, abs=1e-12)
    assert np.allclose(ctrl.estimate("p"), 3.0 * ctrl.initial_estimate, rtol=0.02)
    # A new target speed is a new leg at once.
    for _ in range(5):
        ctrl.act({"p": _obs(theta=2.6 - math.pi, yaw_rate=0.0), "q": _obs(theta=-2.85 + math.pi)})
    ctrl.act({"p": _obs(theta=2.6 - math.pi, yaw_rate=0.0, v=0.15), "q": _obs(theta=-2.85 + math.pi)})
    assert ctrl._steps[ctrl._rows["p"]] == 1 and ctrl._steps[ctrl._rows["q"]] == 7
    roles_only = AdaptiveController(spec, dt, replan="roles")
    roles_only.act({"p": _obs(theta=0.3, yaw_rate=0.0)})
    for _ in range(3):
        roles_only.act({"p": _obs(theta=0.3 - math.pi, yaw_rate=0.0)})
    # the clock runs on
    assert roles_only.role("p") == "puller" and roles_only._steps[roles_only._rows["p"]] == 4
    with pytest.raises(ValueError, match="replan"):
        AdaptiveController(spec, dt, replan="always")


@pytest.mark.parametrize("noise_scale", [1.0, 3.0])
def test_replanning_ignores_heading_noise(noise_scale):
    """A minute of the env's own sensor noise (``observation.OBS_NOISE_STD``, here at up
    to 3x the ``noisy`` scenario's) on a robot that turns and moves, with a constant
    target: the detector never fires."""
    from transport_env.observation import OBS_NOISE_STD

    rng = np.random.default_rng(0)
    ctrl = AdaptiveController(TransportConfig().robot, 0.01)
    theta = 2.6
    for k in range(6000):
        yaw_rate = 0.8 * math.sin(0.01 * k)
        theta += yaw_rate * 0.01
        noisy = theta + noise_scale * OBS_NOISE_STD["heading"] * rng.standard_normal()
        ctrl.act({"p": _obs(theta=noisy, yaw_rate=yaw_rate + noise_scale * OBS_NOISE_STD["yaw_rate"]
                            * rng.standard_normal())})
    assert ctrl._steps[ctrl._rows["p"]] == 6000 and ctrl.role("p") == "puller"


def test_gain_presets():
    assert PAPER_GAINS.K == (0.002, 0.006, 0.01)
    assert PAPER_GAINS.adaptation_gain == (0.3, 0.5, 0.2)
    assert PAPER_GAINS.parameterisation == "paper"
    ctrl = AdaptiveController(TransportConfig().robot, 0.01, gains=PAPER_GAINS)
    assert ctrl.parameter_names == ("m_core", "I_core", "m_arm")
    np.testing.assert_allclose(ctrl.adaptation_gain, [0.3, 0.5, 0.2])
    with pytest.raises(ValueError):
        Gains(K=(1.0, 1.0, 1.0))
    with pytest.raises(ValueError):
        Gains(K=(1.0, -1.0, 1.0), adaptation_rate=1.0)
    with pytest.raises(ValueError):
        AdaptiveController(TransportConfig().robot, 0.01, backward="sideways")
    # Preset names (the CLI's ``adaptive:NAME``).
    env = _stub_env(TransportConfig())
    assert AdaptiveController.for_env(env, "paper").gains == PAPER_GAINS
    fixed = AdaptiveController.for_env(env, "fixed")
    assert np.all(fixed.adaptation_gain == 0)
    np.testing.assert_allclose(fixed.initial_estimate, fixed.param.nominal())
    with pytest.raises(ValueError):
        AdaptiveController.for_env(env, "fast")


# ---------------------------------------------------------------------- closed loop
def run_scenario(make_ctrl, seed: int, duration: float, window: float = 10.0, **fields) -> dict:
    """Run the controller ``make_ctrl(env)`` on the paper scenario through the evaluation
    harness and measure it more strictly than the harness's own metrics.

    Convergence time: the first time after which the payload speed stays within 2 % of
    the target and its direction within 1 deg of it. Steady-state figures are over the
    last ``window`` seconds. Only the actions come from the controller; every
    measurement is the harness's record of the simulation.
    """
    config = TransportConfig(**{**PAPER, **fields}, duration_s=duration)
    built = []

    def factory(env):
        built.append(make_ctrl(env))
        return built[0]

    traj = run_episode(factory, config, seed).trajectory
    ctrl = built[0]
    v_des, gamma = config.target_speed, config.target_heading
    t, vel = traj.time, traj.payload_velocity
    speed = np.linalg.norm(vel, axis=1)
    speed_err = np.abs(speed - v_des) / v_des
    dir_err = np.abs(direction_error_deg(vel, gamma))
    bad = np.flatnonzero((speed_err >= 0.02) | (dir_err >= 1.0))
    t_conv = 0.0 if bad.size == 0 else (t[bad[-1] + 1] if bad[-1] + 1 < len(t) else math.inf)
    last = t > t[-1] - window
    headings, speeds, arms = traj.robot_headings, traj.forward_speeds, traj.arm_angles
    roles = np.array([ctrl.role(f"robot_{i}") for i in range(config.n_robots)])
    out = dict(reason=traj.termination_reason, t_conv=t_conv, speed_err=float(speed_err[last].max()),
               mean_speed=float(speed[last].mean()), dir_err=float(dir_err[last].max()),
               yaw_rate_rms=float(np.sqrt(np.mean(traj.payload_yaw_rate[last] ** 2))),
               max_arm_deg=float(np.degrees(np.abs(arms).max())),
               max_arm_deg_steady=float(np.degrees(np.abs(arms[last]).max())),
               n_pullers=int((roles == "puller").sum()))
    for role, target in (("pusher", gamma), ("puller", gamma - math.pi)):
        sel = roles == role
        if sel.any():
            dev = np.degrees(np.angle(np.exp(1j * (headings[last][:, sel] - target))))
            out[f"{role}_heading_deg"] = float(np.degrees(np.angle(np.exp(1j * headings[-1][sel]))).mean())
            out[f"{role}_heading_dev_deg"] = float(np.abs(dev).max())
            out[f"{role}_speed"] = float(speeds[last][:, sel].mean())
            out[f"{role}_speed_dev"] = float(np.abs(speeds[last][:, sel]
                                                    - (v_des if role == "pusher" else -v_des)).max())
    return out


def _report(name, m):
    keys = ("t_conv", "speed_err", "dir_err", "yaw_rate_rms", "max_arm_deg", "max_arm_deg_steady",
            "n_pullers", "pusher_heading_deg", "pusher_heading_dev_deg", "pusher_speed",
            "puller_heading_deg", "puller_heading_dev_deg", "puller_speed")
    print(f"\n{name}: " + ", ".join(f"{k}={m[k]:.4g}" if isinstance(m.get(k), float) else f"{k}={m.get(k)}"
                                  for k in keys))


def _assert_converged(m, v_des=0.2):
    assert m["reason"] is None
    assert m["t_conv"] < math.inf
    assert m["speed_err"] < 0.02
    assert m["dir_err"] < 1.0
    assert m["max_arm_deg"] <= 81.0 + 1.0  # joint limit (MuJoCo limits are soft: ~0.5 deg)
    assert m["n_pullers"] >= 1
    assert m["pusher_heading_dev_deg"] < 2.0
    assert m["puller_heading_dev_deg"] < 2.0
    assert m["pusher_speed_dev"] < 0.02 * v_des
    assert m["puller_speed_dev"] < 0.02 * v_des


def test_paper_scenario_converges():
    m = run_scenario(AdaptiveController.for_env, SEED, duration=30.0)
    _report("default gains, 30 s", m)
    _assert_converged(m)


def test_adaptation_removes_steady_state_error():
    """Theta_hat(0) = 1.5 x nominal. Adaptation on vs off (Gamma = 0), and off with the
    exact nominal parameters."""
    adaptive = run_scenario(AdaptiveController.for_env, SEED, duration=30.0)
    fixed_wrong = run_scenario(lambda env: AdaptiveController.for_env(env, "no-adapt"), SEED, duration=30.0)
    fixed_exact = run_scenario(lambda env: AdaptiveController.for_env(env, "fixed"), SEED, duration=30.0)
    for name, m in (("adaptive (1.5x)", adaptive), ("Gamma=0 (1.5x)", fixed_wrong),
                    ("Gamma=0 (exact)", fixed_exact)):
        print(f"\n{name}: steady speed error {m['speed_err']:.4%}, mean speed {m['mean_speed']:.4f}, "
              f"direction error {m['dir_err']:.3f} deg, t_conv {m['t_conv']}")
    assert adaptive["speed_err"] < 0.02
    assert fixed_wrong["speed_err"] > 5 * adaptive["speed_err"]
    # v1: with the stiff contacts the exact nominal model leaves almost nothing to remove
    # (v0: it sat above the adaptive law); both hold the speed within 0.1 %.
    assert fixed_exact["speed_err"] < 0.001 and adaptive["speed_err"] < 0.001


MASS_CHANGE_WINDOW_S = 20.0
"""Issue 4: the speed error must be back under 5% within 20 s of the doubling."""


def test_adaptation_absorbs_the_mass_change_and_a_calibrated_fixed_law_does_not():
    """``mass-change``: rolling drag grows with the carried weight. The adaptive law
    re-absorbs it; the same law frozen after 20 s of calibration keeps the new error."""
    scenario = get_scenario("mass-change")
    change = scenario.config(0).mass_change.time_s
    config = scenario.config(0).replace(duration_s=change + MASS_CHANGE_WINDOW_S)
    errors = {}
    for spec in ("adaptive", "calibrated"):
        traj = run_episode(load_policy(spec), config, seed=0).trajectory
        after = traj.time >= change
        speed = np.linalg.norm(traj.payload_velocity[after], axis=1)
        errors[spec] = np.abs(speed / traj.target_speeds[after] - 1.0)
        settle = settling_time(traj, change, math.inf)
        print(f"\n{spec}: largest speed error after the change {errors[spec].max():.2%}, "
              f"last 5 s {errors[spec][-500:].mean():.2%}, settling (5%, 3 deg) {settle} s")
    assert errors["adaptive"].max() < SPEED_TOLERANCE
    assert errors["adaptive"][-500:].max() < 0.001  # the drag is absorbed, not merely bounded
    assert errors["calibrated"][-500:].min() > SPEED_TOLERANCE


@pytest.mark.slow
def test_paper_scenario_150_s():
    m = run_scenario(AdaptiveController.for_env, SEED, duration=150.0, window=50.0)
    _report("default gains, 150 s", m)
    _assert_converged(m)


@pytest.mark.slow
def test_paper_gains_preset_on_this_robot():
    """The paper's K and Gamma (P = 3) on this robot: reported, not required to converge."""
    m = run_scenario(lambda env: AdaptiveController.for_env(env, gains=PAPER_GAINS), SEED, duration=30.0)
    _report("PAPER_GAINS, 30 s", m)
    assert m["reason"] is None


@pytest.mark.slow
def test_literal_backward_mode_swings_robots_round():
    """DESIGN trap 4: with the literal footnote every robot ends up facing the target."""
    m = run_scenario(lambda env: AdaptiveController.for_env(env, backward="literal"), SEED, duration=30.0)
    _report("backward='literal', 30 s", m)
    assert m["n_pullers"] == 0
    assert m["pusher_heading_dev_deg"] < 2.0


@pytest.mark.slow
def test_seed_suite():
    """Success rate over 20 random layouts; failures are arms stuck at a joint limit."""
    ok = []
    for seed in range(20):
        m = run_scenario(AdaptiveController.for_env, seed, duration=30.0)
        good = (m["t_conv"] < 25.0 and max(m.get("pusher_heading_dev_deg", 0.0),
                                            m.get("puller_heading_dev_deg", 0.0)) < 2.0)
        ok.append(good)
        print(f"seed {seed}: {'ok  ' if good else 'FAIL'} t_conv={m['t_conv']:.2f} "
              f"speed_err={m['speed_err']:.4f} max_arm={m['max_arm_deg']:.1f}")
    print(f"success {sum(ok)}/{len(ok)}")
    assert sum(ok) >= 14


@pytest.mark.parametrize(("kwargs", "field"), [
    ({"initial_estimate": [math.nan] * 7}, "initial_estimate must be finite"),
    ({"freeze_margin_deg": -200.0}, "freeze_margin_deg"),
    ({"freeze_margin_deg": math.nan}, "freeze_margin_deg"),
    ({"arm_budget_ratio": math.nan}, "arm_budget_ratio"), ({"arm_budget_ratio": 0.0}, "arm_budget_ratio"),
    ({"arm_budget_margin_deg": math.inf}, "arm_budget_margin_deg"),
    # Past the arm's 81 deg limit a margin puts its limit below 0: the rule would always hold.
    ({"freeze_margin_deg": 85.0}, r"freeze_margin_deg .* must be in \[0.0, 81"),
    ({"arm_budget_margin_deg": 85.0}, r"arm_budget_margin_deg must be in \[0.0, 81"),
])
def test_settings_that_would_switch_a_rule_off_or_give_nan_are_refused_by_name(kwargs, field):
    from transport_env.errors import ConfigError

    with pytest.raises(ConfigError, match=field):
        AdaptiveController(TransportConfig().robot, 0.01, **kwargs)
