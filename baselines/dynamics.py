"""Planar dynamics of one transport robot in the paper's coordinates, with its regressor.

Coordinates. ``q = [xi, theta, phi]``: path length of the core centre, heading, arm
angle (from the core's x axis). The wheel coordinates are ``q* = [theta_R, theta_L, phi]``
and ``q_dot = T q_dot*`` with::

    T = [[r/2,      r/2,      0],
         [r/(2 b), -r/(2 b),  0],
         [0,        0,        1]]      b = RobotSpec.half_track (NOT the full track)

so ``xi_dot = r (w_R + w_L) / 2`` and ``theta_dot = r (w_R - w_L) / (2 b)``. Power balance,
``tau*^T q_dot* = tau^T q_dot``, gives the motor torques ``tau* = T^T tau`` (docs/design.md trap 1;
the paper's eq. (27) writes ``T^{-1}``, which is dimensionally wrong).

Model. Derived by Lagrange-d'Alembert: the equations of motion in the full coordinates
``(x, y, theta, theta_R, theta_L, phi)`` projected onto the velocities allowed by
rolling without slip, ``M = S^T M_full S`` and ``h = S^T (M_full S_dot q_dot + h_full)``
(the derivation was checked symbolically; ``tests/test_dynamics.py`` checks it against
MuJoCo). With ``c = m_a l_a cos(phi)``, ``s = m_a l_a sin(phi)``::

    M(phi) = [[ m_t,  -s,            -s   ],
              [ -s,    I_t + I_arm,  I_arm],
              [ -s,    I_arm,        I_arm]]

    C(phi, q_dot) = c [[0,          -(th_d + ph_d), -(th_d + ph_d)],
                       [th_d,        0,              0            ],
                       [th_d,        0,              0            ]]

    C q_dot = [-c (th_d + ph_d)^2,  c xi_d th_d,  c xi_d th_d]   (nonholonomic terms)

    N(q_dot) = [f_xi xi_d, f_theta th_d, f_phi ph_d]            (joint viscous friction)

``M_dot - 2 C`` is skew-symmetric for this ``C`` (``C + C^T = M_dot``), which is what the
Lyapunov proof of Theorem V.3 needs. The parameters, all computed from a ``RobotSpec``
and the inertia helpers of ``transport_env.scene``:

* ``m_t = m_core + 2 m_wheel + m_arm + 2 J_w / r^2``: total mass plus the wheels' spin
  inertia seen through rolling (``J_w`` = wheel spin inertia).
* ``I_t = I_core + 2 (I_wheel_across + m_wheel b^2) + 2 J_w b^2 / r^2``: yaw inertia of
  core and wheels about the core's vertical axis, plus wheel spin seen through turning.
* ``I_arm = I_arm_com + m_arm l_a^2``: arm yaw inertia about its pivot.
* ``m_a l_a``: arm mass times the pivot-to-CoM distance.
* ``f_xi = 2 d_w / r^2``, ``f_theta = 2 d_w b^2 / r^2``, ``f_phi = d_arm``: the wheel and
  arm joint damping mapped to ``q`` (``N = T^{-T} D* T^{-1} q_dot``). docs/design.md trap 3:
  without them the controller's speed sits well below the target.

Gravity does no work in the plane and the payload's pull enters only through
``-J^T F`` in eq. (4), so neither is in ``N``. Gyroscopic wheel torques act about the
core's roll axis, which the floor and casters carry; they do no work in ``q``.

Against MuJoCo (``tests/test_dynamics.py``): ``S^T M_mj S`` equals ``M`` to ~1e-12, and
``S^T`` of MuJoCo's equations of motion gives the model's ``q_ddot`` to ~1e-9. MuJoCo's
own ``qacc`` agrees within a few percent once the contacts have settled; right after a
velocity or torque jump it does not, because MuJoCo's constraint acceleration has no
``J_dot q_dot`` term: the centripetal part of the rolling constraint is supplied by the
contacts' velocity-level stabilisation (a small slip) within the solref time constant.
Finite differences of ``qvel`` over one ``implicitfast`` step also differ (by ~10 % in
``phi_ddot``) because the joint damping is integrated implicitly.

Linear parameterisations (eq. 26), ``Y(phi, q_dot, q_dot_r, q_ddot_r) Theta + y0 =
M q_ddot_r + C q_dot_r + N(q_dot)``:

* ``"full"`` (``FullParameterisation``, ``P = 7``):
  ``Theta = [m_t, I_t, I_arm, m_a_l_a, f_xi, f_theta, f_phi]``. It assumes only the
  structure above and the geometry ``r, b, l`` (which the controller needs anyway);
  every mass, inertia and friction coefficient is uncertain. ``y0 = 0``.
* ``"paper"`` (``PaperParameterisation``, ``P = 3``): ``Theta = [m_core, I_core, m_arm]``,
  the paper's choice (sec. V). It assumes as known: the wheels' mass and inertias, the
  arm's mass distribution (a uniform rod: ``I_arm = m_arm (L^2/12 + l_a^2)`` with
  ``l_a = L/2``, so ``I_arm`` and ``m_a l_a`` scale with ``m_arm``), and the joint
  friction coefficients. The known part is returned as ``y0 = Y_full Theta_known``; the
  adapted part is ``Y_paper = Y_full A`` where ``Theta_full = A Theta_paper +
  Theta_known``.

All array functions broadcast over leading dimensions, so one call serves a batch of
robots; row ``i`` of every result depends only on row ``i`` of the inputs.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import MappingProxyType

import numpy as np

from transport_env.errors import ConfigError
from transport_env.robot import RobotSpec
from transport_env.scene import arm_inertia, core_inertia, wheel_inertia

PARAM_NAMES: tuple[str, ...] = ("m_t", "I_t", "I_arm", "m_a_l_a", "f_xi", "f_theta", "f_phi")
"""Names of the entries of the full parameter vector ``Theta``, in order."""
PARAM_INDEX = MappingProxyType({name: i for i, name in enumerate(PARAM_NAMES)})
PAPER_PARAM_NAMES: tuple[str, ...] = ("m_core", "I_core", "m_arm")
"""The paper's P = 3 parameters: core mass, core yaw inertia, arm mass."""


