"""The batched vector env as a TorchRL ``EnvBase``: one batch entry per robot, torch tensors on a device.

``TorchVectorEnv`` runs K copies of one N on a ``TransportBatch`` (backend "c") or ``WarpBatch`` ("warp")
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

Where the task runs. By default where the batch runs it: numpy on the host (the warp
backend copies the step's inputs there), then to ``device``. With ``device_task=True``
(backend "warp", one mjw Data in copy order, i.e. a fixed payload) observations, rewards
and terminations are computed by the same task functions on torch tensors aliasing the
mjw arrays (``wp.to_torch``), on the physics' device; the host keeps what is per copy and
rare or serial by contract: resets (the serial env's, then copied into the world), events,
sensor noise (each copy's own generator), MuJoCo's payload-floor collision test for the
copies the pre-filter cannot clear, and the clock. Each step then moves only the actions,
the targets and (K,) flags between host and device.
"""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from transport_env import task
from transport_env.env import ACTION_FIELDS
from transport_env.errors import ConfigError, check_int_range
from transport_env.observation import OBS_FIELDS, build_observations, sensor_noise
from transport_env.physics import PayloadExtent
from transport_env.vector import batch_class, hold_unstable

_UNSTABLE = task.TERMINATION_CODES[task.UNSTABLE]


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
        device: the torch device of the tensors (default CPU; with ``device_task``, the
            Warp device's).
        device_task: compute the task on the physics' device (module docstring).
    """

    def __init__(self, scenario="paper", n_robots: int = 8, num_envs: int = 8, seed: int = 0,
                 backend: str = "warp", warp_device: str | None = None,
                 device: str | torch.device | None = None, device_task: bool = False):
        extra = {"device": warp_device} if backend == "warp" else {}
        self.batch = batch_class(backend)(scenario, n_robots, num_envs, seed=seed, backend=backend, **extra)
        self.device_task = bool(device_task)
        if self.device_task:
            import warp as wp

            if backend != "warp":
                raise ConfigError(f"device_task=True needs backend='warp', got backend={backend!r}")
            physics_device = wp.device_to_torch(self.batch.device)
            if device is not None and torch.device(device) != torch.device(physics_device):
                raise ConfigError(f"device must be the physics' device {physics_device} with "
                                  f"device_task=True, got {device}")
            device = physics_device
            self.batch.host_task = False
        device = "cpu" if device is None else device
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
            # The device step's memory: last observations (an unstable copy repeats them) and actions.
            self._last_obs_t, self._last_act = self._obs.reshape(self.k, self.n, -1), None
        # Partial: the batch made the next episodes' observations in the step that ended them.
        slots = self.batch_size[0]
        false = torch.zeros((slots, 1), dtype=torch.bool, device=self.device)
        code = torch.zeros((slots, 1), dtype=torch.int64, device=self.device)
        return TensorDict({"observation": self._obs.clone(), "done": false, "terminated": false.clone(),
                           "truncated": false.clone(), "termination_code": code},
                          batch_size=self.batch_size, device=self.device)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        if self.device_task:
            return self._device_step(tensordict)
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

    # ------------------------------------------------------------------ the task on the device
    def _device_state(self):
        """Torch views of the one mjw Data's arrays, and the per-copy constants as tensors
        (rebuilt when the batch rebuilds its Data, at resets)."""
        import warp as wp

        b = self.batch
        (group,) = b._groups.values()
        if not np.array_equal(group.copies, np.arange(self.k)):
            raise ConfigError("device_task=True needs every copy in one mjw Data (a fixed payload structure)")
        if getattr(self, "_state_of", None) is not group.data:
            self._state_of = group.data
            names = ("qpos", "qvel", "xquat", "xpos", "xipos")
            self._t = {name: wp.to_torch(getattr(group.data, name)) for name in names}
        return self._t

    def _as(self, value, dtype=torch.float64):
        return torch.as_tensor(value, dtype=dtype, device=self.device)

    def _device_step(self, tensordict: TensorDictBase) -> TensorDictBase:
        from transport_env.warp_backend import quat_to_mat

        b, k, n, dev = self.batch, self.k, self.n, self.device
        # Actions to the host for the batch's own checks, clipping and events (K N 3 numbers).
        act = b._apply_events(b._checked_actions(
            tensordict.get("action").detach().to("cpu", torch.float64).numpy().reshape(k, n, -1)))
        for job in b._physics_jobs(act):
            job()
        t = self._device_state()
        act_t = self._as(act)
        b.steps += 1
        b._update_targets()
        new_bad = self._as(b._bad - b._bad_acc)
        b._bad_acc = b._bad.copy()
        phys = b.physics
        qpos, qvel = t["qpos"], t["qvel"]
        xmat = torch.empty((*t["xquat"].shape[:-1], 9), dtype=t["xquat"].dtype, device=dev)
        quat_to_mat(t["xquat"], xmat)
        finite = torch.isfinite(qpos).all(-1) & torch.isfinite(qvel).all(-1)
        heading, yaw_rate, forward, arm, arm_rate, upright = phys.proprioception_of(xmat, qpos, qvel)
        extent = PayloadExtent(*(self._as(f) for f in b._extent))
        maybe = self._as(b._end_on_ground, torch.bool) & finite & phys.payload_floor_possible_of(qpos, extent)
        grounded = maybe.clone()
        for c in torch.nonzero(maybe).flatten().tolist():  # MuJoCo's collision, on the host: rare
            grounded[c] = b.shells[c].physics.payload_floor_contact_at(qpos[c].cpu().numpy())
        code = task.termination_code(
            finite, phys.peak_speed_of(qvel, self._as(b._wheel_radius)), new_bad, upright.amin(-1),
            phys.payload_drop_of(t["xpos"], self._as(b._grasp_height)), self._as(b._tip_cos),
            self._as(b._drop_limit), payload_grounded=grounded)
        unstable = code == _UNSTABLE
        target_speed, target_heading = self._as(b.target_speed), self._as(b.target_heading)
        measured = [heading - target_heading[:, None], yaw_rate, forward, arm, arm_rate]
        noisy = np.flatnonzero((b._noise > 0.0) & ~unstable.cpu().numpy())
        if noisy.size:  # each copy's own generator, in the serial env's order
            noise = np.zeros((len(measured), k, n))
            for c in noisy:
                noise[:, c] = sensor_noise(b.shells[c]._rng, n, float(b._noise[c]))
            noise_t = self._as(noise)
            measured = [m + noise_t[i] for i, m in enumerate(measured)]
        obs = build_observations(*measured, target_speed[:, None], b._space)
        vel, omega = phys.payload_motion_of(xmat, qvel, t["xpos"], t["xipos"])
        first = self._as(b._first, torch.bool)[:, None, None]
        last_act = getattr(self, "_last_act", None)
        previous = act_t if last_act is None else torch.where(first, act_t, last_act)
        motion = task.PayloadMotion(vel[:, :2], omega[:, 2])
        terms = task.reward_terms(motion, target_speed, target_heading, act_t, arm, self._as(b._arm_limit),
                                  self._weights(), previous_actions=previous)
        reward = hold_unstable(obs, self._last_obs_t, terms, unstable)
        self._last_act = act_t
        b._first[:] = False
        terminated = code > 0
        truncated = ~terminated & self._as(b.steps >= b._max_steps, torch.bool)
        done = (terminated | truncated).cpu().numpy()
        last = obs
        if done.any():  # the host resets the ended copies: the serial env's resets
            ended = np.flatnonzero(done)
            first_obs = np.empty((k, n, len(OBS_FIELDS)), dtype=np.float32)
            b._reset_copies(ended, first_obs)
            b._refresh_views()
            obs = obs.clone()
            obs[self._as(ended, torch.int64)] = self._as(first_obs[ended], torch.float32)
        self._last_obs_t = obs
        self._obs = obs.reshape(-1, len(OBS_FIELDS))
        def per_robot(value: torch.Tensor) -> torch.Tensor:
            return torch.repeat_interleave(value, n).unsqueeze(-1)

        return TensorDict({"observation": last.reshape(-1, len(OBS_FIELDS)).clone(),
                           "reward": per_robot(reward.to(torch.float32)),
                           "done": per_robot(terminated | truncated), "terminated": per_robot(terminated),
                           "truncated": per_robot(truncated),
                           "termination_code": per_robot(code.to(torch.int64))},
                          batch_size=self.batch_size, device=dev)

    def _weights(self):
        """The copies' reward weights: one ``RewardWeights``, or each field as a tensor."""
        weights = self.batch._weights_all
        if not hasattr(weights, "__dataclass_fields__"):
            weights = type(weights)(**{name: self._as(value) for name, value in vars(weights).items()})
        return weights

