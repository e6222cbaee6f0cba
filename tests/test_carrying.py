"""The robots really carry the payload: it hangs on their arm tips, level, off the floor,
and they do not tip (issue 12, "Done means" 1 and 3)."""

import math

import mujoco
import numpy as np
import pytest

import transport_env
from baselines.adaptive import AdaptiveController
from transport_env.benchmark.evaluation import run_episode
from transport_env.benchmark.scenarios import get_scenario
from transport_env.robot import RobotSpec

CAPACITY = RobotSpec().payload_capacity

SINK_M, TILT_DEG, DRIFT_M = 0.005, 1.0, 0.01
"""Issue 12's bounds for a payload held at rest: sink, tilt, horizontal drift."""


def _max_tilt_deg(env):
    return math.degrees(math.acos(min(1.0, float(env.physics.uprightness().min()))))


def _hold(env, seed, policy=None):
    """Run one episode (zero action, or ``policy``); the payload's worst sink, tilt and
    floor contact, and its drift (start to end), measured at every control step."""
    obs, _ = env.reset(seed=seed)
    if policy is not None:
        policy.reset(seed)
    phys = env.physics
    start = phys.payload_com()
    zero = {a: np.zeros(3) for a in env.agents}
    sink = tilt = 0.0
    grounded = 0
    reason = None
    while env.agents:
        obs, _, term, _, info = env.step(zero if policy is None else policy.act(obs))
        com = phys.payload_com()
        sink = max(sink, start[2] - com[2])
        tilt = max(tilt, math.degrees(phys.payload_tilt()))
        grounded += phys.payload_floor_contact()
        reason = env.termination_reason
    end = phys.payload_com()
    return dict(sink=sink, tilt=tilt, grounded=grounded, reason=reason,
                drift=float(np.linalg.norm(end[:2] - start[:2])), time=float(env.data.time))


# Issue 12, Done 1: zero action for 60 s, 0.8 kg, random layouts, N = 2, 3, 4, 8, seeds
# 0-5. N = 2 is the hard case (the whole moment of the weight about the chord goes
# through the hinges) and cheap, so all its seeds run by default; the rest are slow.
FAST = [(2, s) for s in range(6)] + [(3, 0), (4, 0), (8, 0)]
SLOW = [(n, s) for n in (3, 4, 8) for s in range(6) if (n, s) not in FAST]


def _check_zero_action(n, seed):
    env = transport_env.parallel_env(n_robots=n, payload_mass=0.8, layout="random", duration_s=60.0)
    m = _hold(env, seed)
    assert m["reason"] is None and math.isclose(m["time"], 60.0, abs_tol=1e-6), m
    assert m["grounded"] == 0, m
    assert m["sink"] < SINK_M, m
    assert m["tilt"] < TILT_DEG, m
    assert m["drift"] < DRIFT_M, m


@pytest.mark.parametrize("n, seed", FAST)
def test_zero_action_holds_the_payload_level_for_60_s(n, seed):
    _check_zero_action(n, seed)


@pytest.mark.slow
@pytest.mark.parametrize("n, seed", SLOW)
def test_zero_action_holds_the_payload_level_for_60_s_full_grid(n, seed):
    _check_zero_action(n, seed)


ROBUST_N2_SEEDS = [s for s in range(50) if get_scenario("robust").config(s).n_robots == 2]


@pytest.mark.parametrize("seed", ROBUST_N2_SEEDS)
def test_two_robots_carry_the_payload_under_the_adaptive_controller(seed):
    """The ``robust`` episodes with N = 2 (v0: seed 3 on the floor 100% of its steps,
    seed 24 4%): under ``adaptive`` the payload stays level and off the floor, and once
    converged it travels along a line parallel to the target: its cross-track offset
    moves less than 1 cm from the convergence time to the end. (The total offset from
    the start line, ``lateral_drift_m``, includes the start-up transient: 2.7 cm on seed 3.)"""
    assert ROBUST_N2_SEEDS == [3, 24]
    config = get_scenario("robust").config(seed)
    env = transport_env.parallel_env(config)
    m = _hold(env, seed, AdaptiveController.for_env(env))
    assert m["reason"] is None, m
    assert m["grounded"] == 0, m
    assert m["sink"] < SINK_M, m
    assert m["tilt"] < TILT_DEG, m
    result = run_episode(AdaptiveController.for_env, config, seed)
    metrics, traj = result.metrics, result.trajectory
    assert metrics.payload_grounded_fraction == 0.0
    assert metrics.converged, metrics
    gamma = config.target_heading
    offset = traj.payload_position[:, :2] - traj.payload_position[0, :2]
    cross = math.cos(gamma) * offset[:, 1] - math.sin(gamma) * offset[:, 0]
    settled = traj.time >= metrics.convergence_time_s
    drift = float(np.abs(cross[settled] - cross[settled][0]).max())
    print(f"seed {seed}: sink {m['sink'] * 1e3:.2f} mm, tilt {m['tilt']:.3f} deg, drift after "
          f"convergence {drift * 1e3:.2f} mm, lateral_drift_m {metrics.lateral_drift_m:.4f}")
    assert drift < DRIFT_M, drift


