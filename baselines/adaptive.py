"""The paper's decentralized adaptive controller (eqs. 20, 27, 28): the reference policy.

Locality. Each robot runs its own copy from its own observation only: heading relative to
the target direction (cos/sin), yaw rate, forward speed, arm angle, arm rate and target
speed, read by name through ``OBS_INDEX``. It knows its own geometry (wheel radius, half
track, arm length), its motor limits and a nominal guess of its own masses (``RobotSpec``),
used only for ``Theta_hat(0)``, the adaptation-gain scaling and the parameter bounds. It
never sees the payload, N, the other robots or ``env.state()``; it keeps its own
``Theta_hat_i``, its role and its own clock (steps since its first ``act``, or since it
last saw the target change: ``replan`` below). ``act``
evaluates all robots in one batch, row-wise: robot i's action depends only on robot i's
observation and state (``tests/test_adaptive.py`` checks this).

Per robot and control step (``dt = control_dt``), ``theta`` the heading relative to the
target direction, ``l`` the arm length, ``v`` the target speed:

1. Manifold (eq. 20): ``s = q_dot - q_dot_r`` with
   ``q_dot_r = [v cos(theta + phi) / cos(phi), -sigma v sin(theta) / (l cos(phi)), 0]``;
   ``q_ddot_r`` is its analytic time derivative using the measured ``theta_dot``,
   ``phi_dot``. ``sigma = +1`` for pushers, ``-1`` for pullers (backward manoeuvre).
2. Control (eq. 27): ``tau = -K s + Y Theta_hat`` (``+ y0`` for the paper's P = 3
   parameterisation), motor torques ``tau* = T^T tau`` (docs/design.md trap 1: the paper's
   ``T^{-1}`` is dimensionally wrong), normalised by the motor limits, clipped to [-1, 1].
3. Adaptation (eq. 28): ``Theta_hat += -Gamma Y^T s dt`` (explicit Euler at ``dt``), with
   ``Gamma`` scaled per parameter (``baselines.gains``).

Backward manoeuvre (footnote 1; docs/design.md trap 4). A robot whose first observed
``|theta| > pi/2`` is a *puller*, the others *pushers*; chosen at the first ``act`` after
``reset`` and again whenever the robot sees its target change (``replan``).

* ``backward="stabilised"`` (default). A puller drives backward: desired speed ``-v``,
  desired heading ``theta - pi``. Its speed reference ``(-v) cos(theta - pi + phi) /
  cos(phi)`` equals ``v cos(theta + phi) / cos(phi)``: the arm-direction component of the
  grasp point's velocity must equal the payload's whatever the robot does, so the xi
  reference stays the kinematically consistent one. Its heading reference is
  ``-(v / (l cos(phi))) sin(theta - pi)`` with the positive gain ``v / (l cos(phi))``
  (``sigma = -1``), which makes ``theta = pi`` the stable equilibrium of eq. (23) instead
  of ``theta = 0``. At ``theta = pi`` both references agree with the consistent ones
  (``theta_dot_r = 0``, ``xi_dot_r = -v``): the paper's steady state, pullers at
  180 deg from the target direction, moving at ``-v``. During the turn the puller's heading reference is
  not consistent with a translating payload (Prop. IV.2 and Theorem V.3 do not cover that
  transient): the arm absorbs the difference, by about ``1 + v_payload / v`` times the
  heading change. A puller that starts far from ``pi`` therefore needs a large arm swing
  and may reach its joint limit, where the manifold is unreachable (docs/design.md trap 6,
  failure mode "arm at limit").
* ``backward="literal"``. The footnote read literally: ``v -> -v`` and ``theta -> theta -
  pi`` substituted in eq. (20). The two sign changes cancel, the reference is eq. (20)
  for everyone (``sigma = +1``), and there are no pullers. ``theta = pi`` is an unstable
  equilibrium: a robot that starts facing away swings round its grasp point (a pushed
  trailer) until it faces the target.
* ``roles="arm_aware"`` (default since transport_v1; ``"paper"`` before): a robot with
  ``|theta| > pi/2`` becomes a puller only if its arm can absorb the turn, i.e. ``phi0 -+
  ratio * (pi - |theta0|)`` stays inside the arm range less a margin; otherwise it is a
  pusher. ``"paper"`` makes every robot facing away a puller. It keeps arms further from
  their limits; on v1's hinge grasp the paper rule left arms on their stops in more
  ``robust`` episodes (CHANGELOG.md, transport_v1).

Additions to the paper's law, each a documented switch (defaults in brackets; what each
is worth, measured, is in docs/controller.md):

* ``ramp_s`` [3.0]: the speed reference ramps from 0 to ``v`` (smoothstep, its
  derivative is in ``q_ddot_r``) over the robot's own first ``ramp_s`` seconds, while a
  puller's heading reference uses the full ``v`` from the start, so that pullers turn
  before the payload gets going (the arm swing above shrinks towards ``1 x`` the turn).
  ``0`` is the paper's step in ``v``.
* ``friction`` ["measured"]: the friction columns of ``Y`` use the measured ``q_dot``,
  as eq. (26) writes ``N(q, q_dot)``. ``"reference"`` uses ``q_dot_r`` (Slotine-Li),
  which adds ``-s^T N s`` of damping and turns a wrong friction estimate into a bias
  instead of a feedback.
* ``bounds`` [(0.1, 10)]: parameter projection, ``Theta_hat`` clipped to ``[0.1, 10] x``
  nominal (with diagonal ``Gamma`` and the true ``Theta`` inside the box, this projection
  keeps ``V_dot <= -s^T K s``); ``None`` is the pure eq. (28).
* ``freeze_margin_deg`` [3.0] and ``freeze_on_saturation`` [True]: adaptation pauses for
  a robot whose arm is within the margin of its limit or whose motors saturate. There the
  manifold is unreachable (and eq. 27 is not what the motors apply), and eq. (28) would
  integrate ``s`` without bound. A heuristic anti-windup, outside the Lyapunov argument.
* ``replan`` ["restart"] and ``replan_threshold_deg`` [10]: what a robot does when the
  target changes under it (a new leg of a schedule). It notices the change in its own
  observation: the target speed moves, or its heading relative to the target departs by
  more than the threshold, for 3 steps running, from a filtered estimate that its own
  yaw rate carries along. At the ``noisy`` scenario's 1 deg heading noise 10 deg is 10
  sigma; the detector stays quiet at 3 times that noise (``tests/test_adaptive.py``), and
  a sensor noisier than about 3 deg would need a higher threshold. ``"roles"`` chooses
  pusher/puller again by the rule above from the new relative heading; ``"restart"`` also
  restarts its clock, so the speed ramp and the pullers' early turn replay as at the
  start: the payload slows while the pullers come round, then speeds up along the new
  leg. ``Theta_hat``
  is kept: the robot and its share of the load have not changed. ``"off"`` keeps the
  roles of t = 0 (the paper, which treats one straight segment). On ``waypoints``
  (60 deg turns) roles fixed at t = 0 left arms on their stops after a turn.
* ``adapt=False`` or a zero ``adaptation_rate``/``adaptation_gain``: fixed parameters (the "fixed-gain"
  baseline).
"""

