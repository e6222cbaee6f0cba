"""``BatchedVecEnv``: ``transport_env.vector`` as a stable-baselines3 ``VecEnv`` for one shared
policy, and ``ScaledReward``, the reward factor PPO learns through.

Slots. Every robot of every env copy is one VecEnv slot; all slots share one policy
(parameter sharing, as the robots are identical and observe only themselves). Copies
keep one N each (``transport_env.vector.assign_copies`` splits them over the N of
``ConfigSource.n_range`` in proportion to the scenario's draws), so
``num_envs = sum_k N_k``, every sample is a real robot and nothing is padded. Each slot
observes a ``Box(7,)``: the env's observation, then ``memory``'s two integrals, then, with
``residual``, its own adaptive controller's action (``agents.residual.RESIDUAL_FIELDS``),
and last, with ``critic``, the centralised critic's ``agents.critic_features.CRITIC_FIELDS``,
which only the value network reads. It acts with ``Box(-1, 1, (3,))``. All copies step in
one process on ``mujoco.batch`` threads; there are no workers and no pipes.

Episode ends. All robots of a copy end together. On that step each of its slots' info
has ``terminal_observation`` (its last observation; the returned one is already the next
episode's first, the same-step autoreset SB3 expects) and ``TimeLimit.truncated`` (True
iff the time limit ended it and no termination did), so SB3 bootstraps time-limit ends
with V(terminal observation). The copy's first slot alone also carries, once per
episode, ``episode`` = {r: team return, l: length, t: wall s since start} (what SB3's
``ep_rew_mean``/``ep_len_mean`` read; one entry per episode, not N, so episodes with
more robots do not weigh more), ``episode_reward_terms`` (per-episode sums of the env's
named reward terms, which add up to r), ``n_robots``, ``termination_reason`` and
``episode_seed``.

Staggering. Copies that start together with a fixed episode length would all end, and
reset to t = 0, on the same step, so every rollout batch would hold the same phase of
the episode. With ``stagger=True`` (the default) the first episode of copy k after each
seed is cut to (k + 1) / K of its duration: a time-limit end, bootstrapped like any
other, after which the copies' episodes stay evenly spread in phase.

Seeding. ``seed(base)`` (SB3 calls it with the model's seed) gives copy k the seed
``base + k`` from the next ``reset()``; its episodes are the scenario's episodes of its
N in the order its seed stream (``transport_env.vector.episode_seed``) draws them. The
same base seed reproduces every episode of every copy bit for bit.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper
from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices, VecEnvObs, VecEnvStepReturn

from agents.config_source import ConfigSource
from agents.critic_features import CRITIC_FIELDS, INTERNAL_FORCE_SCALE_N, critic_features, internal_forces
from agents.memory import MemorySpec, VelocityErrorMemory, memory_space, obs_dim
from agents.residual import RESIDUAL_FIELDS, ResidualSpec, law_controller, same_law
from transport_env.errors import ConfigError
from transport_env.task import REWARD_TERMS, TERMINATION_REASONS
from transport_env.vector import TransportVectorEnv, assign_copies


class BatchedVecEnv(VecEnv):
    """Transport env copies on ``mujoco.batch`` as ``sum_k N_k`` SB3 slots (module docstring).

    Args:
        source: where each episode's config comes from.
        n_copies: env copies K.
        seed: base seed; copy k starts at ``seed + k``.
        stagger: cut the first episode of copy k after each seed to (k + 1) / K of its
            duration.
        memory: append each robot's velocity-error integrals (``agents.memory``).
        nthread: ``mujoco.batch`` threads (default: the available cores).
        critic: append each robot's view of the team's global state
            (``agents.critic_features``), for a centralised critic.
        residual: the slots act as residuals on the adaptive law (``agents.residual``):
            one controller runs every slot, its actions are appended to the actor's input
            (after the memory), and a slot's action is its correction.
        internal_force_weight: a training-only reward term, minus this weight times the
            team's internal force (``critic_features.internal_forces``, over
            ``INTERNAL_FORCE_SCALE_N``) each step; logged as ``internal_force``.

    A slot's input is, in order: the env's observation, the memory, the law's action,
    the critic's features; ``actor_dim`` counts all but the last.
    """

    def __init__(self, source: ConfigSource, n_copies: int, seed: int = 0, stagger: bool = True,
                 memory: MemorySpec | None = None, nthread: int | None = None, critic: bool = False,
                 residual: ResidualSpec | None = None, internal_force_weight: float = 0.0):
        copies = assign_copies(source, n_copies)
        lo, hi = source.n_range
        copies = {n: c for n, c in copies.items() if lo <= n <= hi}
        self.venv = TransportVectorEnv(source, copies=copies, seed=seed, nthread=nthread, stagger=stagger)
        self.critic = bool(critic)
        self.internal_force_weight = float(internal_force_weight)
        self.venv.track_team_state = self.critic or self.internal_force_weight > 0.0
        self.residual = residual
        self.source = source
        self.n_copies = self.venv.n_copies
        self.max_robots = max(copies)
        self.memory_spec = memory
        self.actor_dim = obs_dim(memory) + (len(RESIDUAL_FIELDS) if residual is not None else 0)
        self.obs_dim = self.actor_dim + (len(CRITIC_FIELDS) if self.critic else 0)
        slots = self.venv.num_envs
        self.memory = None if memory is None else VelocityErrorMemory(memory, slots)
        self._law = None  # the residual's controller, built at reset from the first config
        self._law_actions = np.zeros((slots, len(RESIDUAL_FIELDS)))
        self._slot_copy = self.venv.slot_copy
        first = np.concatenate([[0], np.cumsum(np.bincount(self._slot_copy))[:-1]])
        self._first_slot = first  # (K,) first slot of each copy
        self._n = np.bincount(self._slot_copy)  # (K,) N of each copy
        self._seed = seed
        self._pending_seed: int | None = seed
        self._return = np.zeros(self.n_copies)
        self._length = np.zeros(self.n_copies, dtype=np.int64)
        names = REWARD_TERMS + (("internal_force",) if self.internal_force_weight > 0.0 else ())
        self._terms = {name: np.zeros(self.n_copies) for name in names}
        self.agent_steps = 0
        self.slot_steps = 0
        self.step_wall_s = 0.0
        self.physics_s = 0.0
        self._start_time = time.perf_counter()
        self._actions: np.ndarray | None = None
        space = memory_space(self.venv.single_observation_space, memory)
        for extra, bound in ((len(RESIDUAL_FIELDS) if residual is not None else 0, 1.0),
                             (len(CRITIC_FIELDS) if self.critic else 0, np.inf)):
            wide = np.full(extra, bound, dtype=np.float32)
            space = spaces.Box(np.concatenate([space.low, -wide]), np.concatenate([space.high, wide]),
                               dtype=np.float32)
        super().__init__(slots, space, self.venv.single_action_space)

    # ------------------------------------------------------------------ VecEnv API
    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        if seed is None:
            seed = int(np.random.randint(0, np.iinfo(np.uint32).max, dtype=np.uint32))  # noqa: NPY002
        self._pending_seed = int(seed)
        return [seed + k for k in range(self.n_copies)]

    def reset(self) -> VecEnvObs:
        start = time.perf_counter()
        raw, _ = self.venv.reset(seed=self._pending_seed)
        self.physics_s += time.perf_counter() - start
        self._check_episodes()
        self._pending_seed = None
        self._return[:] = 0.0
        self._length[:] = 0
        for value in self._terms.values():
            value[:] = 0.0
        self.reset_infos = [{} for _ in range(self.num_envs)]
        obs = raw
        if self.memory is not None:
            self.memory.reset(self.num_envs)
            obs = self.memory.augment(raw)
        if self.residual is not None:
            self._law.reset()
            self._law_actions = self._law.act_rows(raw)
            obs = np.concatenate([obs, self._law_actions.astype(np.float32)], axis=1)
        return self._with_critic(obs, raw, self.venv.team_state() if self.critic else None)

    def _with_critic(self, obs: np.ndarray, raw: np.ndarray, team: dict | None,
                     internal: np.ndarray | None = None) -> np.ndarray:
        """``obs`` with the critic's features appended (``critic`` only)."""
        if not self.critic:
            return obs
        return np.concatenate([obs, critic_features(team, raw, self._slot_copy, internal)], axis=1)

    def step_async(self, actions: np.ndarray) -> None:
        self._step_started = time.perf_counter()
        actions = np.asarray(actions, dtype=np.float32).reshape(self.num_envs, -1)
        if self.residual is not None:
            actions = self.residual.combine(self._law_actions, actions).astype(np.float32)
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        start = time.perf_counter()
        raw, reward, terminated, truncated, info = self.venv.step(self._actions)
        self.physics_s += time.perf_counter() - start
        done = terminated | truncated
        slots = np.flatnonzero(done)
        final = info.get("final_obs")
        team = self.venv.team_state() if self.venv.track_team_state else None
        # Each team state's internal forces, once: the reward term and the critic share them.
        internal = internal_final = None
        if team is not None:
            internal = internal_forces(team, self._slot_copy)
            if slots.size:
                internal_final = internal_forces(info["final_team_state"], self._slot_copy)
        if self.internal_force_weight > 0.0:
            # The step's force: for the copies that ended, their final state's.
            force = internal.copy()
            if slots.size:
                force[slots] = internal_final[slots]
            # A blown-up copy's forces may be NaN; its step earns nothing anyway.
            penalty = -self.internal_force_weight * np.nan_to_num(force) / INTERNAL_FORCE_SCALE_N
            reward = reward + penalty
            self._terms["internal_force"] += penalty[self._first_slot]
        first = self._first_slot
        self._return += reward[first]
        self._length += 1
        for name in REWARD_TERMS:
            self._terms[name] += info["reward_terms"][name][first]
        if slots.size:
            self._check_episodes()  # the new episodes' configs
        # The actor's input, part by part, for every slot (obs) and for the ended slots'
        # last observation (terminal).
        obs, terminal = raw, (final[slots] if slots.size else None)
        if self.memory is not None:
            if slots.size:
                live = np.flatnonzero(~done)
                out = np.empty((self.num_envs, obs_dim(self.memory_spec)), dtype=np.float32)
                out[live] = self.memory.augment(raw[live], live)
                terminal = self.memory.augment(final[slots], slots)
                self.memory.state[slots] = 0.0
                out[slots] = self.memory.augment(raw[slots], slots)
                obs = out
            else:
                obs = self.memory.augment(raw)
        if self.residual is not None:
            if slots.size:
                at_end = self._law.act_rows(final[slots], slots)
                terminal = np.concatenate([terminal, at_end.astype(np.float32)], axis=1)
                self._law.forget(slots)  # their next act_rows starts the new episode afresh
            self._law_actions = self._law.act_rows(raw)
            obs = np.concatenate([obs, self._law_actions.astype(np.float32)], axis=1)
        obs = self._with_critic(obs, raw, team, internal)
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        if slots.size:
            if self.critic:
                ended = critic_features(info["final_team_state"], final, self._slot_copy,
                                        internal_final)[slots]
                terminal = np.concatenate([terminal, ended], axis=1)
            for j, s in enumerate(slots):
                infos[s] = {"terminal_observation": terminal[j],
                            "TimeLimit.truncated": bool(truncated[s] and not terminated[s])}
            self._episode_infos(infos, np.flatnonzero(done[first]), info)
        self.agent_steps += self.num_envs
        self.slot_steps += self.num_envs
        self.step_wall_s += time.perf_counter() - self._step_started
        return obs, reward.astype(np.float32), done, infos

    def _check_episodes(self) -> None:
        """Refuse episodes that the memory or the residual's controller cannot serve."""
        self._check_memory_dt()
        if self.residual is None:
            return
        configs = [config for group in self.venv.groups for config in group.configs]
        if self._law is None:
            self._law = law_controller(configs[0])
            self._law_config = configs[0]
        for config in configs:
            if not same_law(config, self._law_config):
                raise ConfigError("residual: every training episode must have the same robot design "
                                  "and control_dt (one adaptive controller runs every slot); "
                                  f"got {config.robot} at {config.control_dt} s against "
                                  f"{self._law_config.robot} at {self._law_config.control_dt} s")

    def _check_memory_dt(self) -> None:
        """The memory integrates at its spec's ``control_dt``: refuse an episode that steps
        at another."""
        if self.memory_spec is not None:
            for group in self.venv.groups:
                for config in group.configs:
                    self.memory_spec.check_control_dt(config.control_dt)

    def _episode_infos(self, infos: list[dict[str, Any]], ended: np.ndarray, info: dict) -> None:
        now = round(time.perf_counter() - self._start_time, 6)
        codes = info["termination_code"]
        for c in ended:
            slot = int(self._first_slot[c])
            code = int(codes[slot])
            infos[slot].update({
                "episode": {"r": float(self._return[c]), "l": int(self._length[c]), "t": now},
                "episode_reward_terms": {name: float(v[c]) for name, v in self._terms.items()},
                "n_robots": int(self._n[c]),
                "termination_reason": None if code == 0 else TERMINATION_REASONS[code - 1],
                "episode_seed": int(info["episode_seed"][slot]),
            })
            self._return[c] = 0.0
            self._length[c] = 0
            for value in self._terms.values():
                value[c] = 0.0

    def close(self) -> None:
        self.venv.close()

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """Per slot: ``render_mode`` (None), ``n_robots`` or ``config`` of the slot's copy."""
        copies = self._slot_copy[list(self._get_indices(indices))]
        if attr_name == "render_mode":
            return [None] * len(copies)
        groups = [(g, k) for g in self.venv.groups for k in range(g.num_envs)]
        if attr_name == "n_robots":
            return [groups[c][0].n for c in copies]
        if attr_name == "config":
            return [groups[c][0].configs[groups[c][1]] for c in copies]
        raise AttributeError(f"BatchedVecEnv slots have no attribute {attr_name!r}")

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        raise AttributeError("BatchedVecEnv's copies share one batch; set_attr is not supported")

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs):
        raise AttributeError("BatchedVecEnv's copies share one batch; env_method is not supported")

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False] * len(list(self._get_indices(indices)))

    # ------------------------------------------------------------------ extras
    @property
    def n_robots(self) -> np.ndarray:
        """(n_copies,) N of each copy (fixed for the copy's life)."""
        return self._n.copy()

    def physics_stats(self) -> dict[str, float]:
        """Wall time inside the vector env's step/reset, and the TransportEnvs built (one
        per copy and config change)."""
        return {"physics_s": self.physics_s, "builds": float(sum(g.builds for g in self.venv.groups))}


class ScaledReward(VecEnvWrapper):
    """Multiplies the rewards PPO learns from by a constant; infos (episode returns) stay raw.

    A transport step earns up to 2, so undiscounted-scale value targets reach
    2 / (1 - gamma) = 200 at gamma 0.99; scaling by ~(1 - gamma) keeps them O(1), which
    keeps the value loss from dominating the gradient-norm clip shared with the policy.
    """

    def __init__(self, venv: VecEnv, scale: float):
        super().__init__(venv)
        self.scale = float(scale)

    def reset(self) -> VecEnvObs:
        return self.venv.reset()

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, dones, infos = self.venv.step_wait()
        return obs, rewards * np.float32(self.scale), dones, infos