class _LetGoOnOneSide:
    """Zero action; at its first step it releases every grasp except the one furthest on
    the payload's -x side (``data.eq_active``), as gripper failures would. (Releasing
    only the +x half is not enough: the three robots left hold the payload as a lever,
    the middle one pulling down, the payload tilted 0.014 deg.)"""

    def __init__(self, env):
        self.env = env

    def reset(self, seed=None):
        self.released = False

    def act(self, observations):
        phys = self.env.physics
        if not self.released:
            keep = int(np.argmin(self.env.layout.grasp_points[:, 0]))
            side = np.array([i for i in range(phys.n) if i != keep])
            self.env.data.eq_active[phys.grasp_eq[side].ravel()] = 0
            self.released = True
        return {a: np.zeros(3) for a in observations}


@pytest.mark.parametrize("end", [True, False])
def test_a_payload_on_the_floor_is_detected_and_ends_the_episode(end):
    """Issue 12, Done 3: grasps released on all but one robot put the payload on the floor."""
    config = transport_env.TransportConfig(n_robots=6, layout="even", payload_mass=0.8,
                                           duration_s=3.0, end_on_payload_grounded=end)
    result = run_episode(_LetGoOnOneSide, config, seed=0)
    m = result.metrics
    assert m.payload_grounded_fraction > 0.0
    steps = round(config.duration_s / config.control_dt)
    if end:
        assert m.failure == "payload_grounded"
        assert len(result.trajectory.time) < steps  # it ended early
    else:
        assert m.failure != "payload_grounded"
        assert len(result.trajectory.time) == steps
        assert m.payload_grounded_fraction > 0.5  # it rests there once down


def test_the_full_grasp_holds_level_payloads_off_the_floor_and_reports_none():
    config = transport_env.TransportConfig(n_robots=6, layout="even", payload_mass=0.8, duration_s=3.0)
    m = run_episode(lambda env: _Zero(), config, seed=0).metrics
    assert m.payload_grounded_fraction == 0.0 and m.failure != "payload_grounded"


class _Zero:
    def reset(self, seed=None):
        pass

    def act(self, observations):
        return {a: np.zeros(3) for a in observations}


@pytest.mark.parametrize("n, layout", [(2, "even"), (4, "random")])
def test_full_torque_manoeuvres_at_capacity_do_not_tip(n, layout):
    """Bang-bang full torque on every motor, switching at random, with the payload at
    the documented capacity per robot."""
    env = transport_env.parallel_env(n_robots=n, payload_mass=CAPACITY * n, layout=layout,
                                     duration_s=20.0)
    env.reset(seed=10 + n)
    rng = np.random.default_rng(n)
    worst_tilt = 0.0
    action = {}
    k = 0
    while env.agents:
        if k % 50 == 0:  # a new full-torque command every 0.5 s
            action = {a: rng.choice([-1.0, 1.0], 3) for a in env.agents}
        _, _, term, _, info = env.step(action)
        assert not any(term.values()), env.termination_reason
        worst_tilt = max(worst_tilt, _max_tilt_deg(env))
        k += 1
    assert worst_tilt < 15.0, worst_tilt


def test_grasp_forces_carry_the_payload_weight():
    env = transport_env.parallel_env(n_robots=4, payload_mass=1.2, layout="random")
    env.reset(seed=3)
    for _ in range(100):
        env.step({a: np.zeros(3) for a in env.agents})
    forces = env.global_state().grasp_forces
    assert forces.shape == (4, 3)
    assert math.isclose(forces[:, 2].sum(), 1.2 * 9.81, rel_tol=1e-3)
    assert np.all(forces[:, 2] > 0)


