"""One N's K transport copies stepped in lockstep on ``mujoco.batch``: ``TransportBatch``.

``TransportBatch`` runs K copies of one N on ``mujoco.batch.Batch``es (one per MjData
layout; a fixed scenario has one) and speaks arrays: observations (K, N, 7), actions
(K, N, 3), rewards, terminations and truncations (K,). ``transport_env.vector`` groups
batches of several N behind Gymnasium's ``VectorEnv``; ``transport_env.warp_backend.WarpBatch``
is a ``TransportBatch`` whose physics runs on MuJoCo Warp.

Same physics, same task. Each copy keeps a ``TransportEnv`` as its *shell*: its config,
its compiled model (the batch runs copy k on shell k's model through
``Batch.set_models``), its seeded generator, and its ``reset``, which draws the layout
and makes the first observation exactly as the serial env does. The physics state is
then copied into the copy's row of the batch. A step reads the batch's bound fields
and computes observations, rewards, terminations and events with the functions the
serial env calls (``TransportPhysics.proprioception_of``/``payload_motion_of``,
``observation.build_observations``, ``task.reward_terms``, ``task.termination_code``),
on arrays with a leading copy axis: no Python loop over copies or robots, except over
the copies that ended (their resets), that carry sensor noise (one draw each from their
own generator, so that each copy's stream is the serial env's), whose payload mass
changes this step, or whose payload the floor-contact pre-filter
(``TransportPhysics.payload_floor_possible_of``) cannot rule off the floor: those run
MuJoCo's collision on their row's qpos in their shell (``payload_floor_contact_at``),
the serial env's own test. ``tests/test_vector.py`` holds trajectories bit-identical to the
serial env's, and observations and rewards within 1e-12.

Autoreset: Gymnasium's *same-step* mode (``AutoresetMode.SAME_STEP``). The step that
ends a copy's episode returns the reward, ``terminated``/``truncated`` of that episode
and, in place of its last observation, the first observation of the copy's next
episode; the last observation is in ``infos["final_obs"]`` (rows where
``infos["_final_obs"]`` is True). This is what stable-baselines3 expects.

Seeds. ``reset(seed=s)`` gives copy k (counted over all N groups) the seed ``s + k``.
Its episodes draw seeds ``episode_seed(s + k, i)`` for i = 0, 1, ...; a draw whose
config (``scenario(seed)``) has another N than the copy's is skipped, so every episode
a copy runs is an episode of the scenario, seed and all: ``TransportEnv(
scenario(seed)).reset(seed=seed)`` followed by the same actions reproduces it.

Layouts. Within one N the payload's shape may change the MjData layout (a polygon's
mesh adds bounding-volume nodes); copies are then spread over one batch per layout,
each stepping only the rows that hold its layout.

Rolling resistance and grasp forces come from ``cfrc_ext``, which the batch binds (the
scene's ``CONSTRAINT_FORCE_SENSOR`` makes every step fill it): the grasp forces are the
arms' (``TransportPhysics.grasp_forces_of``), the rolling moment of a copy with
``robot.wheel_rolling_resistance > 0`` is recomputed from the wheels' before every physics
substep, as in the serial env (``TransportPhysics.rolling_moments_of``), so those copies
step one substep per batch call. Not supported (refused with ``ConfigError``): copies of
one N with different ``frame_skip`` or ``grasp_enabled``.
"""

from __future__ import annotations

import copy as _copy
import dataclasses
import math
import os
from collections.abc import Callable
from types import SimpleNamespace
from typing import TYPE_CHECKING

import mujoco
import mujoco.batch
import numpy as np
from gymnasium import spaces

from transport_env import task
from transport_env.config import RewardWeights, TransportConfig
from transport_env.env import ACTION_FIELDS, TransportEnv
from transport_env.errors import ActionError, ConfigError, check_int_range, real_array
from transport_env.observation import OBS_FIELDS, build_observations, observation_space, sensor_noise
from transport_env.physics import PayloadExtent

if TYPE_CHECKING:
    from transport_env.benchmark.scenarios import Scenario

ConfigFn = Callable[[int], TransportConfig]

ASSIGNMENT_SAMPLES = 512
"""Seeds drawn to estimate how often a scenario draws each N (``transport_env.vector.assign_copies``;
``TransportBatch`` looks for its N among them)."""
BACKENDS = ("c", "warp")
"""The physics of a batch: ``mujoco.batch`` on the CPU (``TransportBatch``), or MuJoCo Warp on a
Warp device (``transport_env.warp_backend.WarpBatch``)."""
MAX_DRAWS = 100_000
"""A copy gives up finding an episode of its N after this many seed draws in a row."""
_STATE = mujoco.mjtState.mjSTATE_INTEGRATION
_BADQACC = int(mujoco.mjtWarning.mjWARN_BADQACC)
# The batch fields the step reads (ctrl and xfrc_applied are only written, by each batch's
# own rows); cfrc_ext only when a reward term reads the grasp forces.
_STEP_READS = ("qpos", "qvel", "time", "xmat", "xpos", "xipos")
_BOUND = (*_STEP_READS, "ctrl", "cfrc_ext", "xaxis", "xfrc_applied")
_NO_ROWS = np.zeros(0, dtype=np.int64)  # a layout's plain rows when all of them roll


