"""``TransportVecEnv``: transport_v3 as a stable-baselines3 ``VecEnv`` for one shared policy.

Slots. Every robot of every env copy is one VecEnv slot; all slots share one policy
(parameter sharing, as the robots are identical and observe only themselves). Copy k
owns slots ``k * max_robots ... (k + 1) * max_robots - 1`` and robot i of copy k is slot
``k * max_robots + i``. ``max_robots = ConfigSource.n_range[1]`` for every copy, so SB3
sees a constant ``num_envs = n_copies * max_robots`` with one ``Box(7,)`` observation
and ``Box(-1, 1, (3,))`` action per slot, whatever N each copy is running.

Padding. N varies between copies and between episodes (a suite or an N range draws it
from the episode seed). The slots of robots a copy does not have are *absorbing
states*: observation all zeros, reward 0, ``done=True`` on every step, with
``terminal_observation`` zeros and ``TimeLimit.truncated=False``. So to PPO each padded
step is a one-step episode that gains nothing: its return is 0, GAE does not leak
through it (``done`` cuts the bootstrap on both sides), and a zero observation cannot be
confused with a real one (a real observation has cos^2 + sin^2 = 1 in its first two
entries). Actions sent to padded slots are ignored. The cost is compute: padded samples
fill ``1 - mean(N) / max_robots`` of every rollout batch (3/8 for N uniform in 2-8) and
SB3 counts them in ``num_timesteps``; ``agent_steps`` counts real robots only.

Episode ends. All robots of a copy end together. On that step each real slot's info has
``terminal_observation`` (its last observation; the returned one is already the next
episode's first) and ``TimeLimit.truncated`` (True iff the time limit ended it and no
termination did), so SB3 bootstraps time-limit ends with V(terminal observation). The
copy's first slot alone also carries, once per episode, ``episode`` = {r: team return,
l: length, t: wall s since start} (what SB3's ``ep_rew_mean``/``ep_len_mean`` read; one
entry per episode, not N, so episodes with more robots do not weigh more),
``episode_reward_terms`` (per-episode sums of the env's named reward terms, which add up
to r), ``n_robots``, ``termination_reason`` and ``episode_seed``.

Staggering. Copies that start together with a fixed episode length would all end, and
reset to t = 0, on the same step, so every rollout batch would hold the same phase of
the episode. With ``stagger=True`` (the default) the first episode of copy k after each
``seed`` is cut to (k + 1) / n_copies of its duration: a time-limit end, bootstrapped
like any other, after which the copies' episodes stay evenly spread in phase.

Seeding. ``seed(base)`` (SB3 calls it with the model's seed) gives copy k the seed
``base + k``; its episode j then uses ``env_copies.episode_seed(base + k, j)`` for the
config draw and ``env.reset(seed=...)``. The same base seed therefore reproduces every
episode of every copy bit for bit, in-process or in workers, whatever the worker layout.

Workers. ``n_workers = 0`` steps every copy in this process (tests, debugging);
``n_workers = W > 0`` starts W processes (SB3's SubprocVecEnv pattern: one Pipe each,
``forkserver`` by default, ``spawn`` if asked), worker w owning a contiguous block of
copies that it steps in turn. Both modes run ``env_copies.dispatch``, the same code.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnv
from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices, VecEnvObs, VecEnvStepReturn

from agents.env_copies import ConfigSource, CopyGroup, EpisodeEnd, dispatch, worker
from agents.memory import MemorySpec, obs_dim
from transport_env.errors import ConfigError


class _InProcess:
    """A CopyGroup in this process, behind the same send/recv as a worker."""

    def __init__(self, source: ConfigSource, copy_seeds: list[int], first_fractions: list[float],
                 memory: MemorySpec | None):
        self.group = CopyGroup(source, copy_seeds, first_fractions, memory)
        self._reply: Any = None

    def send(self, cmd: str, data: Any = None) -> None:
        self._reply = dispatch(self.group, cmd, data)

    def recv(self) -> Any:
        return self._reply

    def close(self) -> None:
        pass


class _Worker:
    """A CopyGroup in a child process (one Pipe)."""

    def __init__(self, source: ConfigSource, copy_seeds: list[int], first_fractions: list[float],
                 memory: MemorySpec | None, ctx: mp.context.BaseContext):
        self.remote, work_remote = ctx.Pipe()
        # daemon: a crashed trainer must not leave workers behind.
        self.process = ctx.Process(target=worker, daemon=True,
                                   args=(work_remote, self.remote, source, copy_seeds, first_fractions,
                                         memory))
        self.process.start()
        work_remote.close()

    def send(self, cmd: str, data: Any = None) -> None:
        self.remote.send((cmd, data))

    def recv(self) -> Any:
        ok, payload = self.remote.recv()
        if not ok:
            raise RuntimeError(f"TransportVecEnv worker failed:\n{payload}")
        return payload

    def close(self) -> None:
        with contextlib.suppress(BrokenPipeError, EOFError):  # the worker may be gone already
            self.remote.send(("close", None))
        self.process.join(timeout=10)
        if self.process.is_alive():
            self.process.terminate()
        self.remote.close()


class TransportVecEnv(VecEnv):
    """transport_v3 copies as ``n_copies * max_robots`` SB3 slots (module docstring).

    Args:
        source: where each episode's config comes from (fixes ``max_robots``).
        n_copies: env copies.
        seed: base seed; copy k starts at ``seed + k``.
        n_workers: 0 steps the copies in this process; W > 0 in W worker processes.
        start_method: multiprocessing start method for workers ("forkserver", "spawn");
            "fork" is refused as unsafe with torch threads in the parent.
        stagger: cut the first episode of copy k after each seed to (k + 1) / n_copies of
            its duration (module docstring).
        memory: append each robot's velocity-error integrals (``agents.memory``) to its
            observation; None gives the env's observation alone.
    """

    def __init__(self, source: ConfigSource, n_copies: int, seed: int = 0, n_workers: int = 0,
                 start_method: str = "forkserver", stagger: bool = True,
                 memory: MemorySpec | None = None):
        if n_copies < 1:
            raise ConfigError(f"n_copies must be >= 1, got {n_copies}")
        if not 0 <= n_workers <= n_copies:
            raise ConfigError(f"n_workers must be in [0, n_copies={n_copies}], got {n_workers}")
        if start_method not in ("forkserver", "spawn"):
            raise ConfigError(f"start_method must be 'forkserver' or 'spawn', got {start_method!r}")
        self.source = source
        self.n_copies = n_copies
        self.max_robots = source.max_robots
        self.n_workers = n_workers
        self.obs_dim = obs_dim(memory)
        self._pad_obs = np.zeros(self.obs_dim, dtype=np.float32)
        self._pad_obs.flags.writeable = False  # shared by every padded slot's info: nobody may edit it
        self._copy_seeds = [seed + k for k in range(n_copies)]
        self._pending_seeds: list[int] | None = None
        # Contiguous blocks: worker w owns copies blocks[w], so slot order = copy order.
        self._blocks = [b.tolist() for b in np.array_split(np.arange(n_copies), max(n_workers, 1))]
        fractions = [(k + 1) / n_copies if stagger else 1.0 for k in range(n_copies)]
        self.closed = False
        if n_workers == 0:
            self._groups: list[_InProcess | _Worker] = [
                _InProcess(source, self._copy_seeds, fractions, memory)]
        else:
            ctx = mp.get_context(start_method)
            self._groups = [_Worker(source, [self._copy_seeds[k] for k in b], [fractions[k] for k in b],
                                    memory, ctx)
                            for b in self._blocks]
            try:
                for g in self._groups:
                    g.recv()  # the worker's build acknowledgement (or its error)
            except Exception:
                self.close()
                raise
        spaces = self._call_all("spaces")
        obs_space, act_space = spaces[0]
        if any(o != obs_space or a != act_space for o, a in spaces):
            raise ConfigError("env copies disagree on the observation or action space")
        self._n_robots: np.ndarray | None = None  # known after reset()
        self.agent_steps = 0  # real robots stepped (padding excluded)
        self.slot_steps = 0  # what SB3 counts as timesteps
        self.step_wall_s = 0.0  # wall time from step_async to the end of step_wait
        self._start_time = time.perf_counter()
        self._step_started = 0.0
        super().__init__(n_copies * self.max_robots, obs_space, act_space)

    # ------------------------------------------------------------------ plumbing
    def _call_all(self, cmd: str, data_per_group: Sequence | None = None) -> list:
        for i, g in enumerate(self._groups):
            g.send(cmd, None if data_per_group is None else data_per_group[i])
        return [g.recv() for g in self._groups]

    def _copy_of(self, indices: VecEnvIndices) -> list[int]:
        return [i // self.max_robots for i in self._get_indices(indices)]

    def _per_copy(self, cmd: str, indices: VecEnvIndices, *args: Any) -> list:
        """Run an attribute/method command once per distinct copy; one result per slot."""
        copies = self._copy_of(indices)
        results: dict[int, Any] = {}
        for w, block in enumerate(self._blocks):
            local = [k - block[0] for k in dict.fromkeys(copies) if block[0] <= k <= block[-1]]
            if local:
                self._groups[w].send(cmd, (*args, local))
                for k, r in zip(local, self._groups[w].recv(), strict=True):
                    results[block[0] + k] = r
        return [results[k] for k in copies]

    # ------------------------------------------------------------------ VecEnv API
    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Copy k gets ``seed + k`` from the next ``reset()`` (SB3's convention per env)."""
        if seed is None:
            # The legacy global stream, as SB3 does: its set_random_seed() fixes this draw too.
            seed = int(np.random.randint(0, np.iinfo(np.uint32).max, dtype=np.uint32))  # noqa: NPY002
        self._copy_seeds = [seed + k for k in range(self.n_copies)]
        self._pending_seeds = self._copy_seeds
        return list(self._copy_seeds)

    def reset(self) -> VecEnvObs:
        seeds = self._pending_seeds
        data = None if seeds is None else [[seeds[k] for k in b] for b in self._blocks]
        replies = self._call_all("reset", data)
        obs = np.concatenate([r[0] for r in replies])
        self._n_robots = np.concatenate([r[1] for r in replies])
        self._pending_seeds = None
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return obs.reshape(self.num_envs, self.obs_dim)

    def step_async(self, actions: np.ndarray) -> None:
        self._step_started = time.perf_counter()
        actions = np.asarray(actions, dtype=np.float32).reshape(self.n_copies, self.max_robots, -1)
        for g, b in zip(self._groups, self._blocks, strict=True):
            g.send("step", actions[b[0] : b[-1] + 1])

    def step_wait(self) -> VecEnvStepReturn:
        replies = [g.recv() for g in self._groups]
        m = self.max_robots
        obs = np.concatenate([r[0] for r in replies]).reshape(self.num_envs, self.obs_dim)
        copy_rewards = np.concatenate([r[1] for r in replies])
        n_stepped = np.concatenate([r[2] for r in replies])  # N of the episode just stepped
        active = np.arange(m)[None, :] < n_stepped[:, None]  # (n_copies, m)
        rewards = np.where(active, copy_rewards[:, None], 0.0).astype(np.float32).ravel()
        dones = ~active
        infos: list[dict[str, Any]] = [
            {"terminal_observation": self._pad_obs, "TimeLimit.truncated": False} if pad else {}
            for pad in dones.ravel()
        ]
        for block, reply in zip(self._blocks, replies, strict=True):
            for local, end in reply[4]:
                copy = block[0] + local
                dones[copy, : end.n_robots] = True
                self._episode_infos(infos, copy * m, end)
        self.agent_steps += int(n_stepped.sum())
        self.slot_steps += self.num_envs
        self._n_robots = np.concatenate([r[3] for r in replies])
        self.step_wall_s += time.perf_counter() - self._step_started
        return obs, rewards, dones.ravel(), infos

    def _episode_infos(self, infos: list[dict[str, Any]], first_slot: int, end: EpisodeEnd) -> None:
        for i in range(end.n_robots):
            infos[first_slot + i] = {"terminal_observation": end.terminal_observation[i],
                                     "TimeLimit.truncated": end.truncated}
        infos[first_slot].update({
            "episode": {"r": end.episode_return, "l": end.length,
                        "t": round(time.perf_counter() - self._start_time, 6)},
            "episode_reward_terms": end.reward_terms,
            "n_robots": end.n_robots,
            "termination_reason": end.termination_reason,
            "episode_seed": end.seed,
        })

    def close(self) -> None:
        if self.closed:  # a second close, as SB3's SubprocVecEnv allows
            return
        for g in self._groups:
            g.close()
        self.closed = True

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """Per slot: the attribute of the slot's copy (``render_mode``, ``n_robots``,
        ``config``) or of its ``TransportEnv``."""
        return self._per_copy("get_attr", indices, attr_name)

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        raise AttributeError("TransportVecEnv's copies rebuild their TransportEnv whenever the episode's "
                             "config changes, so a set attribute would not last; set_attr is not supported")

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None,
                   **method_kwargs) -> list[Any]:
        """Calls the method once per copy (not once per slot); one result per slot."""
        return self._per_copy("env_method", indices, method_name, method_args, method_kwargs)

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False] * len(list(self._get_indices(indices)))

    # ------------------------------------------------------------------ extras
    @property
    def n_robots(self) -> np.ndarray:
        """(n_copies,) N of each copy's current episode (after ``reset()``)."""
        if self._n_robots is None:
            raise RuntimeError("call reset() first")
        return self._n_robots.copy()

    @property
    def envs(self) -> list:
        """The copies' current ``TransportEnv``s, in copy order (in-process mode only:
        for tests and debugging, e.g. to edit ``env.data`` before a step)."""
        if self.n_workers:
            raise RuntimeError("the envs live in worker processes; use n_workers=0 to reach them")
        return [c.env for c in self._groups[0].group.copies]

    def physics_stats(self) -> dict[str, float]:
        """Wall time spent inside TransportEnv.step/reset, summed over every copy, and how
        many TransportEnvs were built."""
        stats = self._call_all("stats")
        return {k: float(sum(s[k] for s in stats)) for k in stats[0]}