def _grasp_forces_from_efc(physics):
    """Each grasp's force on the payload summed from its connects' ``efc_force`` rows
    (DESIGN.md section 3's definition), independently of ``cfrc_ext``."""
    d, m = physics.data, physics.model
    forces = np.zeros((physics.n, 3))
    rows = np.flatnonzero(d.efc_type[: d.nefc] == int(mujoco.mjtConstraint.mjCNSTR_EQUALITY))
    for row in rows:
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_EQUALITY, int(d.efc_id[row]))
        robot = int(name.split("_")[1])
        forces[robot, (row - rows[0]) % 3] -= d.efc_force[row]
    return forces


def test_grasp_forces_are_the_connects_efc_forces():
    # From the arms' cfrc_ext, which mujoco.batch binds; to the last bit of the efc rows'
    # sum, under full-torque random commands that load the grasps sideways.
    env = transport_env.parallel_env(n_robots=5, payload_mass=0.8, layout="random")
    env.reset(seed=1)
    rng = np.random.default_rng(0)
    for _ in range(60):
        env.step({a: rng.choice([-1.0, 1.0], 3) for a in env.agents})
        expected = _grasp_forces_from_efc(env.physics)
        assert np.abs(expected[:, :2]).max() > 1e-3  # the grasps are loaded sideways
        assert np.array_equal(env.physics.grasp_forces(), expected)


SHAPES = {  # robust episodes with each payload shape (checked below)
    "rectangle": 0, "disk": 1, "polygon": 2,
}


def _released_env(shape):
    config = get_scenario("robust").config(SHAPES[shape])
    assert config.payload_shape == shape
    env = transport_env.parallel_env(config)
    env.reset(seed=SHAPES[shape])
    phys = env.physics
    keep = int(np.argmin(env.layout.grasp_points[:, 0]))
    env.data.eq_active[phys.grasp_eq[[i for i in range(phys.n) if i != keep]].ravel()] = 0
    return env


@pytest.mark.parametrize("shape", sorted(SHAPES))
def test_the_floor_contact_prefilter_says_maybe_whenever_mujoco_finds_contact(shape):
    """Grasps released on all but one robot: at every physics substep of the fall and the
    rest on the floor, MuJoCo's collision finding payload-floor contact implies the
    pre-filter said "maybe"; the filter rules out the held payload."""
    env = _released_env(shape)
    phys, data = env.physics, env.data
    assert not phys.payload_floor_possible_of(data.qpos)  # held level: ruled out cheaply
    contacts = maybes = 0
    for _ in range(150 * env.config.frame_skip):  # 1.5 s
        phys.step(1)
        touching = phys.payload_floor_contact_at(data.qpos)
        maybe = bool(phys.payload_floor_possible_of(data.qpos))
        assert maybe or not touching, data.time
        contacts += touching
        maybes += maybe
    assert contacts > 100, contacts  # the payload did come down
    print(f"{shape}: {contacts} substeps in contact, {maybes} maybe")


@pytest.mark.parametrize("shape", sorted(SHAPES))
def test_the_floor_contact_test_is_mujocos_collision_and_the_prefilter_is_conservative(shape):
    """Random payload poses (any orientation, heights from under the floor to above its
    reach): ``payload_floor_contact_at`` equals the payload-floor contacts of
    ``mj_forward``'s own contact list on the same state, and contact implies "maybe";
    the filter also rules out a useful share of the poses."""
    env = _released_env(shape)
    phys = env.physics
    model, data = env.model, mujoco.MjData(env.model)
    rng = np.random.default_rng(7)
    reach = phys.payload_extent.reach
    a = phys.payload_qpos
    qpos = np.tile(env.data.qpos, (400, 1))
    quat = rng.normal(size=(400, 4))
    quat[:200, 1:3] *= 0.05  # half of them near level, the case of a carried payload
    qpos[:, a + 3 : a + 7] = quat / np.linalg.norm(quat, axis=1, keepdims=True)
    qpos[:, a + 2] = rng.uniform(-0.01, reach + 0.05, 400)
    maybe = phys.payload_floor_possible_of(qpos)
    touching = np.zeros(400, dtype=bool)
    for k in range(400):
        touching[k] = phys.payload_floor_contact_at(qpos[k])
        data.qpos[:] = qpos[k]
        mujoco.mj_forward(model, data)
        g1, g2 = data.contact.geom1, data.contact.geom2
        pair = {phys.payload_geom, phys.floor_geom}
        assert touching[k] == any({int(x), int(y)} == pair for x, y in zip(g1, g2, strict=True)), k
    assert not (touching & ~maybe).any()
    assert touching.sum() > 40 and (~maybe).sum() > 100, (touching.sum(), (~maybe).sum())