@dataclass(frozen=True)
class RobotParams:
    """Physical parameters of one robot for the planar model (SI units).

    Attributes:
        wheel_radius: ``r``, m.
        half_track: ``b``, centre-to-wheel distance, m.
        arm_length: ``l``, pivot to grasp point, m (the ``l_i`` of eq. 20).
        core_mass, core_inertia: core body mass and yaw inertia about its centre.
        wheel_mass: mass of one wheel.
        wheel_spin_inertia: ``J_w``, one wheel about its axle.
        wheel_across_inertia: one wheel about a vertical axis through its centre.
        arm_mass, arm_com: arm mass and pivot-to-CoM distance ``l_a``.
        arm_inertia_com: arm yaw inertia about its own CoM.
        wheel_damping, arm_damping: joint viscous friction, N m s/rad.
    """

    wheel_radius: float
    half_track: float
    arm_length: float
    core_mass: float
    core_inertia: float
    wheel_mass: float
    wheel_spin_inertia: float
    wheel_across_inertia: float
    arm_mass: float
    arm_com: float
    arm_inertia_com: float
    wheel_damping: float
    arm_damping: float

    @classmethod
    def from_spec(cls, spec: RobotSpec) -> RobotParams:
        """The parameters of the robot that ``transport_env.scene`` builds from ``spec``."""
        w_across, w_spin, _ = wheel_inertia(spec)
        return cls(
            wheel_radius=spec.wheel_radius,
            half_track=spec.half_track,
            arm_length=spec.arm_length,
            core_mass=spec.core_mass,
            core_inertia=core_inertia(spec)[2],
            wheel_mass=spec.wheel_mass,
            wheel_spin_inertia=w_spin,
            wheel_across_inertia=w_across,
            arm_mass=spec.arm_mass,
            arm_com=spec.arm_com,
            arm_inertia_com=arm_inertia(spec)[2],
            wheel_damping=spec.wheel_damping,
            arm_damping=spec.arm_damping,
        )

    # ------------------------------------------------------------ lumped parameters
    @property
    def m_t(self) -> float:
        r = self.wheel_radius
        return self.core_mass + 2 * self.wheel_mass + self.arm_mass + 2 * self.wheel_spin_inertia / r**2

    @property
    def I_t(self) -> float:
        r, b = self.wheel_radius, self.half_track
        return (self.core_inertia + 2 * (self.wheel_across_inertia + self.wheel_mass * b * b)
                + 2 * self.wheel_spin_inertia * b * b / r**2)

    @property
    def I_arm(self) -> float:
        return self.arm_inertia_com + self.arm_mass * self.arm_com**2

    @property
    def m_a_l_a(self) -> float:
        return self.arm_mass * self.arm_com

    @property
    def f_xi(self) -> float:
        return 2 * self.wheel_damping / self.wheel_radius**2

    @property
    def f_theta(self) -> float:
        return 2 * self.wheel_damping * self.half_track**2 / self.wheel_radius**2

    @property
    def f_phi(self) -> float:
        return self.arm_damping

    @property
    def vector(self) -> np.ndarray:
        """The full parameter vector ``Theta`` (order ``PARAM_NAMES``)."""
        return np.array([getattr(self, name) for name in PARAM_NAMES])

    @property
    def T(self) -> np.ndarray:
        return transform(self.wheel_radius, self.half_track)

    # ------------------------------------------------------------ model terms
    def M(self, phi):
        return mass_matrix(self.vector, phi)

    def forward_dynamics(self, phi, q_dot, tau_q):
        """``q_ddot = M^{-1} (tau_q - C q_dot - N)`` for generalised torques ``tau_q``."""
        return forward_dynamics(self.vector, phi, q_dot, tau_q)


