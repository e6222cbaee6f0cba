"""The analytic planar model in ``baselines.dynamics`` against MuJoCo and against itself.

MuJoCo side: one free robot (grasp disabled). ``S`` maps ``q_dot = [xi_dot, theta_dot,
phi_dot]`` to that robot's MuJoCo ``qvel``: free-joint linear velocity (world frame) =
``xi_dot * heading``, free-joint angular velocity (*body* frame) = ``theta_dot * R^T z``,
wheel rates ``(xi_dot +- b theta_dot) / r``, arm rate ``phi_dot``.
"""

import mujoco
import numpy as np
import pytest

from baselines.dynamics import (
    PAPER_PARAM_NAMES,
    PARAM_NAMES,
    FullParameterisation,
    PaperParameterisation,
    RobotParams,
    coriolis_matrix,
    friction,
    generalised_torques,
    mass_matrix,
    mass_matrix_rate,
    motor_torques,
    regressor,
    transform,
)
from transport_env.config import TransportConfig
from transport_env.physics import TransportPhysics
from transport_env.scene import yaw_quat

ROBOT = 0


@pytest.fixture(scope="module")
def free_robot():
    config = TransportConfig(n_robots=2, layout="even", grasp_enabled=False, payload_mass=0.5)
    return TransportPhysics(config)


def _place(phys: TransportPhysics, heading: float, phi: float) -> None:
    """Robot 0 at the origin with ``heading`` and arm angle ``phi``; robot 1 far away."""
    m, d = phys.model, phys.data
    mujoco.mj_resetData(m, d)
    r = phys.config.robot.wheel_radius
    qa = phys.root_qpos[ROBOT]
    d.qpos[qa:qa + 7] = [0.0, 0.0, r, *yaw_quat(heading)]
    qb = phys.root_qpos[1]
    d.qpos[qb:qb + 7] = [3.0, 3.0, r, *yaw_quat(0.0)]
    d.qpos[phys.arm_qpos[ROBOT]] = phi
    mujoco.mj_forward(m, d)


def _S(phys: TransportPhysics) -> np.ndarray:
    """``qvel = S q_dot`` for robot 0 (all other dofs zero)."""
    spec = phys.config.robot
    R = phys.data.xmat[phys.core_body[ROBOT]].reshape(3, 3)
    S = np.zeros((phys.model.nv, 3))
    root = phys.root_dof[ROBOT]
    S[root:root + 3, 0] = R[:, 0]
    S[root + 3:root + 6, 1] = R.T @ np.array([0.0, 0.0, 1.0])  # body-frame angular velocity
    r, b = spec.wheel_radius, spec.half_track
    right, left = phys.wheel_dof[ROBOT]
    S[right, :2] = [1 / r, b / r]
    S[left, :2] = [1 / r, -b / r]
    S[phys.arm_dof[ROBOT], 2] = 1.0
    return S


def _full_mass_matrix(phys: TransportPhysics) -> np.ndarray:
    m, d = phys.model, phys.data
    M = np.zeros((m.nv, m.nv))
    try:
        mujoco.mj_fullM(m, d, M)  # mujoco >= 4
    except TypeError:
        mujoco.mj_fullM(m, M, d.qM)  # mujoco 3.x
    return M


def _q_dot(phys: TransportPhysics) -> np.ndarray:
    d = phys.data
    R = d.xmat[phys.core_body[ROBOT]].reshape(3, 3)
    root = phys.root_dof[ROBOT]
    return np.array([d.qvel[root:root + 3] @ R[:, 0], d.qvel[root + 3:root + 6] @ R[2],
                     d.qvel[phys.arm_dof[ROBOT]]])


def _q_ddot(phys: TransportPhysics) -> np.ndarray:
    """MuJoCo's q_ddot read straight off ``qacc`` (no model used).

    ``xi_ddot = d/dt(v . x_hat) = a . x_hat + v . (w x x_hat)``; ``theta_ddot`` is the
    body-frame angular acceleration along the body's world-z direction (the correction
    term ``w . d/dt(R^T z) = -w . (w x R^T z)`` vanishes); ``phi_ddot`` is the arm's qacc.
    """
    d = phys.data
    R = d.xmat[phys.core_body[ROBOT]].reshape(3, 3)
    root = phys.root_dof[ROBOT]
    v, w = d.qvel[root:root + 3], d.qvel[root + 3:root + 6]
    a, alpha = d.qacc[root:root + 3], d.qacc[root + 3:root + 6]
    x_dot = np.cross(R @ w, R[:, 0])
    return np.array([a @ R[:, 0] + v @ x_dot, alpha @ R[2], d.qacc[phys.arm_dof[ROBOT]]])


