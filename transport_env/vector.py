"""Every robot of K transport copies of one or more N as one Gymnasium ``VectorEnv``: ``TransportVectorEnv``.

``TransportVectorEnv`` groups batches of several N (``transport_env.batch``) behind
Gymnasium's ``VectorEnv`` over every robot of every copy: one agent slot per robot, for
single-agent learners with one shared policy. A group is a ``TransportBatch`` (backend
"c") or a ``transport_env.warp_backend.WarpBatch`` (backend "warp", imported only then:
mujoco_warp is an optional extra); ``batch_class`` picks it. Physics, task, autoreset
(same-step) and seeds are the batch's: see ``transport_env.batch``.

Mixed N. A copy keeps one N for its life. ``assign_copies`` splits K copies over the N
of the scenario in proportion to how often the scenario draws each N (estimated from
``ASSIGNMENT_SAMPLES`` seeds; largest remainders), so no slot is padding: there are
exactly ``sum_k N_k`` agent slots.

The batch's names (``TransportBatch``, ``episode_seed``, ``config_source``,
``TEAM_STATE_FIELDS``, ...) are importable from here too.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv

from transport_env import task
from transport_env.batch import (  # noqa: F401 (re-exported: transport_env.vector's names before the split)
    _BADQACC,
    ASSIGNMENT_SAMPLES,
    BACKENDS,
    MAX_DRAWS,
    TEAM_STATE_FIELDS,
    ConfigFn,
    TransportBatch,
    _numbers,
    config_source,
    default_nthread,
    episode_seed,
    hold_unstable,
)
from transport_env.config import TransportConfig
from transport_env.env import ACTION_FIELDS
from transport_env.errors import ActionError, ConfigError, check_int_range
from transport_env.observation import OBS_FIELDS, observation_space


def assign_copies(source: ConfigFn, num_envs: int, samples: int = ASSIGNMENT_SAMPLES) -> dict[int, int]:
    """Copies per N: ``num_envs`` split in proportion to how often ``source`` draws each N
    over seeds 0 .. samples - 1, by largest remainders (ties to the smaller N)."""
    num_envs = check_int_range("num_envs", num_envs, 1)
    drawn = [source(seed).n_robots for seed in range(samples)]
    ns, counts = np.unique(drawn, return_counts=True)
    if len(ns) == 1:
        return {int(ns[0]): num_envs}
    share = counts / counts.sum() * num_envs
    base = np.floor(share).astype(int)
    order = np.argsort(-(share - base), kind="stable")
    base[order[: num_envs - base.sum()]] += 1
    return {int(n): int(c) for n, c in zip(ns, base, strict=True) if c > 0}


def batch_class(backend: str) -> type[TransportBatch]:
    """The batch of ``backend``: ``TransportBatch`` ("c"; it refuses any other name) or
    ``WarpBatch`` ("warp", imported only then: mujoco_warp is an optional extra)."""
    if backend == "warp":
        from transport_env.warp_backend import WarpBatch

        return WarpBatch
    return TransportBatch


class TransportVectorEnv(VectorEnv):
    """Every robot of K transport copies as one Gymnasium ``VectorEnv`` slot.

    Slots run group by group (ascending N), copy by copy, robot by robot: copy c of
    the group of N owns ``N`` consecutive slots. ``num_envs = sum_k N_k``; every slot is
    a real robot. Each slot observes its robot's ``Box(7,)`` and acts with ``Box(-1, 1,
    (3,))``; its reward is its team's reward, and all robots of a copy end together.
    Autoreset is same-step (``transport_env.batch``): ``infos["final_obs"]`` (S, 7) holds the
    last observations of the slots whose ``infos["_final_obs"]`` is True.

    Args:
        scenario: per-episode configs (``config_source``).
        num_envs: K, the env copies (not the slots).
        copies: {N: copies} instead of ``assign_copies(scenario, num_envs)``.
        seed: base seed (copy k: ``seed + k``); ``reset(seed=...)`` replaces it.
        nthread: threads per batch (default: the available cores).
        stagger: cut copy k's first episode after each seed to (k + 1) / K of its
            duration, so the copies' episodes spread in phase.
        pool: step the batches of all groups at once on a pool of ``nthread`` threads,
            one thread per batch (default: when there are several groups); False steps
            group after group, each batch on ``nthread`` threads. ``pooled`` says which.
            Backend "warp" never pools (Warp runs its own launches).
        backend, device: ``TransportBatch``'s, for every group.
    """

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(self, scenario="paper", num_envs: int = 32, copies: dict[int, int] | None = None,
                 seed: int = 0, nthread: int | None = None, stagger: bool = False,
                 pool: bool | None = None, backend: str = "c", device: str | None = None):
        source = config_source(scenario)
        if copies is None:
            copies = assign_copies(source, num_envs)
        else:  # an N given no copies has no group
            copies = {n: c for n, c in copies.items() if check_int_range(f"copies[{n}]", c, 0)}
            if not copies:
                raise ConfigError("copies must give at least one N a copy, got none")
        total = sum(copies.values())
        self.nthread = default_nthread() if nthread is None else check_int_range("nthread", nthread, 1)
        # Several groups: every batch steps on one thread, and a pool of nthread Python
        # threads runs the batches of all groups at once (Batch.step releases the GIL),
        # rather than each small batch handing its few copies to nthread threads in turn.
        if pool is None:
            pool = len(copies) > 1 and self.nthread > 1 and backend == "c"
        elif pool and backend != "c":
            raise ConfigError(f"pool must be false or None with backend={backend!r}, got {pool!r}")
        self.pooled = bool(pool)
        self._pool = ThreadPoolExecutor(self.nthread) if pool else None
        per_batch = 1 if self._pool is not None else self.nthread
        batch = batch_class(backend)
        self.groups: list[TransportBatch] = []
        start = 0
        for n in sorted(copies):
            fractions = ((start + np.arange(copies[n]) + 1) / total if stagger else None)
            self.groups.append(batch(scenario, n, copies[n], seed, per_batch, start, fractions,
                                     backend=backend, device=device))
            start += copies[n]
        self.n_copies = total
        self.copies = dict(copies)
        self._track_team_state = False
        widths = [g.n * g.num_envs for g in self.groups]
        self._bounds = np.concatenate([[0], np.cumsum(widths)])
        self.num_envs = int(self._bounds[-1])
        # (S,) copy index (global) of every slot, for per-copy -> per-slot broadcasts.
        self.slot_copy = np.repeat(np.arange(total), [g.n for g in self.groups for _ in range(g.num_envs)])
        self._seed = seed
        self._started = False
        one = observation_space(TransportConfig())
        low, high = one.low, one.high
        self.single_observation_space = one
        self.single_action_space = spaces.Box(-1.0, 1.0, (len(ACTION_FIELDS),), dtype=np.float32)
        self.observation_space = spaces.Box(np.tile(low, (self.num_envs, 1)),
                                            np.tile(high, (self.num_envs, 1)), dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (self.num_envs, len(ACTION_FIELDS)), dtype=np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start every copy's next episode; ``seed`` restarts the copies' seed streams."""
        if seed is None and not self._started:
            seed = self._seed
        self._started = True
        obs = np.concatenate([g.reset(seed).reshape(-1, len(OBS_FIELDS)) for g in self.groups])
        return obs, {}

    def step(self, actions: np.ndarray):
        actions = _numbers(actions, (self.num_envs, len(ACTION_FIELDS)))
        if actions.shape != (self.num_envs, len(ACTION_FIELDS)):
            raise ActionError(f"actions must have shape ({self.num_envs}, {len(ACTION_FIELDS)}), "
                              f"got {actions.shape}")
        # Every group's actions are checked before any group changes: a refused step leaves
        # all of them as they were.
        acts = [g._checked_actions(actions[a:b].reshape(g.num_envs, g.n, -1))
                for g, a, b in zip(self.groups, self._bounds[:-1], self._bounds[1:], strict=True)]
        for g, act in zip(self.groups, acts, strict=True):
            g._apply_events(act)
        if self._pool is None:
            parts = [g._advance(act) for g, act in zip(self.groups, acts, strict=True)]
        else:
            jobs = [job for g, act in zip(self.groups, acts, strict=True) for job in g._physics_jobs(act)]
            # All physics first, then all Python: finishing a group while the pool steps the
            # others measured 1.07-1.2x slower, most likely because the pool's threads wait
            # between batches for the GIL that the finishing main thread holds (not confirmed).
            for future in [self._pool.submit(job) for job in jobs]:
                future.result()
            parts = [g._finish(act) for g, act in zip(self.groups, acts, strict=True)]
        obs = np.concatenate([p[0].reshape(-1, len(OBS_FIELDS)) for p in parts])
        per_copy = [np.concatenate([p[i] for p in parts]) for i in (1, 2, 3)]
        reward, terminated, truncated = (x[self.slot_copy] for x in per_copy)
        done = terminated | truncated
        info: dict[str, Any] = {
            "reward_terms": {name: np.concatenate([p[4]["reward_terms"][name] for p in parts])[self.slot_copy]
                             for name in task.REWARD_TERMS},
            "termination_code": np.concatenate([p[4]["termination_code"] for p in parts])[self.slot_copy],
            "episode_seed": np.concatenate([p[4]["seed"] for p in parts])[self.slot_copy],
        }
        if done.any():
            final = np.zeros_like(obs)
            for p, a, b in zip(parts, self._bounds[:-1], self._bounds[1:], strict=True):
                if "final_obs" in p[4]:
                    final[a:b] = p[4]["final_obs"].reshape(-1, len(OBS_FIELDS))
            info["final_obs"], info["_final_obs"] = final, done
            if self._track_team_state:
                ended = [p[4].get("final_team_state", g.team_state)
                         for p, g in zip(parts, self.groups, strict=True)]
                info["final_team_state"] = self._slot_team_state(ended)
        return obs, reward.astype(np.float64), terminated, truncated, info

    @property
    def track_team_state(self) -> bool:
        """Keep every copy's global state (``team_state``, ``infos["final_team_state"]``);
        off by default. Set before ``reset``."""
        return self._track_team_state

    @track_team_state.setter
    def track_team_state(self, on: bool) -> None:
        self._track_team_state = bool(on)
        for g in self.groups:
            g.track_team_state = self._track_team_state

    def team_state(self) -> dict[str, np.ndarray]:
        """Every slot's global state now, after any autoreset (``TEAM_STATE_FIELDS``, per
        slot): its copy's payload CoM (S, 2), velocity (S, 2), yaw rate (S,) and target
        (S,), and its own robot's core position (S, 2) and grasp force (S, 3). With
        ``track_team_state``; ``infos["final_team_state"]`` holds the same, at the end of
        the episodes that ended on a step."""
        return self._slot_team_state([g.team_state for g in self.groups])

    def _slot_team_state(self, per_group: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
        out = {}
        for name in TEAM_STATE_FIELDS:
            parts = [state[name] for state in per_group]
            if name in ("robot_positions", "grasp_forces"):  # (K, N, d) -> (K * N, d)
                out[name] = np.concatenate([x.reshape(-1, x.shape[-1]) for x in parts])
            else:  # per copy -> per slot
                out[name] = np.concatenate(parts)[self.slot_copy]
        return out

    def close_extras(self, **kwargs: Any) -> None:
        # __init__ may have refused its arguments before these exist, and gymnasium < 1.3
        # (RLlib's pin) still closes such an object as it is collected.
        pool = getattr(self, "_pool", None)
        if pool is not None:
            pool.shutdown()
        for g in getattr(self, "groups", ()):
            for shell in g.shells:
                if shell is not None:
                    shell.close()

