"""The batched vector env as a TorchRL ``EnvBase``: one batch entry per robot, torch tensors on a device.

``TorchVectorEnv`` runs K copies of one N on a ``TransportBatch`` (backend "c" or "warp")
and speaks TorchRL: a batch of S = K N robots, one shared policy for all of them, as
single-agent learners (TorchRL's PPO among them) expect. TorchRL's own ``GymWrapper``
does not take ``TransportVectorEnv`` as it stands (gymnasium's reset infos differ from
its step infos, and this TorchRL's primer for batched envs refuses the specs), so the
env speaks TorchRL's protocol itself, with TorchRL's specs.

Resets. The batch autoresets in the step that ends an episode (same-step); TorchRL wants
the last observation in ``("next", "observation")`` and the first of the next episode
from a partial ``reset`` (``"_reset"`` mask), which the collector makes. So the step
returns ``infos["final_obs"]`` for the robots of the copies that ended, and ``_reset``
returns the observations the batch already made for their next episodes (for every
other robot, its current observation): each episode, seed and all, is the batch's.

The physics and the task run where the batch runs them (numpy on the host; the warp
backend's physics on its Warp device); observations, rewards and flags then go to
``device`` (the learner's).
"""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from transport_env.env import ACTION_FIELDS
from transport_env.errors import check_int_range
from transport_env.observation import OBS_FIELDS
from transport_env.vector import TransportBatch


class TorchVectorEnv(EnvBase):
    """K copies of one N as a TorchRL batch of S = K N robots (module docstring).

    Keys: ``observation`` (S, 7) float32 (``OBS_FIELDS``); ``action`` (S, 3) in [-1, 1]
    (clipped, ``ACTION_FIELDS``); ``reward`` (S, 1), each robot its team's; ``done``,
    ``terminated``, ``truncated`` (S, 1); ``termination_code`` (S, 1) (``task``'s codes).

    Args:
        scenario: ``TransportBatch``'s (a name, a config, seed -> config).
        n_robots: N.
        num_envs: K.
        seed: the first reset's base seed (``set_seed`` replaces it).
        backend, warp_device: the batch's ``backend`` and its ``device`` (backend "warp").
        device: the torch device of the tensors (default CPU).
    """

    def __init__(self, scenario="paper", n_robots: int = 8, num_envs: int = 8, seed: int = 0,
                 backend: str = "warp", warp_device: str | None = None, device: str | torch.device = "cpu"):
        extra = {"device": warp_device} if backend == "warp" else {}
        self.batch = TransportBatch(scenario, n_robots, num_envs, seed=seed, backend=backend, **extra)
        self.n, self.k = int(n_robots), self.batch.num_envs
        slots = self.n * self.k
        super().__init__(device=device, batch_size=torch.Size([slots]))
        self._seed = check_int_range("seed", seed, 0)
        self._reseed = True
        self._obs: torch.Tensor | None = None
        low = torch.as_tensor(self._box_bound("low"), device=self.device).expand(slots, len(OBS_FIELDS))
        high = torch.as_tensor(self._box_bound("high"), device=self.device).expand(slots, len(OBS_FIELDS))
        self.observation_spec = Composite(
            observation=Bounded(low=low.clone(), high=high.clone(), shape=(slots, len(OBS_FIELDS)),
                                dtype=torch.float32, device=self.device),
            shape=(slots,), device=self.device)
        self.action_spec = Bounded(low=-1.0, high=1.0, shape=(slots, len(ACTION_FIELDS)), dtype=torch.float32,
                                   device=self.device)
        self.reward_spec = Unbounded(shape=(slots, 1), dtype=torch.float32, device=self.device)
        flag = Categorical(2, shape=(slots, 1), dtype=torch.bool, device=self.device)
        self.done_spec = Composite(done=flag, terminated=flag.clone(), truncated=flag.clone(), shape=(slots,),
                                   device=self.device)
        self.observation_spec["termination_code"] = Unbounded(shape=(slots, 1), dtype=torch.int64,
                                                              device=self.device)

    def _box_bound(self, which: str) -> np.ndarray:
        from transport_env.config import TransportConfig
        from transport_env.observation import observation_space

        return getattr(observation_space(TransportConfig()), which)

    def _per_slot(self, per_copy: np.ndarray, dtype) -> torch.Tensor:
        """(K,) -> (S, 1): every robot of a copy gets its copy's value."""
        return torch.as_tensor(np.repeat(per_copy, self.n), dtype=dtype, device=self.device).unsqueeze(-1)

    def _flat(self, obs: np.ndarray) -> torch.Tensor:
        return torch.as_tensor(obs.reshape(-1, len(OBS_FIELDS)), device=self.device)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        partial = tensordict is not None and "_reset" in tensordict and self._obs is not None
        if not partial or self._reseed:
            # A full reset starts every copy's next episode (the first one from the seed).
            self._obs = self._flat(self.batch.reset(self._seed if self._reseed else None))
            self._reseed = False
        # Partial: the batch made the next episodes' observations in the step that ended them.
        slots = self.batch_size[0]
        false = torch.zeros((slots, 1), dtype=torch.bool, device=self.device)
        code = torch.zeros((slots, 1), dtype=torch.int64, device=self.device)
        return TensorDict({"observation": self._obs.clone(), "done": false, "terminated": false.clone(),
                           "truncated": false.clone(), "termination_code": code},
                          batch_size=self.batch_size, device=self.device)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get("action").detach().to("cpu", torch.float64).numpy()
        obs, reward, terminated, truncated, info = self.batch.step(action.reshape(self.k, self.n, -1))
        self._obs = self._flat(obs)
        last = self._obs
        if "final_obs" in info:
            ended = torch.as_tensor(np.repeat(info["_final_obs"], self.n), device=self.device)
            last = torch.where(ended.unsqueeze(-1), self._flat(info["final_obs"]), self._obs)
        term, trunc = self._per_slot(terminated, torch.bool), self._per_slot(truncated, torch.bool)
        return TensorDict({"observation": last.clone(), "reward": self._per_slot(reward, torch.float32),
                           "done": term | trunc, "terminated": term, "truncated": trunc,
                           "termination_code": self._per_slot(info["termination_code"], torch.int64)},
                          batch_size=self.batch_size, device=self.device)

    def _set_seed(self, seed: int | None) -> None:
        if seed is not None:
            self._seed = check_int_range("seed", seed, 0)
            self._reseed = True
