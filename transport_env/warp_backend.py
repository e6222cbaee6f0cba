"""MuJoCo Warp physics for the batch, ``WarpBatch``: K copies as the worlds of mjw Data.

``WarpBatch`` is a ``TransportBatch`` whose physics runs in ``mujoco_warp`` on a Warp device
(the CPU today, a CUDA GPU when there is one). Everything above the physics is the C
backend's, inherited unchanged: each copy's ``TransportEnv`` shell draws and resets its
episode exactly as the serial env does, and its state is then copied into the copy's
world; observations, rewards, terminations and events come from the same task functions
on the same (K, ...) arrays; autoreset and seeds keep ``transport_env.batch``'s contract.

What differs from the C backend (``docs/gpu.md``):

- **float32.** Warp computes in float32, so trajectories agree with C MuJoCo's to float32
  rounding grown by the dynamics, not bit for bit (``tests/test_warp_backend.py`` holds
  the bound). Time stays float64 on the host (``+= timestep`` per substep, as ``mj_step``
  does): a float32 clock would drift by up to milliseconds over a 150 s episode and shift
  the events and schedule legs that read it.
- **Contact buffers.** mjw allocates contacts and constraint rows per world up front;
  ``WarpSizes.for_model`` sets them from the model (so from N): every floor-touching
  geom's most contacts with a plane, plus 4 per robot for robot-robot and robot-payload
  contacts, each with its cone's rows, plus the equality and limit rows. A world whose
  buffers overflow anyway, or whose accelerations go bad (mjw's ``BADQACC``), ends its
  episode ``unstable``, as a C blow-up does (``overflow_flags`` says which).
- **Model structure.** Copies whose compiled models differ only in fields that mjw can
  batch per world (``site_pos`` of the grasp layout, payload mass and inertia, sizes, ...)
  share one mjw Model and Data; copies of another structure (a payload of another shape
  type or mesh) get their own, each stepped on its own. Membership changes at resets
  rebuild the two Data concerned, carrying the other worlds' states over.
- **Shared shells.** Copies of one config without sensor noise or a payload mass change
  share one shell (``TransportEnv``): its reset is a function of (config, seed) alone, and
  one env per copy would not fit K = 32,768 copies in host memory.
- Not supported (refused with ``ConfigError``), though the C backend runs them: rolling
  resistance (its moment is recomputed on the host between physics substeps, which a
  device step of ``frame_skip`` substeps, or its CUDA graph, does not stop for),
  ``reward.grasp_force`` and ``grasp_enabled=False``; the grasp forces are not read back.
"""

from __future__ import annotations

import copy as _copy
import dataclasses
import hashlib
import weakref

import mujoco
import numpy as np

try:
    import mujoco_warp as mjw
    import warp as wp
except ImportError as exc:  # an optional extra
    raise ImportError("backend='warp' needs mujoco-warp: pip install 'transport-env[warp]'") from exc

from transport_env.arrays import namespace
from transport_env.batch import TransportBatch
from transport_env.config import TransportConfig
from transport_env.env import TransportEnv
from transport_env.errors import ConfigError, check_int_range

_OV = mjw.OverflowType
UNSTABLE_OVERFLOWS = int(_OV.NEFC | _OV.NJMAX_NNZ | _OV.BROADPHASE | _OV.NARROWPHASE | _OV.CCD
                         | _OV.EPA_HORIZON | _OV.BADQACC)
"""mjw overflow bits that end a world's episode ``unstable``: dropped contacts or constraint
rows, or bad accelerations. Solver iteration limits (``ITERATIONS``) are normal, as in C."""

STATE_FIELDS = ("qpos", "qvel", "act", "qacc_warmstart", "ctrl", "qfrc_applied", "xfrc_applied", "eq_active",
                "mocap_pos", "mocap_quat")