TEAM_STATE_FIELDS = ("payload_com", "payload_velocity", "payload_yaw_rate", "robot_positions",
                     "grasp_forces", "target_speed", "target_heading")
"""The batch's global state (``TransportBatch.team_state``), world frame, SI: what
``TransportEnv.global_state`` holds that a centralised critic reads, for every copy."""


def _team_state(**arrays: np.ndarray) -> dict[str, np.ndarray]:
    return {name: arrays[name] for name in TEAM_STATE_FIELDS}


_UNSTABLE = 1 + task.TERMINATION_REASONS.index(task.UNSTABLE)
_WEIGHT_FIELDS = tuple(f.name for f in dataclasses.fields(RewardWeights))
"""Every ``RewardWeights`` field, so a field added there reaches copies with mixed weights."""


def episode_seed(copy_seed: int, episode: int) -> int:
    """Seed of a copy's ``episode``-th seed draw (0-based), derived from the copy's seed.

    SeedSequence mixes (copy_seed, episode) so that neighbouring copies and episodes get
    unrelated streams. The result is a uint32; evaluation uses small seeds (0, 1, ...),
    so a training episode repeats a given evaluation episode with probability ~2e-10.
    """
    return int(np.random.SeedSequence([copy_seed, episode]).generate_state(1)[0])


def config_source(scenario: str | Scenario | TransportConfig | ConfigFn) -> ConfigFn:
    """seed -> TransportConfig from a scenario or suite name, a JSON path, a ``Scenario``,
    one fixed ``TransportConfig``, or any such callable."""
    if isinstance(scenario, TransportConfig):
        return lambda seed: scenario
    # Imported here: names and Scenarios belong to the benchmark, which the core does not
    # import when it is imported.
    from transport_env.benchmark.scenarios import Scenario, get_scenario

    if isinstance(scenario, str):
        scenario = get_scenario(scenario)
    if isinstance(scenario, Scenario):
        return scenario.config
    if callable(scenario):
        return scenario
    raise ConfigError(f"scenario must be a name, a Scenario, a TransportConfig or seed -> config, "
                      f"got {scenario!r}")