def test_parameters_from_spec(free_robot):
    spec = free_robot.config.robot
    p = RobotParams.from_spec(spec)
    assert p.vector.shape == (len(PARAM_NAMES),)
    assert np.all(p.vector > 0)
    # Total mass plus the wheels' spin inertia seen through rolling.
    assert p.m_t > spec.total_mass
    assert p.I_arm == pytest.approx(spec.arm_mass * spec.arm_length**2 / 3)  # uniform rod
    assert p.f_xi == pytest.approx(2 * spec.wheel_damping / spec.wheel_radius**2)


def test_projected_mass_matrix_matches_mujoco(free_robot):
    phys = free_robot
    spec = phys.config.robot
    params = RobotParams.from_spec(spec)
    rng = np.random.default_rng(0)
    worst = 0.0
    for _ in range(50):
        heading = rng.uniform(-np.pi, np.pi)
        phi = rng.uniform(-1.0, 1.0) * spec.arm_limit
        _place(phys, heading, phi)
        phys.data.qvel[:] = _S(phys) @ rng.uniform([-0.3, -3.0, -3.0], [0.3, 3.0, 3.0])
        mujoco.mj_forward(phys.model, phys.data)
        S = _S(phys)
        projected = S.T @ _full_mass_matrix(phys) @ S
        analytic = params.M(phi)
        worst = max(worst, np.linalg.norm(projected - analytic) / np.linalg.norm(analytic))
    print(f"mass matrix: max relative Frobenius error {worst:.2e} over 50 states")
    assert worst < 0.01


def _kinetic_norm(M, x):
    return float(np.sqrt(x @ M @ x))


def test_accelerations_match_mujoco(free_robot):
    """Free robot under random constant torques: model q_ddot vs MuJoCo's qacc.

    Each trial starts from a random consistent velocity, holds random torques (wheels up
    to 70 %, arm up to 30 % of the limit) for 50 ms, then compares. The error is measured
    in the kinetic-energy norm ``|e|_M / |a|_M`` (mixed units). The 50 ms let MuJoCo's soft
    contacts settle: its constraint acceleration has no ``J_dot q_dot`` term, so right after
    a velocity or torque jump the nonholonomic centripetal term is missing from ``qacc``
    until the contacts' velocity-level stabilisation (time constant ~ solref 20 ms) has
    built up the tiny slip that supplies it.
    """
    phys = free_robot
    m, d = phys.model, phys.data
    spec = phys.config.robot
    params = RobotParams.from_spec(spec)
    limits = np.array([spec.wheel_torque_limit, spec.wheel_torque_limit, spec.arm_torque_limit])
    rng = np.random.default_rng(1)
    errors, diffs, meas, checked = [], [], [], 0
    for _ in range(40):
        heading = rng.uniform(-np.pi, np.pi)
        phi0 = rng.uniform(-0.5, 0.5) * spec.arm_limit
        _place(phys, heading, phi0)
        mujoco.mj_step(m, d, 100)  # settle on the contacts
        d.qvel[:] = _S(phys) @ rng.uniform([-0.2, -2.0, -2.0], [0.2, 2.0, 2.0])
        ctrl = np.concatenate([rng.uniform(-0.7, 0.7, 2), rng.uniform(-0.3, 0.3, 1)])
        d.ctrl[:] = 0.0
        d.ctrl[phys.actuators[ROBOT]] = ctrl
        mujoco.mj_step(m, d, 25)
        mujoco.mj_forward(m, d)
        on_limit = np.any(d.efc_type[:d.nefc] == mujoco.mjtConstraint.mjCNSTR_LIMIT_JOINT)
        if on_limit or d.xmat[phys.core_body[ROBOT]][8] < 0.999:
            continue
        checked += 1
        q_dot, phi = _q_dot(phys), d.qpos[phys.arm_qpos[ROBOT]]
        tau_q = generalised_torques(ctrl * limits, spec.wheel_radius, spec.half_track)
        predicted = params.forward_dynamics(phi, q_dot, tau_q)
        measured = _q_ddot(phys)
        M = params.M(phi)
        errors.append(_kinetic_norm(M, predicted - measured) / _kinetic_norm(M, measured))
        diffs.append(predicted - measured)
        meas.append(measured)
    errors = np.array(errors)
    # Per coordinate: largest error relative to that coordinate's RMS over the trials.
    per_coord = np.abs(diffs).max(axis=0) / np.sqrt(np.mean(np.square(meas), axis=0))
    print(f"accelerations: {checked} trials, relative error (M-norm) max {errors.max():.3f}, "
          f"median {np.median(errors):.4f}; per coordinate (xi, theta, phi) max/RMS "
          f"{np.round(per_coord, 3)}")
    assert checked >= 35
    assert errors.max() < 0.05