"""The MjData fields of ``mjSTATE_INTEGRATION`` (bar time, kept on the host) that mjw steps from."""
_READS = ("qpos", "qvel", "xquat", "xpos", "xipos")
"""The mjw fields ``TransportBatch._finish`` reads after a step; mjw keeps body frames as
quaternions only, so its ``xmat`` view is made from ``xquat`` (time and bad_acc are host arrays)."""
_ALIASED = ("qpos", "qvel", "xpos", "xipos")
ALWAYS_BATCHED = ("site_pos", "body_mass", "body_inertia")
"""Model fields every world holds its own of: the grasp layout moves sites at each reset and a
mass change edits the payload, so batching them up front spares a rebuild mid-run."""
_MODEL_ARRAYS = [(f.name, f.type.shape[0] == "*") for f in dataclasses.fields(mjw.Model)
                 if getattr(f.type, "shape", None) and hasattr(mujoco.MjModel, f.name)]
_BATCHABLE = tuple(name for name, batched in _MODEL_ARRAYS if batched)
"""mjw Model fields with a per-world leading axis that MjModel holds under the same name."""
_UNBATCHED = tuple(name for name, batched in _MODEL_ARRAYS if not batched)
"""mjw Model arrays shared by all worlds: models that differ in one of them need their own mjw Model."""
_SIZES = ("nq", "nv", "nu", "na", "nbody", "njnt", "ngeom", "nsite", "neq", "nmesh", "nmeshvert", "nmocap")
_OPTIONS = ("timestep", "impratio", "tolerance", "ls_tolerance", "noslip_tolerance", "gravity", "wind",
            "magnetic", "density", "viscosity", "o_margin", "o_solref", "o_solimp", "o_friction",
            "integrator", "cone", "jacobian", "solver", "iterations", "ls_iterations", "noslip_iterations",
            "disableflags",
            "enableflags")
# A sphere touches a plane at one point, a capsule at two; mjw gives boxes, cylinders, meshes
# and ellipsoids up to four.
_PLANE_CONTACTS = {int(mujoco.mjtGeom.mjGEOM_SPHERE): 1, int(mujoco.mjtGeom.mjGEOM_CAPSULE): 2}


@dataclasses.dataclass(frozen=True)
class WarpSizes:
    """Per-world buffer sizes of mjw Data (``mjw.put_data``'s ``nconmax``, ``njmax``).

    Attributes:
        nconmax: contacts per world (>= 1).
        njmax: constraint rows per world (>= 1).
    """

    nconmax: int
    njmax: int

    def __post_init__(self):
        check_int_range("sizes.nconmax", self.nconmax, 1)
        check_int_range("sizes.njmax", self.njmax, 1)

    @classmethod
    def for_model(cls, model: mujoco.MjModel, n_robots: int) -> WarpSizes:
        """Sizes for the transport scene of ``n_robots``, from its geoms (module docstring)."""
        floor = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "floor")
        elliptic = model.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC

        def rows(condim):  # constraint rows of one contact of this condim
            condim = np.asarray(condim)
            return np.where(condim == 1, 1, condim if elliptic else 2 * (condim - 1))

        g = np.arange(model.ngeom)
        touches = (((model.geom_contype & model.geom_conaffinity[floor]) != 0)
                   | ((model.geom_conaffinity & model.geom_contype[floor]) != 0)) & (g != floor)
        per_geom = np.array([_PLANE_CONTACTS.get(int(t), 4) for t in model.geom_type[touches]], dtype=int)
        extra = 4 * n_robots  # robot-robot and robot-payload contacts
        worst = rows(model.geom_condim.max())
        nconmax = int(per_geom.sum()) + extra
        limits = int(model.jnt_limited.sum())
        njmax = (3 * model.neq + 2 * limits + int((per_geom * rows(model.geom_condim[touches])).sum())
                 + extra * int(worst))
        return cls(nconmax=nconmax, njmax=int(njmax))