# -------------------------------------------------------------------- kinematics
def transform(wheel_radius: float, half_track: float) -> np.ndarray:
    """``T`` with ``q_dot = T q_dot*``, ``q_dot* = [w_R, w_L, phi_dot]``."""
    r, b = wheel_radius, half_track
    return np.array([[r / 2, r / 2, 0.0], [r / (2 * b), -r / (2 * b), 0.0], [0.0, 0.0, 1.0]])


def motor_torques(tau_q, wheel_radius: float, half_track: float) -> np.ndarray:
    """``tau* = T^T tau``: [right wheel, left wheel, arm] torques from ``q``-torques."""
    tau_q = np.asarray(tau_q, dtype=float)
    r, b = wheel_radius, half_track
    forward, turn = 0.5 * r * tau_q[..., 0], 0.5 * r / b * tau_q[..., 1]
    out = np.empty_like(tau_q)
    out[..., 0] = forward + turn
    out[..., 1] = forward - turn
    out[..., 2] = tau_q[..., 2]
    return out


def generalised_torques(tau_star, wheel_radius: float, half_track: float) -> np.ndarray:
    """``tau = T^{-T} tau*``: ``q``-torques from [right wheel, left wheel, arm] torques."""
    tau_star = np.asarray(tau_star, dtype=float)
    r, b = wheel_radius, half_track
    out = np.empty_like(tau_star)
    out[..., 0] = (tau_star[..., 0] + tau_star[..., 1]) / r
    out[..., 1] = b * (tau_star[..., 0] - tau_star[..., 1]) / r
    out[..., 2] = tau_star[..., 2]
    return out


# -------------------------------------------------------------------- model terms
def _unpack(params):
    params = np.asarray(params, dtype=float)
    return tuple(params[..., i] for i in range(len(PARAM_NAMES)))


def mass_matrix(params, phi) -> np.ndarray:
    """``M(phi)``, shape ``(..., 3, 3)``."""
    m_t, i_t, i_arm, mla, *_ = _unpack(params)
    phi = np.asarray(phi, dtype=float)
    s = mla * np.sin(phi)
    shape = np.broadcast_shapes(np.shape(s), np.shape(m_t))
    M = np.empty((*shape, 3, 3))
    M[..., 0, 0] = m_t
    M[..., 0, 1] = M[..., 1, 0] = -s
    M[..., 0, 2] = M[..., 2, 0] = -s
    M[..., 1, 1] = i_t + i_arm
    M[..., 1, 2] = M[..., 2, 1] = i_arm
    M[..., 2, 2] = i_arm
    return M