def test_projected_equations_match_model(free_robot):
    """Contact-independent check of C and N: ``S^T`` of MuJoCo's equations of motion.

    Rolling contacts do no work along ``S`` (``S^T qfrc_constraint = 0``), so
    ``S^T M_mj (S q_ddot + S_dot q_dot) = S^T (qfrc_actuator + qfrc_passive - qfrc_bias)``
    must give the model's ``q_ddot`` exactly, on the constraint manifold.
    ``S_dot q_dot`` is ``xi_dot theta_dot`` along the body's lateral axis.
    """
    phys = free_robot
    m, d = phys.model, phys.data
    spec = phys.config.robot
    params = RobotParams.from_spec(spec)
    limits = np.array([spec.wheel_torque_limit, spec.wheel_torque_limit, spec.arm_torque_limit])
    rng = np.random.default_rng(2)
    worst = 0.0
    for _ in range(30):
        phi = rng.uniform(-1.0, 1.0) * spec.arm_limit
        _place(phys, rng.uniform(-np.pi, np.pi), phi)
        S = _S(phys)
        q_dot = rng.uniform([-0.3, -3.0, -3.0], [0.3, 3.0, 3.0])
        d.qvel[:] = S @ q_dot
        ctrl = rng.uniform(-1.0, 1.0, 3)
        d.ctrl[:] = 0.0
        d.ctrl[phys.actuators[ROBOT]] = ctrl
        mujoco.mj_forward(m, d)
        M_mj = _full_mass_matrix(phys)
        R = d.xmat[phys.core_body[ROBOT]].reshape(3, 3)
        s_dot_q_dot = np.zeros(m.nv)
        root = phys.root_dof[ROBOT]
        s_dot_q_dot[root:root + 3] = q_dot[0] * q_dot[1] * R[:, 1]
        assert np.abs(S.T @ d.qfrc_constraint).max() < 1e-6
        rhs = S.T @ (d.qfrc_actuator + d.qfrc_passive - d.qfrc_bias - M_mj @ s_dot_q_dot)
        from_mujoco = np.linalg.solve(S.T @ M_mj @ S, rhs)
        tau_q = generalised_torques(ctrl * limits, spec.wheel_radius, spec.half_track)
        model = params.forward_dynamics(phi, q_dot, tau_q)
        M = params.M(phi)
        worst = max(worst, _kinetic_norm(M, model - from_mujoco) / _kinetic_norm(M, from_mujoco))
    print(f"projected equations: max relative error {worst:.2e}")
    assert worst < 1e-6


def _random_state(rng, n):
    phi = rng.uniform(-1.4, 1.4, n)
    q_dot = rng.normal(size=(n, 3)) * [0.3, 2.0, 2.0]
    q_dot_r = rng.normal(size=(n, 3)) * [0.3, 2.0, 2.0]
    q_ddot_r = rng.normal(size=(n, 3)) * [1.0, 10.0, 10.0]
    return phi, q_dot, q_dot_r, q_ddot_r