def warp_device(device: str | None) -> wp.context.Device:
    """The Warp device named ``device`` (None: Warp's default), or a ConfigError naming the ones there are."""
    known = [str(d) for d in wp.get_devices()]
    try:
        return wp.get_device(device)
    except (RuntimeError, ValueError, KeyError):
        raise ConfigError(f"device must be one of {known} (Warp's devices here), got {device!r}") from None


def _structure_key(model: mujoco.MjModel) -> tuple:
    """What must be equal for two models to share one mjw Model: sizes, options and a
    digest of every array mjw does not batch per world."""
    digest = hashlib.blake2b(digest_size=16)
    for name in _UNBATCHED:
        digest.update(np.ascontiguousarray(getattr(model, name)).tobytes())
    for name in _OPTIONS:
        digest.update(np.asarray(getattr(model.opt, name, 0), dtype=float).tobytes())
    return (*(int(getattr(model, n)) for n in _SIZES), digest.hexdigest())


class _Group:
    """The copies of one model structure: the worlds of one mjw Model and Data."""

    def __init__(self, key: tuple, reference: mujoco.MjModel):
        self.key = key
        self.reference = reference  # the first such model seen (a private copy)
        self.reference_bytes = {name: np.asarray(getattr(reference, name)).tobytes() for name in _BATCHABLE}
        self.copies = np.zeros(0, dtype=np.int64)  # copy id of each world
        self.batched: tuple[str, ...] = ()
        self.model = self.data = None
        self.arrays: dict[str, np.ndarray] = {}  # host views (CPU: aliases) of the read fields
        self.rows: dict[str, np.ndarray] = {}  # host tables (nworld, ...) of the batched model fields
        self.graph = None
        self.stepped = False


