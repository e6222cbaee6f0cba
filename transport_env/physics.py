"""Named, vectorised access to the transport scene's MuJoCo state.

Every id is looked up by name once, at construction; every per-robot quantity comes
back as a numpy array over robots. This layer knows MuJoCo, not the task.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import mujoco
import numpy as np

from transport_env.arrays import amax, namespace
from transport_env.config import TransportConfig
from transport_env.layout import Layout
from transport_env.scene import GRASP_HINGE_SPAN, build_model, yaw_quat

_FREE_QPOS = 7
ROLLING_RESISTANCE_SPEED = 0.005
"""Wheel-rim speed, m/s, below which the rolling-resistance moment fades (``tanh``). A
true sign function would flip the moment every step at standstill and make a parked
robot chatter; 5 mm/s is 2.5% of the paper's 0.2 m/s."""
FLOOR_CONTACT_SAFETY = 1e-3
"""m added to the floor-contact pre-filter's threshold (``payload_floor_possible_of``): its
bound is exact up to rounding, so this only absorbs floating-point error."""
_CIRCLE_SIDES = 64  # a cylinder's rim, bounded by the circumscribed polygon


class PayloadExtent(NamedTuple):
    """The payload geom's points in its body frame, bounded once from the model (scalars,
    or (K,) arrays over copies in the vector env)."""

    reach: float  # the largest horizontal distance of a point from the body origin, m
    low: float  # the lowest z of a point, m
    high: float  # the highest z of a point, m
    floor_gap: float  # floor height + both geoms' margins + FLOOR_CONTACT_SAFETY, m


class Proprioception(NamedTuple):
    """What each robot measures of itself, one entry per robot (arrays of shape (N,))."""

    heading: np.ndarray  # yaw theta of the core in the world frame, rad
    yaw_rate: np.ndarray  # theta_dot, rad/s
    forward_speed: np.ndarray  # xi_dot, core velocity along its heading, m/s
    arm_angle: np.ndarray  # phi, rad
    arm_rate: np.ndarray  # phi_dot, rad/s
    uprightness: np.ndarray  # z component of the core's z axis: 1 upright, cos(tilt) in general