def test_regressor_reproduces_model():
    params = RobotParams.from_spec(TransportConfig().robot)
    vector = params.vector
    rng = np.random.default_rng(3)
    phi, q_dot, q_dot_r, q_ddot_r = _random_state(rng, 200)
    expected = (np.einsum("nij,nj->ni", mass_matrix(vector, phi), q_ddot_r)
                + np.einsum("nij,nj->ni", coriolis_matrix(vector, phi, q_dot), q_dot_r)
                + friction(vector, q_dot))
    Y = regressor(phi, q_dot, q_dot_r, q_ddot_r)
    assert Y.shape == (200, 3, len(PARAM_NAMES))
    np.testing.assert_allclose(Y @ vector, expected, rtol=1e-12, atol=1e-12)
    # Friction along another velocity (the Slotine-Li form) changes only N.
    Y_ref = regressor(phi, q_dot, q_dot_r, q_ddot_r, q_dot_friction=q_dot_r)
    np.testing.assert_allclose(Y_ref @ vector, expected - friction(vector, q_dot) + friction(vector, q_dot_r),
                               rtol=1e-12, atol=1e-12)
    # Arbitrary parameter vectors too: Y does not depend on Theta.
    other = vector * rng.uniform(0.2, 5.0, vector.shape)
    expected_other = (np.einsum("nij,nj->ni", mass_matrix(other, phi), q_ddot_r)
                      + np.einsum("nij,nj->ni", coriolis_matrix(other, phi, q_dot), q_dot_r)
                      + friction(other, q_dot))
    np.testing.assert_allclose(Y @ other, expected_other, rtol=1e-12, atol=1e-12)


def test_paper_parameterisation_reproduces_model():
    params = RobotParams.from_spec(TransportConfig().robot)
    paper, full = PaperParameterisation(params), FullParameterisation(params)
    assert paper.names == PAPER_PARAM_NAMES and paper.size == 3
    rng = np.random.default_rng(4)
    state = _random_state(rng, 50)
    Y3, y0 = paper.regressor(*state)
    Y7, zero = full.regressor(*state)
    np.testing.assert_allclose(Y3 @ paper.nominal() + y0, Y7 @ full.nominal(), rtol=1e-12, atol=1e-12)
    assert np.all(zero == 0)
    # Changing the core mass by dm changes only m_t, by dm.
    dm = np.array([0.3, 0.0, 0.0])
    np.testing.assert_allclose(Y3 @ (paper.nominal() + dm) - Y3 @ paper.nominal(),
                               Y7[..., 0] * 0.3, atol=1e-12)


def test_mdot_minus_2c_is_skew_symmetric():
    vector = RobotParams.from_spec(TransportConfig().robot).vector
    rng = np.random.default_rng(5)
    phi, q_dot, *_ = _random_state(rng, 200)
    Md = mass_matrix_rate(vector, phi, q_dot[:, 2])
    C = coriolis_matrix(vector, phi, q_dot)
    W = Md - 2 * C
    np.testing.assert_allclose(W, -np.swapaxes(W, -1, -2), atol=1e-14)
    # M_dot really is dM/dt along phi_dot.
    h = 1e-7
    step = h * q_dot[:, 2]
    numeric = (mass_matrix(vector, phi + step) - mass_matrix(vector, phi - step)) / (2 * h)
    np.testing.assert_allclose(Md, numeric, atol=1e-9)


def test_torque_map_is_power_consistent():
    spec = TransportConfig().robot
    r, b = spec.wheel_radius, spec.half_track
    T = transform(r, b)
    rng = np.random.default_rng(6)
    for _ in range(20):
        tau = rng.normal(size=3)
        q_dot_star = rng.normal(size=3)
        tau_star = motor_torques(tau, r, b)
        np.testing.assert_allclose(tau_star, T.T @ tau)
        assert tau_star @ q_dot_star == pytest.approx(tau @ (T @ q_dot_star))
        np.testing.assert_allclose(generalised_torques(tau_star, r, b), tau)
    # q_dot = T q_dot*: forward speed and yaw rate of a differential drive with half track b.
    np.testing.assert_allclose(T @ [1.0, 1.0, 0.0], [r, 0.0, 0.0])
    np.testing.assert_allclose(T @ [1.0, -1.0, 0.0], [0.0, r / b, 0.0])