from __future__ import annotations

import math

import numpy as np

from baselines.dynamics import RobotParams, make_parameterisation, transform
from baselines.gains import DEFAULT_GAINS, GAIN_PRESETS, Gains
from transport_env.config import EVENT_TIME_TOLERANCE_S
from transport_env.errors import ConfigError, check_choice, check_positive, check_range
from transport_env.observation import OBS_INDEX
from transport_env.robot import RobotSpec

BACKWARD_MODES = ("stabilised", "literal")
FRICTION_MODES = ("measured", "reference")
ROLE_RULES = ("paper", "arm_aware")
REPLAN_MODES = ("off", "roles", "restart")
_GAIN_FIELDS = ("K", "adaptation_gain", "adaptation_rate", "parameterisation", "initial_factor")
_GAIN_ALIASES = {"Gamma": "adaptation_gain", "gamma": "adaptation_rate"}
"""The names these ``Gains`` fields had before, still accepted by ``for_env``."""

_I = OBS_INDEX
_Q_DOT_COLUMNS = np.array([_I["forward_speed"], _I["yaw_rate"], _I["arm_rate"]])
"""Observation columns of ``q_dot = [xi_dot, theta_dot, phi_dot]``."""


# The hot path's scalar operands are 0-d arrays, of the same values: numpy 2 takes a slower
# path for a Python number operand (NEP 50's weak scalars), about 0.2 us a call at these
# sizes, and one team's step makes dozens of calls. For the same reason it asks
# np.count_nonzero, not .any() or .all(), which cost 0.8 us against 0.2.
_ZERO, _ONE, _MINUS_ONE = np.array(0.0), np.array(1.0), np.array(-1.0)
_TAU = np.array(math.tau)
_SMALLEST_POSITIVE = np.array(np.finfo(float).smallest_subnormal)
_ONE_STEP = np.array(1, dtype=np.int64)
_SPEED_CHANGE = np.array(1e-6)
"""A target speed change, m/s, that counts as a new leg."""