def mass_matrix_rate(params, phi, phi_dot) -> np.ndarray:
    """``M_dot = dM/dphi * phi_dot``, shape ``(..., 3, 3)``."""
    _, _, _, mla, *_ = _unpack(params)
    c = mla * np.cos(phi) * phi_dot
    Md = np.zeros((*np.shape(c), 3, 3))
    Md[..., 0, 1] = Md[..., 1, 0] = Md[..., 0, 2] = Md[..., 2, 0] = -c
    return Md


def coriolis_matrix(params, phi, q_dot) -> np.ndarray:
    """``C(phi, q_dot)`` with ``M_dot - 2 C`` skew-symmetric, shape ``(..., 3, 3)``."""
    _, _, _, mla, *_ = _unpack(params)
    q_dot = np.asarray(q_dot, dtype=float)
    c = mla * np.cos(phi)
    th_d, ph_d = q_dot[..., 1], q_dot[..., 2]
    C = np.zeros((*np.broadcast_shapes(np.shape(c), th_d.shape), 3, 3))
    C[..., 0, 1] = C[..., 0, 2] = -c * (th_d + ph_d)
    C[..., 1, 0] = C[..., 2, 0] = c * th_d
    return C


def friction(params, q_dot) -> np.ndarray:
    """``N(q_dot)``: joint viscous friction in ``q`` coordinates, shape ``(..., 3)``."""
    *_, f_xi, f_th, f_ph = _unpack(params)
    q_dot = np.asarray(q_dot, dtype=float)
    return np.stack([f_xi * q_dot[..., 0], f_th * q_dot[..., 1], f_ph * q_dot[..., 2]], axis=-1)


def forward_dynamics(params, phi, q_dot, tau_q) -> np.ndarray:
    """``q_ddot = M^{-1} (tau_q - C q_dot - N(q_dot))`` (free robot, no grasp force)."""
    q_dot = np.asarray(q_dot, dtype=float)
    rhs = (np.asarray(tau_q, dtype=float)
           - np.einsum("...ij,...j->...i", coriolis_matrix(params, phi, q_dot), q_dot)
           - friction(params, q_dot))
    return np.linalg.solve(mass_matrix(params, phi), rhs[..., None])[..., 0]


def regressor(phi, q_dot, q_dot_r, q_ddot_r, q_dot_friction=None) -> np.ndarray:
    """``Y`` of the full parameterisation, shape ``(..., 3, 7)``.

    ``Y @ Theta == M(phi) q_ddot_r + C(phi, q_dot) q_dot_r + N(q_dot)`` (eq. 26).
    ``q_dot_friction``, if given, replaces ``q_dot`` in the friction columns only, so that
    ``Y @ Theta == M q_ddot_r + C q_dot_r + N(q_dot_friction)``; passing ``q_dot_r`` gives
    the Slotine-Li form in which viscous friction is compensated along the reference.
    """
    phi = np.asarray(phi, dtype=float)
    q_dot = np.asarray(q_dot, dtype=float)
    q_dot_r = np.asarray(q_dot_r, dtype=float)
    q_ddot_r = np.asarray(q_ddot_r, dtype=float)
    sphi, cphi = np.sin(phi), np.cos(phi)
    th_d, ph_d = q_dot[..., 1], q_dot[..., 2]
    q_f = q_dot if q_dot_friction is None else np.asarray(q_dot_friction, dtype=float)
    a1, a2, a3 = q_ddot_r[..., 0], q_ddot_r[..., 1], q_ddot_r[..., 2]
    v1, v23 = q_dot_r[..., 0], q_dot_r[..., 1] + q_dot_r[..., 2]
    a23 = a2 + a3
    minus_sphi = -sphi
    arm_on_xi = minus_sphi * a23 - cphi * (th_d + ph_d) * v23
    coupling = minus_sphi * a1 + cphi * th_d * v1
    # arm_on_xi holds phi and a column of each of q_dot, q_dot_r and q_ddot_r, so only the
    # friction columns can add to its shape; np.broadcast costs more than the rest here.
    shape = arm_on_xi.shape
    if shape != q_f.shape[:-1]:
        shape = np.broadcast(arm_on_xi, q_f[..., 0]).shape
    Y = np.zeros((*shape, 3, len(PARAM_NAMES)))
    i = PARAM_INDEX
    Y[..., 0, i["m_t"]] = a1
    Y[..., 0, i["m_a_l_a"]] = arm_on_xi
    Y[..., 0, i["f_xi"]] = q_f[..., 0]
    Y[..., 1, i["I_t"]] = a2
    Y[..., 1, i["I_arm"]] = a23
    Y[..., 1, i["m_a_l_a"]] = coupling
    Y[..., 1, i["f_theta"]] = q_f[..., 1]
    Y[..., 2, i["I_arm"]] = a23
    Y[..., 2, i["m_a_l_a"]] = coupling
    Y[..., 2, i["f_phi"]] = q_f[..., 2]
    return Y