class WarpBatch(TransportBatch):
    """``TransportBatch`` on MuJoCo Warp; see the module docstring. Built as
    ``WarpBatch(..., device=...)``, or by ``TransportVectorEnv(..., backend="warp")``.

    Args are ``TransportBatch``'s (``nthread`` is accepted and unused: Warp schedules its
    own launches), and:
        device: a Warp device ("cpu", "cuda:0"; default Warp's default device).
        sizes: per-world contact and constraint buffers (default ``WarpSizes.for_model``).
    Extra attributes: ``device``, ``sizes``, ``overflow_flags`` (K,) mjw overflow bits seen
    in each copy's episode so far.
    """

    def __init__(self, scenario, n_robots: int, num_envs: int, seed: int = 0, nthread: int | None = None,
                 first_copy: int = 0, first_fractions=None, backend: str = "warp", device: str | None = None,
                 sizes: WarpSizes | None = None):
        if backend != "warp":
            raise ConfigError(f"WarpBatch is backend='warp', got backend={backend!r}")
        if sizes is not None and not isinstance(sizes, WarpSizes):
            raise ConfigError(f"sizes must be a WarpSizes or None, got {type(sizes).__name__}")
        self.device = warp_device(device)
        # On the CPU, host views alias the Warp arrays; elsewhere they are copies, pulled after
        # each step and pushed after each write (a test runs that path on the CPU too).
        self._alias = self.device.is_cpu
        self.sizes = sizes
        super().__init__(scenario, n_robots, num_envs, seed, nthread, first_copy, first_fractions,
                         backend="c")
        self.backend = "warp"
        k = self.num_envs
        self._time = np.zeros(k)
        self._bad = np.zeros(k, dtype=np.int64)
        self.overflow_flags = np.zeros(k, dtype=np.int64)
        self._groups: dict[tuple, _Group] = {}
        self._group_of: list[tuple | None] = [None] * k
        self._world_of = np.full(k, -1, dtype=np.int64)
        self._diffs: list[dict[str, np.ndarray]] = [{} for _ in range(k)]
        self._staged: dict[int, dict[str, np.ndarray]] = {}
        # shell -> (its model, the model's structure key); weak, so that shells dropped for
        # a new config (a suite builds one per episode) take their entry with them.
        self._keys: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
        self._shared: dict[TransportConfig, TransportEnv] = {}
        self._moved = False  # a copy changed group since the last sync
        # False: a caller computes the task on the device from the mjw arrays themselves, so
        # the step leaves the host views (frames, gathers, GPU pulls) alone.
        self.host_task = True
        self._changed: set[int] = set()  # copies whose shell edited its model (mass changes)

    def _check(self, config: TransportConfig) -> None:
        """The C backend's refusals, and what this backend does not run (module docstring)."""
        super()._check(config)
        if config.robot.wheel_rolling_resistance != 0.0:
            raise ConfigError("robot.wheel_rolling_resistance must be 0 on backend='warp' (the C backend "
                              "runs it: backend='c'), got "
                              f"{config.robot.wheel_rolling_resistance}")
        if config.reward.grasp_force:
            raise ConfigError("reward.grasp_force must be 0 on backend='warp' (the C backend runs it: "
                              f"backend='c'), got {config.reward.grasp_force}")
        if not config.grasp_enabled:
            raise ConfigError("grasp_enabled must be true on backend='warp' (the C backend runs "
                              "grasp_enabled=false: backend='c')")

    @property
    def grasp_forces(self) -> np.ndarray:
        raise NotImplementedError("the warp backend does not read the grasp forces back; use backend='c'")

    # ------------------------------------------------------------------ shells
    def _shell(self, k: int, config: TransportConfig) -> TransportEnv:
        # A config without noise or a mass change resets as a function of (config, seed):
        # every copy of it shares one shell, whose state is copied out right after its reset.
        shareable = config.obs_noise == 0.0 and config.mass_change is None
        if shareable and config in self._shared:
            self.shells[k], self.configs[k] = self._shared[config], config
        shell = super()._shell(k, config)
        if shareable and config not in self._shared:
            self._shared[config] = shell
            if len(self._shared) > self.num_envs:  # a suite: forget the configs no copy runs now
                live = {id(s) for s in self.shells}
                self._shared = {c: s for c, s in self._shared.items() if id(s) in live}
        return shell

    def _key(self, shell: TransportEnv) -> tuple:
        # Cached per shell: its model keeps its structure for its life (resets and mass
        # changes edit batched fields only).
        hit = self._keys.get(shell)
        if hit is None or hit[0] is not shell.model:
            hit = self._keys[shell] = (shell.model, _structure_key(shell.model))
        return hit[1]

    # ------------------------------------------------------------------ state in
    def _load_state(self, k: int, shell: TransportEnv) -> None:
        """Stage copy k's reset state and model (its batched fields' differences from its
        group's reference); ``_sync_models`` writes them into the worlds."""
        key = self._key(shell)
        group = self._groups.get(key)
        if group is None:
            group = self._groups[key] = _Group(key, _copy.copy(shell.model))
        if self._group_of[k] != key:
            self._moved = True
        self._group_of[k] = key
        self._diffs[k] = self._model_diffs(shell.model, group)
        d = shell.data
        self._staged[k] = {name: np.array(getattr(d, name)) for name in STATE_FIELDS}
        self._time[k] = d.time
        self._bad[k] = 0
        self.overflow_flags[k] = 0

    @staticmethod
    def _model_diffs(model: mujoco.MjModel, group: _Group) -> dict[str, np.ndarray]:
        """The batchable fields of ``model`` that differ from ``group``'s reference model
        (compared as bytes: 0.3 ms a model against 0.9 for np.array_equal field by field)."""
        ref = group.reference_bytes
        out = {}
        for name in _BATCHABLE:
            value = getattr(model, name)
            if value.tobytes() != ref[name]:
                out[name] = np.array(value)
        return out

    def _model_changed(self, k: int) -> None:
        self._diffs[k] = self._model_diffs(self.shells[k].model, self._groups[self._group_of[k]])
        self._changed.add(k)

    def _sync_models(self) -> None:
        """Bring the worlds up to date: group membership, batched model rows, staged states."""
        staged, self._staged = self._staged, {}
        changed, self._changed = sorted(self._changed | set(staged)), set()
        if self._moved or any(g.data is None for g in self._groups.values()):
            members: dict[tuple, list[int]] = {key: [] for key in self._groups}
            for c, key in enumerate(self._group_of):
                members[key].append(c)
            for key, copies in members.items():
                group = self._groups[key]
                if not copies:
                    del self._groups[key]
                    continue
                copies = np.array(copies, dtype=np.int64)
                wanted = set(ALWAYS_BATCHED).union(*(self._diffs[c] for c in copies)) | set(group.batched)
                if not np.array_equal(copies, group.copies) or not wanted <= set(group.batched):
                    self._rebuild(group, copies, tuple(sorted(wanted)), staged)
                    changed = [c for c in changed if self._group_of[c] != key]
            self._moved = False
        by_group: dict[tuple, list[int]] = {}
        for c in changed:
            by_group.setdefault(self._group_of[c], []).append(c)
        for key, copies in by_group.items():
            group = self._groups[key]
            if not set().union(*(self._diffs[c] for c in copies)) <= set(group.batched):
                self._rebuild(group, group.copies, tuple(sorted(set(group.batched).union(
                    *(self._diffs[c] for c in group.copies)))), staged)
                continue
            self._write_states(group, [c for c in copies if c in staged], staged)
            self._write_model_rows(group, copies)
        self._refresh_views()

    def _rebuild(self, group: _Group, members: np.ndarray, batched: tuple[str, ...], staged: dict) -> None:
        """New mjw Model/Data for ``members``, the states of the kept worlds carried over."""
        carried = {}
        if group.data is not None:
            old = {name: self._pull(getattr(group.data, name)) for name in STATE_FIELDS}
            for world, c in enumerate(group.copies):
                if c in members and c not in staged:
                    carried[c] = {name: old[name][world].copy() for name in STATE_FIELDS}
        ref = group.reference
        nworld = len(members)
        if self.sizes is None:
            self.sizes = WarpSizes.for_model(ref, self.n)
        with wp.ScopedDevice(self.device):
            model = mjw.put_model(ref, batch_sizes=dict.fromkeys(batched, nworld))
            for name in batched:
                self._check_batchable(model, ref, name)
            # Buffer overflows and bad accelerations print (they end episodes); solver
            # iteration limits, routine in C too, stay quiet.
            model.opt.warn_overflow = UNSTABLE_OVERFLOWS
            data = mjw.put_data(ref, mujoco.MjData(ref), nworld=nworld, nconmax=self.sizes.nconmax,
                                njmax=self.sizes.njmax)
        group.model, group.data, group.copies, group.batched = model, data, members, batched
        group.graph, group.stepped = None, False
        group.rows = {name: self._pull(getattr(model, name)).copy() for name in batched}
        group.arrays = {name: self._pull(getattr(data, name)) for name in _READS}
        self._world_of[members] = np.arange(nworld)
        states = dict(staged)
        states.update(carried)
        self._write_states(group, list(members), states)
        self._write_model_rows(group, members)

    def _check_batchable(self, model, ref: mujoco.MjModel, name: str) -> None:
        # put_model converts a few fields; a batched row is written from MjModel's own
        # values, which is only right where the conversion is the identity.
        device = self._pull(getattr(model, name))[0].reshape(-1)
        host = np.asarray(getattr(ref, name)).astype(device.dtype).reshape(-1)
        if device.shape != host.shape or not np.array_equal(device, host):
            raise ConfigError(f"copies of n_robots={self.n} differ in the model field {name}, which "
                              "mujoco_warp converts when it loads a model; the warp backend cannot give "
                              "each world its own (run such copies on backend='c')")

    def _pull(self, array: wp.array) -> np.ndarray:
        """A host view of a Warp array: an alias on the CPU, a copy from a GPU."""
        return array.numpy() if self._alias else array.numpy().copy()

    def _push(self, array: wp.array, host: np.ndarray) -> None:
        if not self._alias:
            array.assign(host)

    def _write_states(self, group: _Group, copies, states: dict) -> None:
        if not len(copies):
            return
        worlds = self._world_of[np.asarray(copies)]
        for name in STATE_FIELDS:
            array = getattr(group.data, name)
            host = self._pull(array)
            if host.size:
                host[worlds] = np.stack([states[c][name] for c in copies]).reshape(host[worlds].shape)
                self._push(array, host)
        overflow = self._pull(group.data.overflow)
        overflow[worlds] = 0
        self._push(group.data.overflow, overflow)

    def _write_model_rows(self, group: _Group, copies) -> None:
        if not len(copies):
            return
        copies = np.asarray(copies)
        worlds = self._world_of[copies]
        for name in group.batched:
            table = group.rows[name]
            default = np.asarray(getattr(group.reference, name)).reshape(table.shape[1:])
            for c, w in zip(copies, worlds, strict=True):
                value = self._diffs[c].get(name)
                table[w] = default if value is None else value.reshape(table.shape[1:])
            array = getattr(group.model, name)
            host = self._pull(array)
            host[...] = table
            self._push(array, host)

    # ------------------------------------------------------------------ views
    def _refresh_views(self) -> None:
        groups = list(self._groups.values())
        if not groups or any(g.data is None for g in groups):
            return  # before the first sync
        k = self.num_envs
        self._active = groups
        # One group in copy order on the CPU: the step reads mjw's own arrays, no copies.
        self._single = (self._alias and len(groups) == 1
                        and np.array_equal(groups[0].copies, np.arange(k)))
        first = groups[0].arrays
        if self._single:
            self._views = {name: first[name] for name in _ALIASED}
        else:
            self._views = {name: self._buffer(name, (k, *first[name].shape[1:]), first[name].dtype)
                           for name in _ALIASED}
        self._views["xmat"] = self._buffer("xmat", (k, first["xquat"].shape[1], 9), first["xquat"].dtype)
        self._views["time"] = self._time
        self._views["bad_acc"] = self._bad
        if not self.host_task:
            return  # the task runs on the device (TorchVectorEnv(device_task=True)): no host views
        for g in groups:
            self._frames(g)
        if not self._single:
            self._gather()

    def _buffer(self, name: str, shape: tuple, dtype) -> np.ndarray:
        # Kept across refreshes (one after every step with a reset): at K = 32,768 the body
        # frames alone are ~140 MB. Every row is rewritten before the step reads it.
        buffers = self.__dict__.setdefault("_buffers", {})
        buf = buffers.get(name)
        if buf is None or buf.shape != shape or buf.dtype != dtype:
            buf = buffers[name] = np.zeros(shape, dtype)
        return buf

    def _frames(self, g: _Group) -> None:
        """The step's ``xmat`` rows of group g's copies, from mjw's body quaternions."""
        if not self._alias:  # a GPU's arrays come back to the host once a step
            self._pull_reads(g)
        quat_to_mat(g.arrays["xquat"], self._views["xmat"], g.copies if not self._single else None)

    def _pull_reads(self, g: _Group) -> None:
        """Copy the step's inputs from the device: qpos and qvel whole, and of the body
        frames only the bodies the task reads (cores, payload), gathered on the device
        through torch when it is there (N + 1 of ~7 N bodies)."""
        g.arrays["qpos"], g.arrays["qvel"] = self._pull(g.data.qpos), self._pull(g.data.qvel)
        bodies = self._bodies()
        try:
            import torch
        except ImportError:
            torch = None
        for name in ("xquat", "xpos", "xipos"):
            array = getattr(g.data, name)
            if torch is None:
                g.arrays[name] = self._pull(array)
            else:
                index = torch.as_tensor(bodies, device=wp.device_to_torch(self.device))
                g.arrays[name][:, bodies] = wp.to_torch(array).index_select(1, index).cpu().numpy()

    def _bodies(self) -> np.ndarray:
        if getattr(self, "_read_bodies", None) is None:
            phys = self.physics
            self._read_bodies = np.unique(np.concatenate([phys.core_body, [phys.payload_body]]))
        return self._read_bodies

    def _gather(self) -> None:
        v = self._views
        for g in self._active:
            for name in _ALIASED:
                v[name][g.copies] = g.arrays[name]

    def _place(self, k: int, shell: TransportEnv):  # the C backend's batches: not here
        raise AssertionError("WarpBatch has no mujoco.batch layouts")

    def _physics_jobs(self, act: np.ndarray):
        flat = act.reshape(self.num_envs, -1)
        skip, dt = self.frame_skip, float(self.physics.model.opt.timestep)

        def job(g: _Group):
            ctrl = self._pull(g.data.ctrl)
            ctrl[:, self._action_idx] = flat[g.copies]
            self._push(g.data.ctrl, ctrl)
            self._step(g, skip)
            flags = self._pull(g.data.overflow)
            if flags.any():
                self.overflow_flags[g.copies] |= flags
                bad = (flags & UNSTABLE_OVERFLOWS) != 0
                self._bad[g.copies[bad]] += 1
                g.data.overflow.zero_()
            for _ in range(skip):  # mj_step's float64 clock
                self._time[g.copies] += dt
            if self.host_task:
                self._frames(g)

        return [lambda g=g: job(g) for g in self._active]

    def _step(self, g: _Group, skip: int) -> None:
        with wp.ScopedDevice(self.device):
            if g.graph is not None:
                wp.capture_launch(g.graph)
                return
            if self.device.is_cuda and g.stepped:
                # The first step compiled every kernel; later ones replay one CUDA graph.
                with wp.ScopedCapture() as capture:
                    for _ in range(skip):
                        mjw.step(g.model, g.data)
                g.graph = capture.graph
                wp.capture_launch(g.graph)
                return
            for _ in range(skip):
                mjw.step(g.model, g.data)
            g.stepped = True

    # ------------------------------------------------------------------ inspection
    def get_model(self, k: int) -> mujoco.MjModel:
        """A copy of copy k's MjModel with its world's batched fields (a shared shell's own
        model holds the layout of whichever copy it reset last)."""
        g = self._groups[self._group_of[k]]
        model = _copy.copy(self.shells[k].model)
        for name in g.batched:
            getattr(model, name)[...] = g.rows[name][self._world_of[k]].reshape(getattr(model, name).shape)
        return model

    def get_data(self, k: int, model: mujoco.MjModel | None = None) -> mujoco.MjData:
        """Copy k's state as a fresh ``MjData`` of ``model`` (default ``get_model(k)``),
        forward-computed in float64 from the world's float32 state."""
        g = self._groups[self._group_of[k]]
        model = self.get_model(k) if model is None else model
        data = mujoco.MjData(model)
        w = self._world_of[k]
        for name in STATE_FIELDS:
            host = self._pull(getattr(g.data, name))
            if host.size:
                getattr(data, name)[...] = host[w].reshape(getattr(data, name).shape)
        data.time = self._time[k]
        mujoco.mj_forward(model, data)
        return data


def quat_to_mat(quat, out, rows: np.ndarray | None = None) -> None:
    """Rotation matrices (..., 9), row-major as MjData's ``xmat``, of quaternions (..., 4)
    (w, x, y, z), into ``out`` (or its ``rows``); numpy arrays or torch tensors. Normalised
    first, as ``mju_quat2Mat`` expects unit quaternions and mjw's integration leaves them
    within float32 rounding."""
    xp = namespace(quat)
    w, x, y, z = xp.moveaxis(quat, -1, 0)
    norm = xp.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / norm, x / norm, y / norm, z / norm
    m = xp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
                  2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
                  2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=-1)
    if rows is None:
        out[...] = m
    else:
        out[rows] = m