REPLAN_PERSIST_STEPS = 3
"""Steps a heading disagreement must last to count as a new leg (30 ms at 100 Hz)."""
REPLAN_FILTER_GAIN = 0.2
"""Weight of each new heading sample in the filtered estimate the detector compares with."""
_FILTER_GAIN = np.array(REPLAN_FILTER_GAIN)  # as an operand (the 0-d arrays above)


def _relative_heading(obs: np.ndarray) -> np.ndarray:
    """(M,) heading relative to the target from (M, 7) observations."""
    return np.arctan2(obs[:, _I["sin_heading"]], obs[:, _I["cos_heading"]])


def _remainder(x: np.ndarray) -> np.ndarray:
    """``math.remainder(x, tau)`` elementwise: x wrapped to [-pi, pi], ties to even."""
    return x - _TAU * np.rint(x / _TAU)


class AdaptiveController:
    """Decentralized adaptive controller; implements ``transport_env.Policy``.

    Args:
        spec: the robot design (geometry, motor limits, nominal masses).
        control_dt: control period, s; eq. (28) is integrated at this step.
        gains: a ``Gains`` set (default ``DEFAULT_GAINS``).
        backward: ``"stabilised"`` or ``"literal"`` (module docstring).
        initial_estimate: ``Theta_hat(0)`` (length P); default
            ``gains.initial_factor * nominal``.
        nominal: the nominal ``RobotParams`` (default: from ``spec``).
        adapt: False freezes ``Theta_hat`` (same as zero adaptation gains).
        friction, bounds, freeze_margin_deg, freeze_on_saturation, ramp_s, roles,
        arm_budget_ratio, arm_budget_margin_deg, replan, replan_threshold_deg: see the
        module docstring.

    The settings hold for the controller's life (the hot path keeps constants derived
    from them): for other settings, build another controller.

    Attributes:
        last: per agent, the last step's ``s``, ``tau`` (q coordinates), ``q_dot_r`` and
            ``q_ddot_r``, for logging.
    """

    def __init__(self, spec: RobotSpec, control_dt: float, gains: Gains | None = None,
                 backward: str = "stabilised", initial_estimate=None, nominal: RobotParams | None = None,
                 adapt: bool = True, friction: str = "measured", bounds=(0.1, 10.0),
                 freeze_margin_deg: float | None = 3.0, freeze_on_saturation: bool = True,
                 ramp_s: float = 3.0, roles: str = "arm_aware", arm_budget_ratio: float = 1.25,
                 arm_budget_margin_deg: float = 10.0, replan: str = "restart",
                 replan_threshold_deg: float = 10.0, adapt_until_s: float | None = None):
        check_choice("backward", backward, BACKWARD_MODES)
        check_choice("friction", friction, FRICTION_MODES)
        check_choice("roles", roles, ROLE_RULES)
        check_choice("replan", replan, REPLAN_MODES)
        check_positive("replan_threshold_deg", replan_threshold_deg)
        check_positive("control_dt", control_dt)
        check_range("ramp_s", ramp_s, 0.0, math.inf)
        # Both margins count down from the arm's limit; past it their rule would hold always.
        arm_limit_deg = math.degrees(spec.arm_limit)
        if freeze_margin_deg is not None:
            check_range("freeze_margin_deg (deg, or None)", freeze_margin_deg, 0.0, arm_limit_deg)
        check_positive("arm_budget_ratio", arm_budget_ratio)
        check_range("arm_budget_margin_deg", arm_budget_margin_deg, 0.0, arm_limit_deg)
        if adapt_until_s is not None:
            check_range("adapt_until_s (s, or None)", adapt_until_s, 0.0, math.inf)
        self.adapt_until_s = None if adapt_until_s is None else float(adapt_until_s)
        self.spec = spec
        self.dt = float(control_dt)
        self.gains = gains or DEFAULT_GAINS
        self.backward = backward
        self.friction = friction
        self.roles = roles
        self.ramp_s = float(ramp_s)
        self.replan = replan
        self.replan_threshold = math.radians(replan_threshold_deg)
        self._replan_threshold = np.array(self.replan_threshold)
        self.params = nominal or RobotParams.from_spec(spec)
        self.param = make_parameterisation(self.gains.parameterisation, self.params)
        p = self.param.size
        nominal_params = self.param.nominal()
        self.initial_estimate = (np.asarray(initial_estimate, dtype=float) if initial_estimate is not None
                                 else self.gains.initial_factor * nominal_params)
        if self.initial_estimate.shape != (p,):
            raise ConfigError(f"initial_estimate must have {p} entries ({', '.join(self.param.names)})")
        if not np.isfinite(self.initial_estimate).all():
            raise ConfigError(f"initial_estimate must be finite, got {self.initial_estimate.tolist()}")
        self.K = np.asarray(self.gains.K, dtype=float)
        if self.gains.adaptation_gain is not None:
            gain = np.broadcast_to(np.asarray(self.gains.adaptation_gain, dtype=float), (p,)).copy()
        else:
            rate = np.broadcast_to(np.asarray(self.gains.adaptation_rate, dtype=float), (p,))
            gain = rate * nominal_params**2
        self.adaptation_gain = gain if adapt else np.zeros(p)
        self.bounds = None
        if bounds is not None:
            lo, hi = (float(b) for b in bounds)
            if not 0 <= lo < 1 < hi:
                raise ConfigError(f"bounds must be (lo, hi) with 0 <= lo < 1 < hi, got {bounds!r}")
            ends = np.stack([lo * nominal_params, hi * nominal_params])
            self.bounds = (ends.min(axis=0), ends.max(axis=0))
        self.freeze_limit = (None if freeze_margin_deg is None
                             else spec.arm_limit - math.radians(freeze_margin_deg))
        self.freeze_on_saturation = bool(freeze_on_saturation)
        self.arm_budget_ratio = float(arm_budget_ratio)
        self.arm_budget_limit = spec.arm_limit - math.radians(arm_budget_margin_deg)
        limits = np.array([spec.wheel_torque_limit, spec.wheel_torque_limit, spec.arm_torque_limit])
        # tau* = T^T tau is tau @ T for rows of tau; dividing T's columns by the limits
        # folds the normalisation into the same product.
        self._normalised_motor_map = transform(spec.wheel_radius, spec.half_track) / limits
        self._dt, self._half_dt = np.array(self.dt), np.array(0.5 * self.dt)
        self._l = np.array(spec.arm_length)
        self._freeze_limit = None if self.freeze_limit is None else np.array(self.freeze_limit)
        # Every robot's state is a row of these arrays (``_rows``: agent -> row), so one
        # set of numpy operations serves all robots, of one team or of many copies.
        self._rows: dict[str, int] = {}
        self._estimate = np.zeros((0, p))
        self._sigma = np.zeros(0)  # +1 pusher, -1 puller
        self._steps = np.zeros(0, dtype=np.int64)  # since the first act or the last restart
        self._age = np.zeros(0, dtype=np.int64)  # since the first act, for adapt_until_s
        self._previous = np.zeros((0, len(OBS_INDEX)))
        self._heading_est = np.zeros(0)  # filtered heading relative to the target
        self._jump_steps = np.zeros(0, dtype=np.int64)  # consecutive steps the heading disagreed
        self._known = np.zeros(0, dtype=bool)
        self._all_known = True  # self._known.all(), kept so that a step need not check it
        self._last_agents: list[str] = []
        self._last_rows: slice | np.ndarray = slice(0, 0)  # the rows of _last_agents
        self._last_log: dict[str, np.ndarray] = {}

    @classmethod
    def for_env(cls, env, gains: Gains | str | None = None, **kwargs) -> AdaptiveController:
        """Build from ``env.config.robot`` and ``env.config.control_dt``, nothing else.

        ``gains``: a ``Gains``, or a preset name from ``baselines.gains.GAIN_PRESETS``
        (``"default"``, ``"paper"``, ``"fixed"``). ``kwargs`` are constructor arguments or
        ``Gains`` fields (``K``, ``adaptation_rate``, ``adaptation_gain``,
        ``parameterisation``, ``initial_factor``; ``gamma`` and ``Gamma`` are accepted as
        their former names) that override ``gains``. The target speed is read from each
        observation at run time.
        """
        if isinstance(gains, str):
            if gains not in GAIN_PRESETS:
                raise ConfigError(f"unknown gain preset {gains!r}; known: {sorted(GAIN_PRESETS)}")
            gains = GAIN_PRESETS[gains]
        for old, new in _GAIN_ALIASES.items():
            if old in kwargs:
                kwargs[new] = kwargs.pop(old)
        changes = {k: kwargs.pop(k) for k in list(kwargs) if k in _GAIN_FIELDS}
        gains = gains or DEFAULT_GAINS
        if changes:
            if "adaptation_gain" in changes and "adaptation_rate" not in changes:
                changes["adaptation_rate"] = None
            if "adaptation_rate" in changes and "adaptation_gain" not in changes:
                changes["adaptation_gain"] = None
            gains = gains.replace(**changes)
        return cls(env.config.robot, env.config.control_dt, gains=gains, **kwargs)

    # ------------------------------------------------------------------ Policy
    def reset(self, seed: int | None = None) -> None:
        """Forget every robot's estimate, role and clock (the controller is deterministic)."""
        self._rows.clear()
        self._resize(0)
        self._last_agents = []
        self._last_rows = slice(0, 0)
        self._last_log = {}

    def act(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        agents = list(observations)
        if not agents:
            return {}
        if agents != self._last_agents:
            rows = self._rows
            for a in agents:
                if a not in rows:
                    rows[a] = len(rows)
            if len(rows) > len(self._known):
                self._resize(len(rows))
            index = [rows[a] for a in agents]
            # A team acting in its usual order is rows 0 .. M-1: a slice, so that the state
            # arrays are read as views and written without a gather.
            self._last_rows = slice(0, len(index)) if index == list(range(len(index))) else np.array(index)
            self._last_agents = agents
        obs = np.array(list(observations.values()), dtype=float)
        u = self.act_rows(obs, self._last_rows)
        return dict(zip(agents, u.astype(np.float32), strict=False))  # a row per agent: no check needed

    def act_rows(self, obs: np.ndarray, rows: np.ndarray | slice | None = None) -> np.ndarray:
        """Actions (M, 3) for the robots in ``rows`` (an index array or slice; default:
        rows 0 .. M-1) from their observations (M, 7): the array form of ``act``, for a
        batch of robots of many copies (``transport_env.vector``). A row seen for the
        first time (or again after ``forget``) starts as at ``reset``.

        Every row is a robot of this controller's ``spec`` and ``control_dt``: the motor
        map, the arm length, the limits and the step are the controller's, not the row's.
        Copies whose configs differ in ``robot`` or ``control_dt`` need a controller each."""
        obs = np.asarray(obs, dtype=float)
        if rows is None:
            if len(obs) > len(self._known):
                self._resize(len(obs))
            rows = slice(0, len(obs))
        old, o = rows, obs
        if not self._all_known and not (known := self._known[rows]).all():
            known = known.copy()  # a view when rows is a slice; the fresh rows are marked below
            index = np.arange(len(self._known))[rows]
            fresh, o = index[~known], obs[~known]
            self._estimate[fresh] = self.initial_estimate
            self._sigma[fresh] = self._role_sign(o)
            self._steps[fresh] = 0
            self._age[fresh] = 0
            self._heading_est[fresh] = _relative_heading(o)
            self._jump_steps[fresh] = 0
            self._known[fresh] = True
            self._all_known = bool(self._known.all())
            old, o = index[known], obs[known]
        if self.replan != "off" and len(o):
            moved = self._target_moved(old, o)
            if moved is not None:
                moved_rows = np.arange(len(self._known))[old][moved]
                self._sigma[moved_rows] = self._role_sign(o[moved])
                if self.replan == "restart":
                    self._steps[moved_rows] = 0
        self._previous[rows] = obs
        u, estimate, log = self._step(obs, self._sigma[rows], self._estimate[rows],
                                       self._steps[rows] * self._dt, self._age[rows])
        self._estimate[rows] = estimate
        self._steps[rows] += _ONE_STEP
        if self.adapt_until_s is not None:  # the only reader of the age
            self._age[rows] += _ONE_STEP
        self._last_log = log
        return u

    def forget(self, rows: np.ndarray) -> None:
        """Start the robots in ``rows`` afresh at their next ``act_rows`` (a copy's new episode)."""
        self._known[rows] = False
        self._all_known = bool(self._known.all())

    def _resize(self, m: int) -> None:
        def grown(a: np.ndarray) -> np.ndarray:
            out = np.zeros((m, *a.shape[1:]), dtype=a.dtype)
            keep = min(m, len(a))
            out[:keep] = a[:keep]
            return out

        for name in ("_estimate", "_sigma", "_steps", "_age", "_previous", "_heading_est", "_jump_steps",
                     "_known"):
            setattr(self, name, grown(getattr(self, name)))
        self._all_known = bool(self._known.all())

    # ------------------------------------------------------------------ inspection
    def estimate(self, agent: str) -> np.ndarray:
        """The current estimate of ``agent`` (order ``parameter_names``)."""
        return self._estimate[self._rows[agent]].copy()

    def role(self, agent: str) -> str:
        """``"pusher"`` or ``"puller"`` (chosen at the first ``act`` after ``reset``, and again
        at each target change the robot detects when ``replan`` is not ``"off"``)."""
        return "puller" if self._sigma[self._rows[agent]] < 0 else "pusher"

    @property
    def last(self) -> dict[str, dict[str, np.ndarray]]:
        """Per agent of the last ``act``: its ``s``, ``tau`` (q coordinates), ``q_dot_r`` and
        ``q_ddot_r``, for logging."""
        return {a: {name: value[k] for name, value in self._last_log.items()}
                for k, a in enumerate(self._last_agents)}

    @property
    def parameter_names(self) -> tuple[str, ...]:
        return self.param.names

    def diagnostics(self) -> dict[str, np.ndarray]:
        """The last step's manifold errors, one entry per robot in ``act`` order (the
        evaluation harness records these for the paper's Fig. 5)."""
        s = self._last_log["s"]
        return {"s_xi": s[:, 0], "s_theta": s[:, 1], "s_phi": s[:, 2]}

    # ------------------------------------------------------------------ internals
    def _target_moved(self, rows: np.ndarray, now: np.ndarray) -> np.ndarray | None:
        """Has the target changed under each robot? Tracks a filtered estimate of its
        heading relative to the target, propagated by its own yaw rate; a new leg is a
        target speed that moved, or a disagreement beyond the threshold that persists
        for ``REPLAN_PERSIST_STEPS`` steps (a noise spike lasts one sample). (M,) bool, or
        None where no robot's target moved (most steps)."""
        before = self._previous[rows]
        speed_moved = np.abs(now[:, _I["target_speed"]] - before[:, _I["target_speed"]]) > _SPEED_CHANGE
        # (a + b) (dt / 2) is 0.5 (a + b) dt to the bit (halving is exact), one product fewer.
        turned = (now[:, _I["yaw_rate"]] + before[:, _I["yaw_rate"]]) * self._half_dt
        predicted = self._heading_est[rows] + turned
        heading = _relative_heading(now)
        innovation = _remainder(heading - predicted)
        within = np.abs(innovation) <= self._replan_threshold
        if np.count_nonzero(within) == len(within):
            # Most steps: every robot agrees, and this is ``_outliers`` to the bit.
            estimate, jumps, moved = predicted + _FILTER_GAIN * innovation, 0, speed_moved
        else:
            estimate, jumps, moved = self._outliers(rows, within, predicted, innovation, speed_moved)
        any_moved = np.count_nonzero(moved)
        if any_moved:
            estimate, jumps = np.where(moved, heading, estimate), np.where(moved, 0, jumps)
        self._heading_est[rows] = estimate
        self._jump_steps[rows] = jumps
        return moved if any_moved else None

    def _outliers(self, rows, within, predicted, innovation, speed_moved):
        """``_target_moved``'s update where some robot disagrees: ``(estimate, jumps, moved)``."""
        jumps = np.where(within, 0, self._jump_steps[rows] + 1)
        # An outlier does not move the estimate.
        estimate = np.where(within, predicted + _FILTER_GAIN * innovation, predicted)
        moved = speed_moved | (jumps >= REPLAN_PERSIST_STEPS)  # jumps > 0 only where not within
        return estimate, jumps, moved

    def _role_sign(self, obs: np.ndarray) -> np.ndarray:
        """(M,) +1 pusher, -1 puller, from each robot's first observation (module docstring)."""
        c, s = obs[:, _I["cos_heading"]], obs[:, _I["sin_heading"]]
        if self.backward == "literal":
            return np.ones(len(obs))
        puller = c < 0.0  # |theta| > pi/2
        if self.roles == "arm_aware":
            theta = np.arctan2(s, c)
            turn = np.pi - np.abs(theta)  # heading change to reach +-pi
            phi_end = obs[:, _I["arm_angle"]] - np.copysign(self.arm_budget_ratio * turn, theta)
            puller &= ~(np.abs(phi_end) > self.arm_budget_limit)
        return np.where(puller, -1.0, 1.0)

    def references(self, obs: np.ndarray, sigma: np.ndarray, elapsed: np.ndarray | None = None):
        """``(phi, q_dot, q_dot_r, q_ddot_r)`` for a batch of observations ``(n, 7)``.

        ``sigma``: +1 pusher, -1 puller. ``elapsed``: each robot's own time since its
        first ``act`` (for the speed ramp; None means no ramp). Computed in float64.
        """
        obs = np.asarray(obs, dtype=float)
        if elapsed is not None:
            elapsed = np.asarray(elapsed, dtype=float)
        c_th, s_th = obs[:, _I["cos_heading"]], obs[:, _I["sin_heading"]]
        # float32 observations: renormalise. Every positive float is at least the smallest
        # subnormal, so only a zero norm changes, to a positive one that 0 divides to 0 (a
        # NaN norm stays NaN, and so do that robot's references).
        norm = np.maximum(np.hypot(c_th, s_th), _SMALLEST_POSITIVE)
        c_th, s_th = c_th / norm, s_th / norm
        q_dot = obs.take(_Q_DOT_COLUMNS, axis=1)
        th_d, ph_d = obs[:, _I["yaw_rate"]], obs[:, _I["arm_rate"]]
        phi = obs[:, _I["arm_angle"]]
        v_full = obs[:, _I["target_speed"]]
        # Past the ramp (most steps) v is v_full and v_dot 0, the values the ramp gives
        # there, and a puller's heading reference uses them as they are.
        v = v_h = v_full
        ramping = bool(self.ramp_s > 0 and elapsed is not None and elapsed.size
                       and (first := elapsed.min()) < self.ramp_s)
        if ramping:
            if first == elapsed.max():  # one clock for all (a team that started together):
                x = min(max(float(first) / self.ramp_s, 0.0), 1.0)  # a float, and fewer array operations
            else:
                x = np.minimum(np.maximum(elapsed / self.ramp_s, 0.0), 1.0)
            v = v_h = v_full * (x * x * (3 - 2 * x))  # smoothstep (of a float x: one array product)
            v_dot = v_h_dot = v_full * (6 * x * (1 - x) / self.ramp_s)  # 0 from x = 1 on
            puller = sigma < _ZERO
            if np.count_nonzero(puller):
                v_h = np.where(puller, v_full, v)  # pullers turn at the full-speed rate at once
                v_h_dot = np.where(puller, _ZERO, v_dot)
        c_ph, s_ph = np.cos(phi), np.sin(phi)
        inv = _ONE / c_ph
        c_thph = c_th * c_ph - s_th * s_ph  # cos(theta + phi)
        s_thph = s_th * c_ph + c_th * s_ph  # sin(theta + phi)
        A = c_thph * inv  # cos(theta + phi) / cos(phi)
        B = s_th * inv  # sin(theta) / cos(phi)
        A_dot = (-s_thph * (th_d + ph_d) + A * s_ph * ph_d) * inv
        B_dot = (c_th * th_d + B * s_ph * ph_d) * inv
        q_dot_r = np.zeros((len(obs), 3))
        q_ddot_r = np.zeros((len(obs), 3))
        q_dot_r[:, 0] = v * A
        minus_sigma = -sigma
        q_dot_r[:, 1] = minus_sigma * v_h * B / self._l
        speed_rate, turn_rate = v * A_dot, v_h * B_dot
        if ramping:  # the ramp's own rate; past it that term is 0 (only a zero's sign differs)
            speed_rate, turn_rate = speed_rate + v_dot * A, turn_rate + v_h_dot * B
        q_ddot_r[:, 0] = speed_rate
        q_ddot_r[:, 1] = minus_sigma * turn_rate / self._l
        return phi, q_dot, q_dot_r, q_ddot_r

    def _step(self, obs, sigma, estimate, elapsed, age):
        phi, q_dot, q_dot_r, q_ddot_r = self.references(obs, sigma, elapsed)
        s = q_dot - q_dot_r
        q_f = q_dot if self.friction == "measured" else q_dot_r
        Y, y0 = self.param.regressor(phi, q_dot, q_dot_r, q_ddot_r, q_f)
        # Stacked matmuls, not einsum: the same sums (in another order) at less dispatch.
        tau = np.matmul(Y, estimate[:, :, None])[:, :, 0] - self.K * s
        if self.param.has_offset:
            tau = tau + y0
        # Motor torques over their limits. A stack of (1, 3) @ (3, 3) products, not one
        # (M, 3) @ (3, 3): BLAS rounds a row of the latter differently with M, and a
        # robot's action must not depend on who else is in the batch, to the bit.
        demand = np.matmul(tau[:, None, :], self._normalised_motor_map)[:, 0, :]
        # np.minimum/np.maximum: np.clip's dispatch costs more than the arithmetic here.
        u = np.minimum(np.maximum(demand, _MINUS_ONE), _ONE)
        # eq. (28): Theta_hat_dot = -descent, with descent = Gamma Y^T s.
        descent = self.adaptation_gain * np.matmul(s[:, None, :], Y)[:, 0, :]
        frozen = (np.zeros(len(s), dtype=bool) if self._freeze_limit is None
                  else np.abs(phi) > self._freeze_limit)
        if self.adapt_until_s is not None:
            frozen |= age * self.dt >= self.adapt_until_s - EVENT_TIME_TOLERANCE_S
        if self.freeze_on_saturation:
            saturated = np.abs(demand) >= _ONE
            if np.count_nonzero(saturated):  # rarely: .any(axis=1) costs more than this test
                frozen |= saturated.any(axis=1)
        if np.count_nonzero(frozen):
            descent[frozen] = 0.0
        estimate = estimate - self._dt * descent
        if self.bounds is not None:
            estimate = np.minimum(np.maximum(estimate, self.bounds[0]), self.bounds[1])
        log = {"s": s, "tau": tau, "q_dot_r": q_dot_r, "q_ddot_r": q_ddot_r}
        return u, estimate, log


class FixedGainController(AdaptiveController):
    """The manifold controller with adaptation off and the exact nominal parameters
    (``baselines.gains.FIXED_GAINS``): what a fixed model-based law achieves. The
    ``"no-adapt"`` preset of ``AdaptiveController`` is the other ablation, the default
    1.5 x wrong estimate held fixed."""

    @classmethod
    def for_env(cls, env, gains=None, **kwargs) -> FixedGainController:
        # Not adapting is what it is: another preset (``fixed-gain:paper``) would adapt.
        if isinstance(gains, str) and gains != "fixed":
            raise ConfigError(f"fixed-gain takes no preset (its gains are the 'fixed' preset), "
                              f"got {gains!r}; adaptive:PRESET runs another preset")
        controller = super().for_env(env, gains or "fixed", **kwargs)
        if controller.adaptation_gain.any():
            raise ConfigError(f"fixed-gain does not adapt: its adaptation gain must be 0, got "
                              f"{controller.adaptation_gain.tolist()}")
        return controller


CALIBRATION_S = 20.0
"""Default adaptation time of ``CalibratedFixedController``: past every layout's
convergence on the stress scenarios (median 3 s), before their events at 20-30 s."""


class CalibratedFixedController(AdaptiveController):
    """The adaptive controller that stops adapting after ``adapt_until_s`` seconds and
    holds its estimate from then on: a fixed law calibrated on the task as it was, the
    way a controller is tuned on the bench and then deployed. Unlike ``fixed-gain`` it
    has absorbed whatever the nominal model leaves out (rolling resistance, the
    robot's share of the load) by the time it freezes. Policy spec
    ``calibrated[:SECONDS]``."""

    @classmethod
    def for_env(cls, env, adapt_until_s: float | str | None = None, **kwargs) -> CalibratedFixedController:
        try:
            seconds = CALIBRATION_S if adapt_until_s is None else float(adapt_until_s)
        except ValueError:
            raise ConfigError(f"calibrated:SECONDS needs a number of seconds, "
                              f"got {adapt_until_s!r}") from None
        check_range("calibrated:SECONDS", seconds, 0.0, math.inf)
        return super().for_env(env, adapt_until_s=seconds, **kwargs)