# -------------------------------------------------------------------- parameterisations
class Parameterisation:
    """A linear parameterisation ``Y Theta + y0 = M q_ddot_r + C q_dot_r + N``.

    Attributes:
        name: ``"full"`` or ``"paper"``.
        names: names of the entries of ``Theta``.
        has_offset: whether ``y0`` can be nonzero (``False``: it is always zeros, and
            the controller does not add it).
    """

    name: str
    names: tuple[str, ...]
    has_offset: bool = True

    def nominal(self) -> np.ndarray:
        """``Theta`` of the nominal robot."""
        raise NotImplementedError

    def regressor(self, phi, q_dot, q_dot_r, q_ddot_r, q_dot_friction=None
                  ) -> tuple[np.ndarray, np.ndarray]:
        """``(Y, y0)``: shapes ``(..., 3, P)`` and ``(..., 3)``; see ``regressor``."""
        raise NotImplementedError

    @property
    def size(self) -> int:
        return len(self.names)


class FullParameterisation(Parameterisation):
    """``P = 7``: every lumped mass, inertia and friction coefficient is adapted."""

    name = "full"
    names = PARAM_NAMES
    has_offset = False

    def __init__(self, params: RobotParams):
        self.params = params

    def nominal(self) -> np.ndarray:
        return self.params.vector

    def regressor(self, phi, q_dot, q_dot_r, q_ddot_r, q_dot_friction=None):
        Y = regressor(phi, q_dot, q_dot_r, q_ddot_r, q_dot_friction)
        return Y, np.zeros(Y.shape[:-1])


class PaperParameterisation(Parameterisation):
    """``P = 3`` (paper, sec. V): core mass, core yaw inertia and arm mass are adapted.

    Known and fixed: wheel mass and inertias, geometry, joint friction, and the arm's
    mass distribution (uniform rod), so that ``I_arm`` and ``m_a l_a`` are ``m_arm``
    times known lengths. ``Theta_full = A Theta_paper + Theta_known``.
    """

    name = "paper"
    names = PAPER_PARAM_NAMES
    has_offset = True

    def __init__(self, params: RobotParams):
        self.params = params
        p = params
        i = PARAM_INDEX
        A = np.zeros((len(PARAM_NAMES), 3))
        A[i["m_t"], 0] = 1.0                      # m_core
        A[i["I_t"], 1] = 1.0                      # I_core
        A[i["m_t"], 2] = 1.0                      # m_arm
        A[i["I_arm"], 2] = p.arm_inertia_com / p.arm_mass + p.arm_com**2
        A[i["m_a_l_a"], 2] = p.arm_com
        self.A = A
        self.known = p.vector - A @ self.nominal()

    def nominal(self) -> np.ndarray:
        p = self.params
        return np.array([p.core_mass, p.core_inertia, p.arm_mass])

    def regressor(self, phi, q_dot, q_dot_r, q_ddot_r, q_dot_friction=None):
        Y = regressor(phi, q_dot, q_dot_r, q_ddot_r, q_dot_friction)
        return Y @ self.A, Y @ self.known


def make_parameterisation(name: str, params: RobotParams) -> Parameterisation:
    """``"full"`` (P = 7) or ``"paper"`` (P = 3)."""
    if name == "full":
        return FullParameterisation(params)
    if name == "paper":
        return PaperParameterisation(params)
    raise ConfigError(f"parameterisation must be 'full' or 'paper', got {name!r}")