class TransportPhysics:
    """The compiled model and its data, with named accessors.

    Attributes:
        model, data: the ``MjModel`` and ``MjData``.
        n: number of robots.
    """

    def __init__(self, config: TransportConfig):
        self.config = config
        self.model = build_model(config)
        self.data = mujoco.MjData(self.model)
        self.n = config.n_robots
        self.grasp_enabled = config.grasp_enabled
        m = self.model

        def jid(name: str) -> int:
            return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)

        def bid(name: str) -> int:
            return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)

        def aid(name: str) -> int:
            return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, name)

        robots = range(self.n)
        self.core_body = np.array([bid(f"robot_{i}") for i in robots])
        roots = [jid(f"robot_{i}_root") for i in robots]
        self.root_qpos = np.array([m.jnt_qposadr[j] for j in roots])
        self.root_dof = np.array([m.jnt_dofadr[j] for j in roots])
        arms = [jid(f"robot_{i}_arm") for i in robots]
        self.arm_qpos = np.array([m.jnt_qposadr[j] for j in arms])
        self.arm_dof = np.array([m.jnt_dofadr[j] for j in arms])
        wheel_names = [[f"robot_{i}_wheel_{s}" for s in ("right", "left")] for i in robots]
        # The wheel body, its hinge and its collision geom share one name.
        self.wheel_joint = np.array([[jid(name) for name in pair] for pair in wheel_names])
        self.wheel_dof = m.jnt_dofadr[self.wheel_joint]
        self.wheel_qpos = m.jnt_qposadr[self.wheel_joint]
        self.wheel_body = m.jnt_bodyid[self.wheel_joint]
        self.rolling_resistance = float(config.robot.wheel_rolling_resistance)
        # C_rr * r: the moment per newton of wheel load. Flat index arrays: this runs every
        # physics step.
        self._rolling_arm = self.rolling_resistance * config.robot.wheel_radius
        self._wheel_radius = config.robot.wheel_radius
        self._wheel_dof_flat = self.wheel_dof.ravel()
        self._wheel_joint_flat = self.wheel_joint.ravel()
        self._wheel_body_flat = self.wheel_body.ravel()
        # The moment that would stop a wheel spinning at 1 rad/s, on its own inertia about
        # its axle (the smallest it has: in floor contact the robot's mass adds to it), in
        # one physics step.
        self._wheel_stop_moment_per_rate = m.dof_M0[self._wheel_dof_flat] / m.opt.timestep
        self._not_wheel_dof = np.ones(m.nv, dtype=bool)
        self._not_wheel_dof[self._wheel_dof_flat] = False
        self.arm_body = np.array([bid(f"robot_{i}_arm") for i in robots])
        self.actuators = np.array(
            [[aid(f"robot_{i}_{p}") for p in ("wheel_right", "wheel_left", "arm")] for i in robots]
        )
        self.grasp_site = np.array(
            [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"robot_{i}_grasp") for i in robots]
        )
        # Indices gathered once so that every accessor is one fancy-index.
        self._root_qpos_idx = self.root_qpos[:, None] + np.arange(_FREE_QPOS)
        self._root_lin_idx = self.root_dof[:, None] + np.arange(3)
        self._root_ang_idx = self.root_dof[:, None] + np.arange(3, 6)
        robot_geoms = np.full(m.ngeom, -1)
        for i, body in enumerate(self.core_body):
            robot_geoms[self._subtree_geoms(body)] = i
        self.geom_robot = robot_geoms

        if self.grasp_enabled:
            self.payload_body = bid("payload")
            pj = jid("payload_root")
            self.payload_qpos = int(m.jnt_qposadr[pj])
            self.payload_dof = int(m.jnt_dofadr[pj])
            def site(name: str) -> int:
                return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, name)

            def eq(name: str) -> int:
                return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_EQUALITY, name)

            self.payload_site = np.array([site(f"payload_grasp_{i}") for i in robots])
            self.payload_site_top = np.array([site(f"payload_grasp_{i}_top") for i in robots])
            # (N, 2): the two stacked connects of each robot's hinge grasp (scene.py).
            self.grasp_eq = np.array([[eq(f"grasp_{i}"), eq(f"grasp_{i}_top")] for i in robots])
            # The sites are compiled at the payload origin, so MuJoCo marks them as
            # sharing the body frame and would ignore the site_pos set at reset.
            m.site_sameframe[self.payload_site] = 0
            m.site_sameframe[self.payload_site_top] = 0
            self.floor_geom = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "floor")
            self.payload_geom = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "payload_geom")
            self.payload_initial_height = float(config.robot.grasp_height)
            self.payload_extent = self._payload_extent()
            self._scratch: mujoco.MjData | None = None  # for payload_floor_contact_at, made on need

    def _payload_extent(self) -> PayloadExtent:
        m, g = self.model, self.payload_geom
        kind, size = m.geom_type[g], m.geom_size[g]
        if kind == mujoco.mjtGeom.mjGEOM_BOX:
            points = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * size
        elif kind == mujoco.mjtGeom.mjGEOM_CYLINDER:
            angle = 2 * np.pi * np.arange(_CIRCLE_SIDES) / _CIRCLE_SIDES
            rim = size[0] / math.cos(math.pi / _CIRCLE_SIDES)  # this polygon contains the circle
            points = np.array([[rim * math.cos(a), rim * math.sin(a), z * size[1]]
                               for a in angle for z in (-1, 1)])
        elif kind == mujoco.mjtGeom.mjGEOM_MESH:
            mesh = m.geom_dataid[g]
            start = m.mesh_vertadr[mesh]
            points = m.mesh_vert[start : start + m.mesh_vertnum[mesh]].astype(float)
        else:  # any other shape: its bounding sphere
            rb = m.geom_rbound[g]
            points = np.array([[x, y, z] for x in (-rb, rb) for y in (-rb, rb) for z in (-rb, rb)])
        rot = np.empty(9)
        mujoco.mju_quat2Mat(rot, m.geom_quat[g])
        body = points @ rot.reshape(3, 3).T + m.geom_pos[g]  # geom frame -> body frame
        level = np.allclose(m.geom_quat[self.floor_geom], [1.0, 0.0, 0.0, 0.0])
        # A tilted floor is not bounded here: then every state is "maybe".
        floor = float(m.geom_pos[self.floor_geom, 2]) if level else math.inf
        return PayloadExtent(
            reach=float(np.hypot(body[:, 0], body[:, 1]).max()), low=float(body[:, 2].min()),
            high=float(body[:, 2].max()),
            floor_gap=floor + float(m.geom_margin[g] + m.geom_margin[self.floor_geom]) + FLOOR_CONTACT_SAFETY)

    def _subtree_geoms(self, body: int) -> np.ndarray:
        m = self.model
        bodies = [b for b in range(m.nbody) if self._is_descendant(b, body)]
        return np.flatnonzero(np.isin(m.geom_bodyid, bodies))

    def _is_descendant(self, b: int, ancestor: int) -> bool:
        while b > 0:
            if b == ancestor:
                return True
            b = self.model.body_parentid[b]
        return False

    # ------------------------------------------------------------------ reset
    def reset(self, layout: Layout) -> None:
        """Put every robot at its placement, the payload at the origin, all at rest."""
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        r = self.config.robot.wheel_radius
        for i in range(self.n):
            x, y = layout.core_positions[i]
            d.qpos[self._root_qpos_idx[i]] = np.concatenate([[x, y, r], yaw_quat(layout.headings[i])])
        d.qpos[self.arm_qpos] = layout.arm_angles
        if self.grasp_enabled:
            d.qpos[self.payload_qpos : self.payload_qpos + _FREE_QPOS] = [
                0.0, 0.0, self.payload_initial_height, 1.0, 0.0, 0.0, 0.0,
            ]
            # The grasp sites live on the payload; moving them is what makes one
            # compiled model serve every layout.
            m.site_pos[self.payload_site, :2] = layout.grasp_points
            m.site_pos[self.payload_site, 2] = 0.0
            m.site_pos[self.payload_site_top, :2] = layout.grasp_points
            m.site_pos[self.payload_site_top, 2] = GRASP_HINGE_SPAN
        mujoco.mj_forward(m, d)

    # ------------------------------------------------------------------ act
    def set_controls(self, normalised: np.ndarray) -> None:
        """Set all motors from an (N, 3) array in [-1, 1]: right wheel, left wheel, arm."""
        self.data.ctrl[self.actuators] = normalised

    def step(self, nstep: int) -> None:
        """Advance ``nstep`` physics steps, refreshing the rolling resistance before each."""
        m, d = self.model, self.data
        if self.rolling_resistance == 0.0:
            mujoco.mj_step(m, d, nstep)
            return
        for _ in range(nstep):
            d.xfrc_applied[self._wheel_body_flat, 3:] = self.rolling_moments_of(
                d.cfrc_ext, d.qvel, d.xaxis, self._rolling_arm, self._wheel_radius,
                self._wheel_stop_moment_per_rate)
            mujoco.mj_step(m, d)

    def rolling_moments_of(self, cfrc_ext: np.ndarray, qvel: np.ndarray, xaxis: np.ndarray,
                           rolling_arm, wheel_radius, stop_moment_per_rate) -> np.ndarray:
        """The rolling-resistance moment on every drive wheel, (..., 2N, 3) world frame, N m,
        from MjData-shaped arrays with any leading batch dims (``rolling_arm`` C_rr r,
        ``wheel_radius`` and ``stop_moment_per_rate`` (2N,): this config's, or one per
        leading index, broadcastable).

        An external moment about the axle, from the floor, as real rolling resistance is
        (the contact patch's pressure sits ahead of the axle); a joint torque would be an
        internal brake that also twists the chassis. Its size is C_rr r F_n, F_n the wheel's
        load of the step before (``wheel_normal_forces_of``), its sign against the spin,
        faded below ``ROLLING_RESISTANCE_SPEED``. Applied explicitly, it could reverse a
        wheel's spin within one step: after a landing (loads 10-100x the static one) a
        wheel off the floor then chatters (v1: past 50 rad/s in the 10^6-step soak).
        Resistance only ever brings a wheel to rest, so the moment is capped at the one that
        stops it in this step (transport_v2).

        MuJoCo's own rolling friction (``condim`` 6) does not reproduce this drag: it
        inflates the wheels' normal force with the rolling speed (docs/env.md, "Rolling
        resistance")."""
        load = self.wheel_normal_forces_of(cfrc_ext).reshape(*cfrc_ext.shape[:-2], -1)
        rate = qvel[..., self._wheel_dof_flat]
        moment = -rolling_arm * load * np.tanh(rate * wheel_radius / ROLLING_RESISTANCE_SPEED)
        cap = stop_moment_per_rate * np.abs(rate)
        moment = np.minimum(np.maximum(moment, -cap), cap)
        return moment[..., None] * xaxis[..., self._wheel_joint_flat, :]

    def wheel_normal_forces(self) -> np.ndarray:
        """(N, 2) vertical force of the floor on each drive wheel (right, left), N, at the
        last forward computation (the step before, after ``mj_step``)."""
        return self.wheel_normal_forces_of(self.data.cfrc_ext)

    def wheel_normal_forces_of(self, cfrc_ext: np.ndarray) -> np.ndarray:
        """``wheel_normal_forces`` from a ``cfrc_ext`` array with any leading batch dims:
        (..., N, 2). A wheel's external force is its contacts' (the rolling moment applied
        to it is a pure moment), and its vertical part is the floor's normal force on a
        level floor (a wheel rubbing another robot pushes sideways)."""
        return cfrc_ext[..., self._wheel_body_flat, 5].reshape(*cfrc_ext.shape[:-2], self.n, 2)

    # ------------------------------------------------------------------ robots
    def proprioception(self) -> Proprioception:
        """Every robot's own measurements, each (N,); one gather of the core frames serves
        them all (this is the per-step path)."""
        d = self.data
        return self.proprioception_of(d.xmat, d.qpos, d.qvel)

    def proprioception_of(self, xmat: np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> Proprioception:
        """``proprioception`` read from arrays shaped like MjData's fields with any leading
        batch dims (``mujoco.batch`` binds them (K, ...)); each entry is then (..., N).
        numpy arrays or torch tensors (``transport_env.arrays``)."""
        r = xmat[..., self.core_body, :]
        heading = namespace(r).arctan2(r[..., 3], r[..., 0])
        v = qvel[..., self._root_lin_idx]
        w_local = qvel[..., self._root_ang_idx]
        forward = v[..., 0] * r[..., 0] + v[..., 1] * r[..., 3] + v[..., 2] * r[..., 6]
        yaw_rate = w_local[..., 0] * r[..., 6] + w_local[..., 1] * r[..., 7] + w_local[..., 2] * r[..., 8]
        return Proprioception(heading, yaw_rate, forward, qpos[..., self.arm_qpos], qvel[..., self.arm_dof],
                              uprightness=r[..., 8])

    def _core_xmat(self) -> np.ndarray:
        return self.data.xmat[self.core_body]

    def headings(self) -> np.ndarray:
        """Yaw theta of each core's x axis in the world frame, rad."""
        r = self._core_xmat()
        return np.arctan2(r[:, 3], r[:, 0])

    def uprightness(self) -> np.ndarray:
        """Cosine of each core's tilt from upright (1 = level)."""
        return self._core_xmat()[:, 8].copy()

    def core_positions(self) -> np.ndarray:
        """(N, 3) core origins in the world frame, m."""
        return self.data.xpos[self.core_body].copy()

    def arm_angles(self) -> np.ndarray:
        """phi, rad."""
        return self.data.qpos[self.arm_qpos].copy()

    def wheel_rates(self) -> np.ndarray:
        """(N, 2) wheel angular velocities (right, left), rad/s."""
        return self.data.qvel[self.wheel_dof].copy()

    # ------------------------------------------------------------------ payload
    def payload_com(self) -> np.ndarray:
        """World position of the payload's centre of mass, m."""
        return self.data.xipos[self.payload_body].copy()

    def payload_yaw(self) -> float:
        r = self.data.xmat[self.payload_body]
        return float(np.arctan2(r[3], r[0]))

    def payload_drop(self) -> float:
        """How far the payload's origin is below its start height, m (0 with no payload)."""
        if not self.grasp_enabled:
            return 0.0
        return float(self.payload_drop_of(self.data.xpos))

    def payload_drop_of(self, xpos: np.ndarray, initial_height=None) -> np.ndarray:
        """``payload_drop`` from an xpos array with any leading batch dims
        (``initial_height``: this config's grasp height, or one per leading index)."""
        xp = namespace(xpos)
        if not self.grasp_enabled:
            return xp.zeros(xpos.shape[:-2])
        start = self.payload_initial_height if initial_height is None else xp.asarray(initial_height)
        return start - xpos[..., self.payload_body, 2]

    def payload_angular_velocity(self) -> np.ndarray:
        """World-frame angular velocity of the payload, rad/s."""
        return self.payload_motion()[1]

    def payload_com_velocity(self) -> np.ndarray:
        """World-frame velocity of the payload's centre of mass, m/s."""
        return self.payload_motion()[0]

    def payload_motion(self) -> tuple[np.ndarray, np.ndarray]:
        """(CoM velocity, angular velocity) of the payload, world frame."""
        d = self.data
        return self.payload_motion_of(d.xmat, d.qvel, d.xpos, d.xipos)

    def payload_motion_of(self, xmat: np.ndarray, qvel: np.ndarray, xpos: np.ndarray,
                          xipos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``payload_motion`` from MjData-shaped arrays with any leading batch dims:
        ((..., 3), (..., 3)); numpy arrays or torch tensors."""
        xp = namespace(xmat)
        r = xmat[..., self.payload_body, :]
        dof = self.payload_dof
        w_local = qvel[..., dof + 3 : dof + 6]
        # R w_local and v + w x r written out: np.cross and small matmuls cost more than
        # the rest of a step's reward, and the same sums serve one team and a batch.
        w = xp.stack([r[..., 3 * i] * w_local[..., 0] + r[..., 3 * i + 1] * w_local[..., 1]
                      + r[..., 3 * i + 2] * w_local[..., 2] for i in range(3)], axis=-1)
        v = qvel[..., dof : dof + 3]
        arm = xipos[..., self.payload_body, :] - xpos[..., self.payload_body, :]
        v_com = xp.stack([
            v[..., 0] + w[..., 1] * arm[..., 2] - w[..., 2] * arm[..., 1],
            v[..., 1] + w[..., 2] * arm[..., 0] - w[..., 0] * arm[..., 2],
            v[..., 2] + w[..., 0] * arm[..., 1] - w[..., 1] * arm[..., 0],
        ], axis=-1)
        return v_com, w

    def grasp_forces(self) -> np.ndarray:
        """(N, 3) net constraint force of each grasp on the payload, world frame, N.

        The opposite of the arm's ``cfrc_ext`` (its force part): the arm touches nothing,
        so its external force is the sum of its grasp's two ``connect`` forces. The pair's
        couple (equal and opposite horizontal forces over ``GRASP_HINGE_SPAN``, the moment
        that keeps the payload level) cancels in the sum, which is the force the grasp
        transmits; the payload receives its opposite, so at rest the z components add up to
        the payload's weight. ``cfrc_ext`` is filled by ``mj_rnePostConstraint``, which the
        scene's ``CONSTRAINT_FORCE_SENSOR`` makes every step run; it equals the sum of the
        connects' ``efc_force`` rows to the last bit (``tests/test_carrying.py``)."""
        return self.grasp_forces_of(self.data.cfrc_ext)

    def payload_weight_share(self) -> float:
        """The payload's weight over N, N, at its mass now (a mass change edits it): the even
        share the grasp-force reward term scales by."""
        m = self.model
        return m.body_mass[self.payload_body] * -m.opt.gravity[2] / self.n

    def grasp_forces_of(self, cfrc_ext: np.ndarray) -> np.ndarray:
        """``grasp_forces`` from a ``cfrc_ext`` array with any leading batch dims: (..., N, 3)."""
        if not self.grasp_enabled:
            return np.zeros((*cfrc_ext.shape[:-2], self.n, 3))
        return -cfrc_ext[..., self.arm_body, 3:]

    def payload_floor_contact(self) -> bool:
        """Is the payload touching the floor now: does MuJoCo's collision, run on the current
        ``qpos`` (the end of the last step), find a contact between them?

        ``payload_floor_possible_of`` rules most states out in numpy first; the rest go to
        ``payload_floor_contact_at``. (``data.contact`` after ``mj_step`` would answer for
        the state before the last substep's integration, which the vector env cannot read.)"""
        if not self.grasp_enabled:
            return False
        qpos = self.data.qpos
        return bool(self.payload_floor_possible_of(qpos)) and self.payload_floor_contact_at(qpos)

    def payload_floor_possible_of(self, qpos: np.ndarray, extent: PayloadExtent | None = None) -> np.ndarray:
        """False where the payload cannot touch the floor, from qpos with any leading batch
        dims (True: maybe; ask ``payload_floor_contact_at``).

        A lower bound of the payload's lowest point: the body's height plus the lowest
        value of ``R[2] . p`` over points p with horizontal distance <= ``reach`` and
        height in [``low``, ``high``] (``extent``, default this model's), that is
        ``- |(R20, R21)| reach + min(R22 low, R22 high)``. The pose comes from the free
        joint's qpos, the state the collision check sees (MjData's ``xpos``/``xmat`` are a
        substep behind after ``mj_step``). NaN gives True. numpy arrays (with a numpy
        ``extent``) or torch tensors (with an ``extent`` of tensors)."""
        xp = namespace(qpos)
        e = self.payload_extent if extent is None else extent
        pose = qpos[..., self.payload_qpos + 2 : self.payload_qpos + 7]
        # One state: Python floats (1 us against 15 for NumPy scalars on the serial hot path).
        z0, w, x, y, z = pose.tolist() if pose.ndim == 1 else xp.moveaxis(pose, -1, 0)
        # The rotation's third row, written for an unnormalised quaternion (scaled by |q|^2);
        # min and hypot spelled with operators that serve floats and arrays alike.
        norm2 = w * w + x * x + y * y + z * z
        r20, r21 = 2.0 * (x * z - w * y), 2.0 * (y * z + w * x)
        r22 = w * w - x * x - y * y + z * z
        lo, hi = r22 * e.low, r22 * e.high
        lowest = z0 + (0.5 * (lo + hi - abs(lo - hi)) - (r20 * r20 + r21 * r21) ** 0.5 * e.reach) / norm2
        return xp.logical_not(lowest > e.floor_gap)

    def payload_floor_contact_at(self, qpos: np.ndarray) -> bool:
        """Does MuJoCo's collision (``mj_kinematics`` + ``mj_collision``) find a contact
        between the payload and the floor at ``qpos``? Run on a scratch ``MjData`` of this
        model, so the env's own data is untouched; the serial and the vector env both ask
        this, so they agree bit for bit."""
        m = self.model
        d = self._scratch
        if d is None:
            d = self._scratch = mujoco.MjData(m)
        d.qpos[:] = qpos
        mujoco.mj_kinematics(m, d)
        mujoco.mj_collision(m, d)
        if d.ncon == 0:
            return False
        g1, g2 = d.contact.geom1, d.contact.geom2
        hit = ((g1 == self.payload_geom) & (g2 == self.floor_geom)) | (
            (g2 == self.payload_geom) & (g1 == self.floor_geom))
        return bool(hit.any())

    def payload_tilt(self) -> float:
        """Angle of the payload's plane from horizontal, rad."""
        return math.acos(min(1.0, float(self.data.xmat[self.payload_body, 8])))

    def grasp_residuals(self) -> np.ndarray:
        """(N,) distance between each arm tip and its grasp point, m."""
        d = self.data
        return np.linalg.norm(d.site_xpos[self.grasp_site] - d.site_xpos[self.payload_site], axis=1)

    # ------------------------------------------------------------------ health
    def robot_contacts(self) -> list[tuple[int, int]]:
        """Pairs of robots whose geoms are in contact."""
        d = self.data
        pairs = set()
        for k in range(d.ncon):
            a, b = self.geom_robot[d.contact.geom1[k]], self.geom_robot[d.contact.geom2[k]]
            if a >= 0 and b >= 0 and a != b:
                pairs.add((min(a, b), max(a, b)))
        return sorted(pairs)

    def peak_speed_of(self, qvel: np.ndarray, wheel_radius=None) -> np.ndarray:
        """The largest ``|qvel|`` entry (..., nv) -> (...), in m/s or rad/s, each drive
        wheel's spin taken as its rim speed ``|omega| r`` (``wheel_radius``: this config's,
        or one per leading index); ``task.UNSTABLE_SPEED`` bounds it. A 3 cm wheel under a
        robot pirouetting about its grasp spins at 50 rad/s (1.5 m/s at the rim) through its
        floor contact: motion, not a blow-up."""
        xp = namespace(qvel)
        radius = self.config.robot.wheel_radius if wheel_radius is None else xp.asarray(wheel_radius)
        speed = xp.abs(qvel)
        rims = amax(speed[..., self._wheel_dof_flat], axis=-1) * radius
        return xp.maximum(amax(speed[..., self._not_wheel_dof], axis=-1), rims)

    def is_finite(self) -> bool:
        d = self.data
        # A sum is non-finite iff some entry is (or it overflows, which is a blow-up too).
        return math.isfinite(d.qpos.sum()) and math.isfinite(d.qvel.sum())

    def warning_count(self, warning: mujoco.mjtWarning) -> int:
        return int(self.data.warning[warning].number)
