"""SuperSuit's vector env for stable-baselines3, with what it gets wrong fixed.

``supersuit.concat_vec_envs_v1(..., base_class="stable_baselines3")`` returns an
``SB3VecEnvWrapper`` that

* has no ``seed()``: ``PPO(..., seed=s)`` calls ``env.seed(s)``, which ends in
  ``AttributeError: 'ConcatVecEnv' object has no attribute 'seed'``;
* folds truncation into ``done`` and drops it, so SB3 never sees
  ``info["TimeLimit.truncated"]`` and treats every time-limit ending as a true termination
  (no bootstrap from the value of the terminal observation);
* builds its copies by cloudpickling one env, generator state and all, so unseeded
  (``PPO(..., seed=None)`` never calls ``seed()``) every copy draws the same episodes;

and its ``MarkovVectorEnv`` (``pettingzoo_env_to_vec_env_v1``) writes the automatic reset's
infos over the last step's, so the infos of an episode's last step read as a reset's: all
``reward_<term>`` 0 and ``termination_code`` 0, whatever ended it.

``SB3VecEnv`` is that wrapper with a ``seed()`` that reaches the next ``reset`` (SuperSuit
gives copy ``i`` the seed ``s + i``; unseeded, the first reset draws ``s`` from fresh
entropy) and a ``step_wait`` that sets ``TimeLimit.truncated``
as SB3's own vector envs do; ``KeepLastStepInfos`` keeps the last step's infos (the
automatic reset's are in its ``auto_reset_infos``). Each agent is one SB3 env, and every
agent's ``terminal_observation`` is its own, because the env gives each agent its own dict.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import supersuit as ss
from supersuit.vector.markov_vector_wrapper import MarkovVectorEnv
from supersuit.vector.sb3_vector_wrapper import SB3VecEnvWrapper


def supersuit_sb3_vec_env(par_env: Any, num_vec_envs: int = 1, num_cpus: int = 0) -> SB3VecEnv:
    """``pettingzoo_env_to_vec_env_v1`` + ``concat_vec_envs_v1(..., base_class=
    "stable_baselines3")``, as SuperSuit's tutorials build it, wrapped in ``SB3VecEnv``.

    ``num_vec_envs`` copies of ``par_env`` (N agents each) give ``num_vec_envs * N`` SB3 envs.
    """
    vec = ss.concat_vec_envs_v1(KeepLastStepInfos(par_env), num_vec_envs, num_cpus=num_cpus,
                                base_class="stable_baselines3")
    return SB3VecEnv(vec.venv)


class KeepLastStepInfos(MarkovVectorEnv):
    """``pettingzoo_env_to_vec_env_v1``'s vector env, minus the reset infos it writes over the
    last step's (module doc)."""

    def __init__(self, par_env):
        super().__init__(par_env)
        self._in_step = False
        self.auto_reset_infos: list[dict] = []

    def step(self, actions):
        self._in_step = True
        try:
            return super().step(actions)
        finally:
            self._in_step = False

    def reset(self, seed=None, options=None):
        observations, infos = super().reset(seed=seed, options=options)
        if self._in_step:  # the automatic reset at an episode's end, from inside step()
            self.auto_reset_infos = infos
            infos = [{} for _ in infos]
        return observations, infos


class SB3VecEnv(SB3VecEnvWrapper):
    """SuperSuit's ``SB3VecEnvWrapper`` with ``seed()`` and ``TimeLimit.truncated`` (module doc)."""

    def __init__(self, venv):
        super().__init__(venv)
        self._seed: int | None = None
        self._started = False

    def seed(self, seed: int | None = None) -> list[int | None]:
        self._seed = seed
        return [None if seed is None else seed + i for i in range(self.num_envs)]

    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._seed = seed
        if self._seed is None and not self._started:
            # The copies are cloudpickled from one env, generator state and all: unseeded,
            # every copy would draw the same episodes. A fresh base seed sets them apart,
            # as SB3's own vector envs' separately made envs are.
            self._seed = int(np.random.SeedSequence().generate_state(1)[0])
        self._started = True
        observations, self.reset_infos = self.venv.reset(seed=self._seed, options=options)
        self._seed = None  # a seed is used once, as in SB3's own vector envs
        return observations

    def step_wait(self):
        observations, rewards, terminations, truncations, infos = self.venv.step_wait()
        terminations = np.asarray(terminations, dtype=bool)
        truncations = np.asarray(truncations, dtype=bool)
        dones = terminations | truncations
        for i in np.flatnonzero(dones):
            infos[i]["TimeLimit.truncated"] = bool(truncations[i] and not terminations[i])
        return observations, rewards, dones, infos