def default_nthread() -> int:
    """The cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def _numbers(actions, shape: tuple[int, ...], copy: bool = False) -> np.ndarray:
    """``actions`` as a float array (a new one if ``copy``), or an ``ActionError`` for
    what is not one (ragged nesting, text)."""
    try:
        return real_array(actions, copy=copy)
    except (TypeError, ValueError) as exc:
        raise ActionError(f"actions must be an array of numbers of shape {shape} "
                          f"({', '.join(ACTION_FIELDS)} per robot), "
                          f"got {type(actions).__name__}: {exc}") from None


def hold_unstable(obs, last_obs, terms: dict, unstable):
    """The team reward, after the serial env's rule for a step that ends ``unstable``: those
    copies repeat their last observation (``obs`` edited in place) and get no reward term.
    numpy arrays or torch tensors, (K, ...) over copies."""
    if bool(unstable.any()):
        obs[unstable] = last_obs[unstable]
        for value in terms.values():
            value[unstable] = 0.0
    return task.sum_terms(terms)


def _layout_key(model: mujoco.MjModel) -> tuple[int, ...]:
    # What MjData's layout depends on that differs between the payloads of one N.
    return tuple(int(getattr(model, name)) for name in ("nq", "nv", "nu", "nbody", "ngeom", "nsite",
                                                         "neq", "nbvh", "nbvhdynamic", "narena")
                 if hasattr(model, name))


class _Layout:
    """One ``mujoco.batch.Batch`` of a group, holding the rows of one MjData layout."""

    def __init__(self, model: mujoco.MjModel, nsim: int, nthread: int):
        self.idle_model = _copy.copy(model)  # for rows that live in another layout
        self.batch = mujoco.batch.Batch(model, nsim, nthread)
        b = self.batch
        # Bound once, before any call: a derived field bound between calls reads zero.
        self.fields = {name: b.bind(name) for name in _BOUND}
        self.models: list[mujoco.MjModel] = [self.idle_model] * nsim
        self.rows = np.zeros(nsim, dtype=bool)
        self.dirty = True


class TransportBatch:
    """K copies of one N, stepped together; see the module docstring.

    Args:
        scenario: per-episode configs (see ``config_source``); episodes of other N are
            skipped.
        n_robots: the N of every copy.
        num_envs: K.
        seed: copy k starts at ``seed + first_copy + k``.
        nthread: threads of each ``mujoco.batch.Batch`` (default: the available cores).
        first_copy: index of copy 0 among all copies (its seed offset).
        first_fractions: per copy, the share of its first episode's duration to run
            after each seed (staggering; None: whole episodes).
        backend: "c" (``mujoco.batch``). MuJoCo Warp (float32, on a Warp device; the
            ``warp`` extra; ``docs/gpu.md``) is the subclass ``transport_env.warp_backend.WarpBatch``,
            or ``TransportVectorEnv(..., backend="warp")``: "warp" is refused here.
        device: refused (a Warp device is ``WarpBatch``'s).

    Attributes after ``reset``: ``configs`` (each copy's episode config), ``seeds``
    (each copy's episode seed), ``shells`` (each copy's ``TransportEnv``).
    """

    def __init__(self, scenario, n_robots: int, num_envs: int, seed: int = 0, nthread: int | None = None,
                 first_copy: int = 0, first_fractions=None, backend: str = "c", device: str | None = None):
        if backend not in BACKENDS:
            raise ConfigError(f"backend must be one of {BACKENDS}, got {backend!r}")
        if backend == "warp":  # WarpBatch's super().__init__ passes "c"
            raise ConfigError("TransportBatch runs backend='c'; backend='warp' is transport_env.warp_backend."
                              "WarpBatch(...) or TransportVectorEnv(..., backend='warp')")
        if backend == "c" and device is not None:
            raise ConfigError(f"device is for backend='warp' only, got device={device!r} with backend='c'")
        self.backend = backend
        self.source = config_source(scenario)
        self.n = int(n_robots)
        self.num_envs = check_int_range("num_envs", num_envs, 1)
        self.nthread = default_nthread() if nthread is None else check_int_range("nthread", nthread, 1)
        self.first_copy = int(first_copy)
        k = self.num_envs
        self.first_fractions = np.ones(k) if first_fractions is None else np.asarray(first_fractions, float)
        self.shells: list[TransportEnv | None] = [None] * k
        self.configs: list[TransportConfig | None] = [None] * k
        self.seeds = np.zeros(k, dtype=np.int64)
        self._copy_seed = np.zeros(k, dtype=object)  # Python ints: any seed >= 0, as the serial env
        self._draws = np.zeros(k, dtype=np.int64)
        self._episodes = np.zeros(k, dtype=np.int64)
        self._layouts: dict[tuple, _Layout] = {}
        self._layout_of: list[tuple | None] = [None] * k
        self.physics = None  # a TransportPhysics of this N: the index arrays of every copy
        self.frame_skip: int | None = None
        self.builds = 0  # TransportEnvs built (one per copy and config change)
        self.reseed(seed)
        self._check_source(scenario)
        # Per-copy episode constants (rows refreshed at each reset).
        n = self.n
        self._fail_step = np.full((k, n), math.inf)  # control steps (config.event_step)
        self._mass_step = np.full(k, math.inf)
        self._mass_factor = np.ones(k)
        self._mass_pending = np.zeros(k, dtype=bool)
        self._leg_start = np.full((k, 1), math.inf)  # control steps (config.event_step)
        self._leg_speed = np.zeros((k, 1))
        self._leg_heading = np.zeros((k, 1))
        self._max_steps = np.zeros(k, dtype=np.int64)
        self._tip_cos = np.zeros(k)
        self._wheel_radius = np.zeros(k)
        self._drop_limit = np.zeros(k)
        self._grasp_height = np.zeros(k)  # the payload's start height, its drop's zero
        self._arm_limit = np.zeros((k, 1))
        self._noise = np.zeros(k)
        self._end_on_ground = np.zeros(k, dtype=bool)
        self._extent = PayloadExtent(*(np.zeros(k) for _ in PayloadExtent._fields))
        self._rolling_arm = np.zeros((k, 1))  # C_rr r: the rolling moment per newton of load
        self._stop_moment = np.zeros((k, 2 * n))  # TransportPhysics._wheel_stop_moment_per_rate
        self._rolling = np.zeros(k, dtype=bool)
        self._even_share = np.ones((k, 1))  # the payload's weight over N, N (reward.grasp_force)
        self._weights: list = [None] * k
        # Episode state.
        self.steps = np.zeros(k, dtype=np.int64)
        self._bad_acc = np.zeros(k, dtype=np.int64)
        self._last_obs = np.zeros((k, n, len(OBS_FIELDS)), dtype=np.float32)
        self._last_act = np.zeros((k, n, len(ACTION_FIELDS)))
        self._first = np.ones(k, dtype=bool)
        self._failed_sims = np.zeros(k, dtype=bool)
        self.target_speed = np.zeros(k)
        self.target_heading = np.zeros(k)
        self._views: dict[str, np.ndarray] = {}
        self._active_ids: list[np.ndarray | None] = []  # per active layout, its rows (None: all)
        self._space = None
        self._weights_all = None
        # Off unless asked for (a centralised critic): its arrays cost a little every step.
        self.track_team_state = False
        self._team: dict[str, np.ndarray] | None = None

    # ------------------------------------------------------------------ seeding
    def reseed(self, seed: int) -> None:
        """Restart every copy's seed stream at ``seed + first_copy + k`` (from the next reset)."""
        seed = check_int_range("seed", seed, 0)
        self._copy_seed[:] = [seed + self.first_copy + k for k in range(self.num_envs)]
        self._draws[:] = 0
        self._episodes[:] = 0

    def _next_episode(self, k: int) -> tuple[int, TransportConfig]:
        for _ in range(MAX_DRAWS):
            seed = episode_seed(int(self._copy_seed[k]), int(self._draws[k]))
            self._draws[k] += 1
            config = self.source(seed)
            if config.n_robots == self.n:
                break
        else:
            raise ConfigError(f"the scenario drew no episode with n_robots={self.n} in {MAX_DRAWS} seeds")
        fraction = self.first_fractions[k]
        if self._episodes[k] == 0 and fraction < 1.0:
            config = config.replace(duration_s=max(config.control_dt, fraction * config.duration_s))
        self._episodes[k] += 1
        return seed, config

    # ------------------------------------------------------------------ reset
    def reset(self, seed: int | None = None) -> np.ndarray:
        """Start every copy's next episode (``seed``: reseed first); (K, N, 7) observations."""
        if seed is not None:
            self.reseed(seed)
        obs = np.empty_like(self._last_obs)
        self._reset_copies(np.arange(self.num_envs), obs)
        self._refresh_views()
        if self.track_team_state:
            self._team = self._shell_team_state(np.arange(self.num_envs))
        return obs

    def _reset_copies(self, ids: np.ndarray, obs: np.ndarray) -> None:
        for k in ids:
            seed, config = self._next_episode(int(k))
            shell = self._shell(int(k), config)
            first, _ = shell.reset(seed=seed)
            obs[k] = np.stack(list(first.values()))
            self.seeds[k] = seed
            self._load_state(int(k), shell)
        self._bad_acc[ids] = 0
        self._last_obs[ids] = obs[ids]
        self.steps[ids] = 0
        self._first[ids] = True
        self._failed_sims[ids] = False
        self._weights_all = self._stack_weights()
        self._sync_models()

    def _load_state(self, k: int, shell: TransportEnv) -> None:
        """Copy the state of copy k's freshly reset shell into its row of the batch."""
        layout = self._place(k, shell)
        mujoco.mj_getState(shell.model, shell.data, layout.batch.state[k], _STATE)
        # The serial env's reset (mj_resetData) zeroes its warnings; the state copied in
        # does not hold them. A counter left at a blow-up's 1 would hide the next one.
        layout.batch.warning[k] = 0
        # A rolling copy's first moment is zero (its wheels start at rest), which the state
        # copied in holds; its later ones come from the batch's outputs.

    def _shell(self, k: int, config: TransportConfig) -> TransportEnv:
        """Copy k's TransportEnv for ``config``: kept while the config repeats (a fixed
        scenario), rebuilt when it changes (a suite: ~5 ms against seconds of stepping)."""
        shell = self.shells[k]
        if shell is None or config != self.configs[k]:
            self._check(config)
            shell = TransportEnv(config)
            self.shells[k] = shell
            self.builds += 1
            if self.physics is None:
                self.physics = shell.physics
                self.frame_skip = config.frame_skip
                self.grasp_enabled = config.grasp_enabled
                self._space = observation_space(config)
                self._action_idx = shell.physics.actuators.ravel()
            elif config.frame_skip != self.frame_skip:
                raise ConfigError(f"every episode of n_robots={self.n} must have one frame_skip "
                                  f"(control_dt / physics_dt); got {config.frame_skip} and {self.frame_skip}")
            elif config.grasp_enabled != self.grasp_enabled:
                # The payload's bodies come first in the model: without them every robot
                # index shifts, and one set of index arrays serves all copies of an N.
                raise ConfigError(f"every episode of n_robots={self.n} must have one grasp_enabled; "
                                  f"got {config.grasp_enabled} and {self.grasp_enabled}")
        self.configs[k] = config
        self._episode_constants(k, config)
        physics = shell.physics
        self._rolling_arm[k] = physics._rolling_arm
        self._stop_moment[k] = physics._wheel_stop_moment_per_rate
        self._rolling[k] = physics.rolling_resistance > 0.0
        if config.grasp_enabled:
            for field, value in zip(self._extent, physics.payload_extent, strict=True):
                field[k] = value  # each copy's payload shape
            self._even_share[k] = physics.payload_weight_share()
        return shell

    def _check_source(self, scenario) -> None:
        """Refuse now, rather than at the first reset, a scenario that draws no episode of
        this N in the seeds ``assign_copies`` looks at (so an N rarer than 1 in
        ``ASSIGNMENT_SAMPLES`` is refused too), or whose first such episode the vector env
        cannot run (each later one is checked as it is drawn)."""
        if isinstance(scenario, TransportConfig):
            if scenario.n_robots != self.n:
                raise ConfigError(f"n_robots={self.n}: the config has n_robots={scenario.n_robots}")
            self._check(scenario)
            return
        drawn = set()
        for seed in range(ASSIGNMENT_SAMPLES):
            config = self.source(seed)
            if config.n_robots == self.n:
                self._check(config)
                return
            drawn.add(config.n_robots)
        name = scenario if isinstance(scenario, str) else getattr(scenario, "name", "the scenario")
        raise ConfigError(f"n_robots={self.n}: {name} draws no episode with that N in seeds "
                          f"0-{ASSIGNMENT_SAMPLES - 1}; it draws n_robots in {sorted(drawn)}")

    def _check(self, config: TransportConfig) -> None:
        """Refuse a config the vector env cannot run (every TransportConfig runs today)."""

    def _place(self, k: int, shell: TransportEnv) -> _Layout:
        """The batch of copy k's MjData layout (made on first need), with k's row in it."""
        key = _layout_key(shell.model)
        layout = self._layouts.get(key)
        if layout is None:
            layout = self._layouts[key] = _Layout(shell.model, self.num_envs, self.nthread)
        old = self._layout_of[k]
        if old is not None and old != key:
            previous = self._layouts[old]
            previous.rows[k] = False
            previous.models[k] = previous.idle_model
            previous.dirty = True
        self._layout_of[k] = key
        layout.rows[k] = True
        layout.models[k] = shell.model
        layout.dirty = True
        return layout

    def _model_changed(self, k: int) -> None:
        """Copy k's shell edited its model (a mass change): ``_sync_models`` passes it on."""
        self._layouts[self._layout_of[k]].dirty = True

    def _sync_models(self) -> None:
        # set_models is ~20 us: the batch reads the shells' models, which resets edit
        # (grasp sites) and mass changes edit (payload mass).
        for layout in self._layouts.values():
            if layout.dirty:
                layout.batch.set_models(layout.models)
                layout.dirty = False

    def _episode_constants(self, k: int, config: TransportConfig) -> None:
        self._fail_step[k] = math.inf
        for failure in config.motor_failures:
            at = config.event_step(failure.time_s)
            self._fail_step[k, failure.robot] = min(self._fail_step[k, failure.robot], at)
        change = config.mass_change
        self._mass_step[k] = math.inf if change is None else config.event_step(change.time_s)
        self._mass_factor[k] = 1.0 if change is None else change.factor
        self._mass_pending[k] = change is not None
        legs = config.schedule or ()
        starts = [config.event_step(leg.start_s) for leg in legs] or [0]
        speeds = [leg.target_speed for leg in legs] or [config.target_speed]
        headings = [math.radians(leg.target_heading_deg) for leg in legs] or [config.target_heading]
        if len(starts) > self._leg_start.shape[1]:
            grow = len(starts) - self._leg_start.shape[1]
            self._leg_start = np.pad(self._leg_start, ((0, 0), (0, grow)), constant_values=math.inf)
            self._leg_speed = np.pad(self._leg_speed, ((0, 0), (0, grow)))
            self._leg_heading = np.pad(self._leg_heading, ((0, 0), (0, grow)))
        self._leg_start[k] = math.inf
        self._leg_start[k, : len(starts)] = starts
        self._leg_speed[k, : len(speeds)] = speeds
        self._leg_heading[k, : len(headings)] = headings
        self.target_speed[k], self.target_heading[k] = speeds[0], headings[0]
        self._max_steps[k] = config.max_steps
        self._tip_cos[k] = math.cos(math.radians(config.tip_angle_deg))
        self._wheel_radius[k] = config.robot.wheel_radius
        self._drop_limit[k] = config.payload_drop_m if config.grasp_enabled else math.inf
        self._grasp_height[k] = config.robot.grasp_height
        self._arm_limit[k] = config.robot.arm_limit
        self._noise[k] = config.obs_noise
        self._end_on_ground[k] = config.grasp_enabled and config.end_on_payload_grounded
        self._weights[k] = config.reward

    def _stack_weights(self):
        """One ``RewardWeights`` if every copy shares it, else its fields as arrays."""
        first = self._weights[0]
        if all(w == first for w in self._weights):
            return first
        values = {f: np.array([getattr(w, f) for w in self._weights]) for f in _WEIGHT_FIELDS}
        values["arm_margin"] = values["arm_margin"][:, None]  # it meets (K, N) arm angles
        return SimpleNamespace(**values)

    # ------------------------------------------------------------------ views
    def _refresh_views(self) -> None:
        """Point the step's inputs at the batch fields: the bound arrays themselves when
        one batch holds every copy, else a gather of each batch's rows."""
        layouts = [lay for lay in self._layouts.values() if lay.rows.any()]
        self._active = layouts
        self._single = len(layouts) == 1 and layouts[0].rows.all()
        if self._single:
            lay = layouts[0]
            self._views = {name: lay.fields[name] for name in _STEP_READS}
            self._views["bad_acc"] = lay.batch.warning[:, _BADQACC, 1]
            self._active_ids = [None]  # every row: the batch's whole arrays
            return
        self._views = {name: np.zeros(layouts[0].fields[name].shape, layouts[0].fields[name].dtype)
                       for name in _STEP_READS}
        self._views["bad_acc"] = np.zeros(self.num_envs, dtype=np.int64)
        self._active_ids = [np.flatnonzero(lay.rows) for lay in layouts]
        self._gather()

    def _gather(self) -> None:
        v = self._views
        for lay, ids in zip(self._active, self._active_ids, strict=True):
            for name in _STEP_READS:
                v[name][ids] = lay.fields[name][ids]
            v["bad_acc"][ids] = lay.batch.warning[ids, _BADQACC, 1]

    # ------------------------------------------------------------------ step
    def step(self, actions: np.ndarray):
        """Step every copy with (K, N, 3) actions in [-1, 1] (clipped).

        Returns ``(obs, reward, terminated, truncated, info)``: obs (K, N, 7) float32,
        the rest (K,); ``info`` holds ``reward_terms`` (name -> (K,)), ``termination_code``
        (K,) (0: none, else 1 + index in ``task.TERMINATION_REASONS``), ``seed`` (the
        stepped episode's seed), and ``final_obs``/``_final_obs`` (same-step autoreset).
        """
        return self._advance(self._apply_events(self._checked_actions(actions)))

    def _advance(self, act: np.ndarray):
        """The physics of checked actions on this group's own threads, then ``_finish``."""
        for job in self._physics_jobs(act):
            job()
        return self._finish(act)

    def _checked_actions(self, actions: np.ndarray) -> np.ndarray:
        """The actions validated and clipped, as a new array; nothing of the copies changes."""
        if not self._views:
            raise RuntimeError("step() called before reset(); call reset() first")
        k, n = self.num_envs, self.n
        act = _numbers(actions, (k, n, len(ACTION_FIELDS)), copy=True)
        if act.shape != (k, n, len(ACTION_FIELDS)):
            raise ActionError(f"actions must have shape ({k}, {n}, {len(ACTION_FIELDS)}) "
                              f"({', '.join(ACTION_FIELDS)} per robot), got {act.shape}")
        # The sum is the fast test; huge finite actions overflow it (numpy warns, as in the
        # serial env) and are clipped below.
        if not math.isfinite(act.sum()) and not np.isfinite(act).all():
            bad = np.argwhere(~np.isfinite(act))[0]
            raise ActionError(f"actions must be finite; copy {self.first_copy + bad[0]} robot {bad[1]} "
                              f"has {act[bad[0], bad[1]].tolist()}")
        np.minimum(np.maximum(act, -1.0, out=act), 1.0, out=act)
        return act

    def _apply_events(self, act: np.ndarray) -> np.ndarray:
        """Apply the events due before this step to the copies and to ``act`` (in place)."""
        # Events, as TransportEnv._apply_events: limp motors, then the payload's mass, by
        # the steps taken before this one (config.event_step).
        act[self.steps[:, None] >= self._fail_step] = 0.0
        changing = self._mass_pending & (self.steps >= self._mass_step)
        if changing.any():
            for c in np.flatnonzero(changing):
                self.shells[c]._set_payload_mass_factor(float(self._mass_factor[c]))
                self._even_share[c] = self.shells[c].physics.payload_weight_share()
                self._model_changed(int(c))
            self._mass_pending &= ~changing
            self._sync_models()
        return act

    def _update_targets(self) -> None:
        """Each copy's target after its ``steps`` (the leg in force, by ``config.event_step``)."""
        legs = (self._leg_start <= self.steps[:, None]).sum(axis=1) - 1
        rows = np.arange(self.num_envs)
        self.target_speed = self._leg_speed[rows, legs]
        self.target_heading = self._leg_heading[rows, legs]

    def _finish(self, act: np.ndarray):
        """Everything after the physics: observations, rewards, ends, autoresets."""
        if not self._single:
            self._gather()
        v = self._views
        k, n = self.num_envs, self.n
        phys = self.physics
        self.steps += 1
        self._update_targets()
        bad_acc = v["bad_acc"].astype(np.int64)
        qpos, qvel = v["qpos"], v["qvel"]
        finite = np.isfinite(qpos.sum(axis=1)) & np.isfinite(qvel.sum(axis=1)) & ~self._failed_sims
        with np.errstate(invalid="ignore"):
            heading, yaw_rate, forward, arm, arm_rate, upright = phys.proprioception_of(v["xmat"], qpos, qvel)
            # The serial env's test (TransportPhysics.payload_floor_contact): the numpy
            # pre-filter over all copies, MuJoCo's collision on the shell's scratch data
            # for the few it cannot rule out.
            grounded = self._end_on_ground & finite
            if grounded.any():
                grounded &= phys.payload_floor_possible_of(qpos, self._extent)
            for c in np.flatnonzero(grounded):
                grounded[c] = self.shells[c].physics.payload_floor_contact_at(qpos[c])
            peak = phys.peak_speed_of(qvel, self._wheel_radius)
            drop = phys.payload_drop_of(v["xpos"], self._grasp_height)
            code = task.termination_code(finite, peak, bad_acc - self._bad_acc, upright.min(axis=1),
                                         drop, self._tip_cos, self._drop_limit, payload_grounded=grounded)
        self._bad_acc = bad_acc
        unstable = code == _UNSTABLE
        heading_rel = heading - self.target_heading[:, None]
        measured = (heading_rel, yaw_rate, forward, arm, arm_rate)
        noisy = np.flatnonzero((self._noise > 0.0) & ~unstable)
        if noisy.size:
            measured = np.stack(measured)
            for c in noisy:  # each copy's own generator, in the serial env's order
                measured[:, c] += sensor_noise(self.shells[c]._rng, n, float(self._noise[c]))
        obs = build_observations(*measured, self.target_speed[:, None], self._space)
        if self.grasp_enabled:
            vel, omega = phys.payload_motion_of(v["xmat"], qvel, v["xpos"], v["xipos"])
        else:  # the serial env's: no payload, no motion
            vel = omega = np.zeros((k, 3))
        previous = np.where(self._first[:, None, None], act, self._last_act)
        share = None
        if np.any(self._weights_all.grasp_force):
            share = np.linalg.norm(self.grasp_forces[..., :2], axis=-1) / self._even_share
        terms = task.reward_terms(task.PayloadMotion(vel[:, :2], omega[:, 2]), self.target_speed,
                                  self.target_heading, act, arm, self._arm_limit, self._weights_all,
                                  previous_actions=previous, grasp_share=share)
        reward = hold_unstable(obs, self._last_obs, terms, unstable)
        self._last_act = act
        self._first[:] = False
        self._last_obs = obs
        terminated = code > 0
        truncated = ~terminated & (self.steps >= self._max_steps)
        done = terminated | truncated
        info = {"reward_terms": terms, "termination_code": code, "seed": self.seeds.copy(),
                "_final_obs": done}
        if self.track_team_state:
            self._team = _team_state(
                payload_com=v["xipos"][:, phys.payload_body, :2].copy(), payload_velocity=vel[:, :2],
                payload_yaw_rate=omega[:, 2], robot_positions=v["xpos"][:, phys.core_body, :2].copy(),
                grasp_forces=self.grasp_forces, target_speed=self.target_speed.copy(),
                target_heading=self.target_heading.copy())
        if done.any():
            info["final_obs"] = obs.copy()
            obs = obs.copy()
            ended = np.flatnonzero(done)
            if self.track_team_state:
                info["final_team_state"] = {name: value.copy() for name, value in self._team.items()}
            self._reset_copies(ended, obs)
            self._refresh_views()
            if self.track_team_state:  # the new episodes' first states, from their shells
                fresh = self._shell_team_state(ended)
                for name, value in self._team.items():
                    value[ended] = fresh[name]
        return obs, reward, terminated, truncated, info

    def _physics_jobs(self, act: np.ndarray) -> list[Callable[[], None]]:
        """One call per batch that writes its rows' controls and steps them; the calls
        release the GIL, so ``TransportVectorEnv`` may run those of several groups at once.
        Rows with rolling resistance step one substep at a time, their wheels' moments
        recomputed in between (``_set_rolling_moments``), as the serial env does."""
        flat = act.reshape(self.num_envs, -1)
        skip = self.frame_skip
        jobs = []
        for lay, ids in zip(self._active, self._active_ids, strict=True):
            if ids is None:
                lay.fields["ctrl"][:, self._action_idx] = flat
            else:
                lay.fields["ctrl"][np.ix_(ids, self._action_idx)] = flat[ids]
            rows = np.arange(self.num_envs) if ids is None else ids
            rolls = self._rolling[rows]
            if not rolls.any():
                plain, rolling = ids, None  # None: every row, in one call
            else:
                plain = rows[~rolls] if not rolls.all() else _NO_ROWS
                rolling = rows[rolls]

            def job(lay=lay, plain=plain, rolling=rolling):
                if plain is not _NO_ROWS:
                    self._step_rows(lay, plain, skip)
                if rolling is None:
                    return
                for _ in range(skip):
                    live = rolling[~self._failed_sims[rolling]]
                    if live.size == 0:
                        return
                    self._step_rows(lay, live, 1)
                    f = lay.fields
                    self._set_rolling_moments(lay, live, f["cfrc_ext"][live], f["qvel"][live],
                                              f["xaxis"][live])

            jobs.append(job)
        return jobs

    def _step_rows(self, lay: _Layout, rows: np.ndarray | None, nstep: int) -> None:
        try:
            lay.batch.step(rows, nstep=nstep)
        except mujoco.batch.SimulationError as exc:
            # Those copies kept their state; they end "unstable", as a blow-up does.
            self._failed_sims[exc.ids] = True

    def _set_rolling_moments(self, lay: _Layout, rows: np.ndarray, cfrc_ext: np.ndarray, qvel: np.ndarray,
                             xaxis: np.ndarray) -> None:
        """Write the next substep's rolling moments of copies ``rows`` (the serial env's
        ``TransportPhysics.step``), from their arrays of the last forward pass."""
        phys = self.physics
        moments = phys.rolling_moments_of(cfrc_ext, qvel, xaxis, self._rolling_arm[rows],
                                          self._wheel_radius[rows, None], self._stop_moment[rows])
        lay.fields["xfrc_applied"][rows[:, None], phys._wheel_body_flat[None, :], 3:] = moments

    # ------------------------------------------------------------------ inspection
    @property
    def qpos(self) -> np.ndarray:
        """(K, nq) every copy's generalised positions now (a copy)."""
        return self._views["qpos"].copy()

    @property
    def qvel(self) -> np.ndarray:
        """(K, nv) every copy's generalised velocities now (a copy)."""
        return self._views["qvel"].copy()

    @property
    def grasp_forces(self) -> np.ndarray:
        """(K, N, 3) each grasp's force on its copy's payload at the last step's forward pass,
        world frame, N (``TransportPhysics.grasp_forces``; zeros without a grasp)."""
        if self._single:
            cfrc = self._active[0].fields["cfrc_ext"]
        else:
            cfrc = np.zeros_like(self._active[0].fields["cfrc_ext"])
            for lay, ids in zip(self._active, self._active_ids, strict=True):
                cfrc[ids] = lay.fields["cfrc_ext"][ids]
        return self.physics.grasp_forces_of(cfrc)

    @property
    def team_state(self) -> dict[str, np.ndarray]:
        """Every copy's global state now (``TEAM_STATE_FIELDS``): payload CoM (K, 2),
        velocity (K, 2) and yaw rate (K,), core positions (K, N, 2), grasp forces (K, N, 3)
        and the target (K,), world frame, SI; after an autoreset, the new episode's. Only
        with ``track_team_state`` set before ``reset``."""
        if self._team is None:
            raise RuntimeError("set track_team_state = True before reset() to read team_state")
        return self._team

    def _shell_team_state(self, ids: np.ndarray) -> dict[str, np.ndarray]:
        """``team_state`` of copies ``ids`` from their freshly reset shells (the batch's
        derived arrays still hold the last episode's final step)."""
        states = [self.shells[k].global_state() for k in ids]
        return _team_state(
            payload_com=np.array([g.payload_position[:2] for g in states]),
            payload_velocity=np.array([g.payload_velocity for g in states]),
            payload_yaw_rate=np.array([g.payload_yaw_rate for g in states]),
            robot_positions=np.array([g.robot_positions for g in states]),
            grasp_forces=np.array([g.grasp_forces for g in states]),
            target_speed=self.target_speed[ids].copy(), target_heading=self.target_heading[ids].copy())

    @property
    def observation_space(self) -> spaces.Box:
        """One agent's ``Box(7,)``."""
        return self._space

    def get_data(self, k: int) -> mujoco.MjData:
        """Copy k's state as a fresh ``MjData`` of its model, forward-computed (for
        rendering or ``mj_`` functions; not the hot path)."""
        lay = self._layouts[self._layout_of[k]]
        data = mujoco.MjData(self.shells[k].model)
        mujoco.mj_setState(self.shells[k].model, data, lay.batch.state[k], _STATE)
        mujoco.mj_forward(self.shells[k].model, data)
        return data
