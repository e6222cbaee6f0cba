"""A short PPO run with TorchRL's implementation on ``TorchVectorEnv`` (the warp backend by default).

TorchRL's pieces, wired as its PPO tutorial wires them: ``Collector``, ``GAE``,
``ClipPPOLoss``, a ``ReplayBuffer`` sampled without replacement, a ``TanhNormal``
``ProbabilisticActor`` and a ``ValueOperator``. One policy is shared by every robot of
every copy (a batch entry per robot, as ``transport_env.wrappers.torch_vector`` lays them
out); each robot's reward is its team's. Episodes are cut to ``--duration-s`` so that a
short run sees many of them. A line of JSON per iteration, then a summary line:

    python scripts/torchrl_ppo.py --device cpu --envs 4 --iterations 20

The numbers of that run are in docs/gpu.md.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from dataclasses import dataclass

import torch
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torch import nn
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE

from transport_env.benchmark.scenarios import get_scenario
from transport_env.wrappers.torch_vector import TorchVectorEnv


@dataclass(frozen=True)
class Args:
    scenario: str = "paper"
    """Scenario name; its episodes are cut to ``duration_s``."""
    robots: int = 8
    """N."""
    envs: int = 4
    """K copies (K N batch entries)."""
    backend: str = "warp"
    """TransportBatch backend: "warp" or "c"."""
    device: str | None = "cpu"
    """Warp device of the physics (backend "warp")."""
    torch_device: str = "cpu"
    """Device of the networks and the tensors (with ``device_task``, the physics' device)."""
    device_task: bool = False
    """Compute the task on the physics' device (``TorchVectorEnv(device_task=True)``)."""
    duration_s: float = 2.0
    """Episode length, s."""
    iterations: int = 20
    """Collector batches."""
    steps_per_batch: int = 32
    """Control steps per collector batch (frames = steps x K x N)."""
    epochs: int = 4
    """PPO epochs over each batch."""
    minibatch: int = 256
    """Frames per gradient step."""
    lr: float = 3e-4
    gamma: float = 0.99
    lmbda: float = 0.95
    clip: float = 0.2
    entropy: float = 1e-3
    hidden: int = 64
    seed: int = 0


def parse(argv=None) -> Args:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    for name, field in Args.__dataclass_fields__.items():
        if isinstance(field.default, bool):
            p.add_argument(f"--{name.replace('_', '-')}", action="store_true")
            continue
        kind = {int: int, float: float}.get(type(field.default), str)
        p.add_argument(f"--{name.replace('_', '-')}", type=kind, default=field.default)
    values = vars(p.parse_args(argv))
    for name in ("robots", "envs", "iterations", "steps_per_batch", "epochs", "minibatch", "hidden"):
        if values[name] < 1:
            raise SystemExit(f"--{name.replace('_', '-')} must be >= 1, got {values[name]}")
    return Args(**values)


def main(argv=None) -> int:
    args = parse(argv)
    torch.manual_seed(args.seed)
    base = get_scenario(args.scenario)

    def short(seed: int):
        return base.config(seed).replace(duration_s=args.duration_s)

    env = TorchVectorEnv(short, args.robots, args.envs, seed=args.seed, backend=args.backend,
                         warp_device=args.device, device=args.torch_device, device_task=args.device_task)
    obs_dim = env.observation_spec["observation"].shape[-1]
    act_dim = env.action_spec.shape[-1]
    dev = torch.device(args.torch_device)

    # ---- networks: TorchRL modules
    policy_net = nn.Sequential(MLP(in_features=obs_dim, out_features=2 * act_dim, num_cells=[args.hidden] * 2,
                                   activation_class=nn.Tanh, device=dev), NormalParamExtractor())
    params = TensorDictModule(policy_net, in_keys=["observation"], out_keys=["loc", "scale"])
    actor = ProbabilisticActor(params, spec=env.action_spec, in_keys=["loc", "scale"],
                               distribution_class=TanhNormal, distribution_kwargs={"low": -1.0, "high": 1.0},
                               return_log_prob=True)
    critic = ValueOperator(MLP(in_features=obs_dim, out_features=1, num_cells=[args.hidden] * 2,
                               activation_class=nn.Tanh, device=dev), in_keys=["observation"])

    # ---- TorchRL's PPO
    frames = args.steps_per_batch * env.batch_size[0]
    collector = Collector(env, actor, frames_per_batch=frames, total_frames=frames * args.iterations,
                                  device=dev)
    advantage = GAE(gamma=args.gamma, lmbda=args.lmbda, value_network=critic, average_gae=True)
    loss = ClipPPOLoss(actor, critic, clip_epsilon=args.clip, entropy_coeff=args.entropy)
    minibatch = min(args.minibatch, frames)
    buffer = ReplayBuffer(storage=LazyTensorStorage(frames, device=dev), sampler=SamplerWithoutReplacement(),
                          batch_size=minibatch)
    optim = torch.optim.Adam(loss.parameters(), lr=args.lr)

    rewards = []
    start = time.perf_counter()
    for i, data in enumerate(collector):
        with torch.no_grad():
            advantage(data)
        buffer.extend(data.reshape(-1))
        for _ in range(args.epochs):
            for _ in range(frames // minibatch):
                out = loss(buffer.sample())
                total = out["loss_objective"] + out["loss_critic"] + out["loss_entropy"]
                optim.zero_grad()
                total.backward()
                nn.utils.clip_grad_norm_(loss.parameters(), 1.0)
                optim.step()
        collector.update_policy_weights_()
        reward = float(data["next", "reward"].mean())
        rewards.append(reward)
        ends = int(data["next", "done"].sum()) // args.robots
        print(json.dumps({"iteration": i, "frames": (i + 1) * frames, "mean_step_reward": reward,
                          "episodes_ended": ends, "wall_s": time.perf_counter() - start}), flush=True)
    collector.shutdown()
    head = sum(rewards[:3]) / len(rewards[:3])
    tail = sum(rewards[-3:]) / len(rewards[-3:])
    print(json.dumps({"summary": True, "frames": frames * len(rewards), "first_3_mean_step_reward": head,
                      "last_3_mean_step_reward": tail, "wall_s": time.perf_counter() - start,
                      "args": dataclasses.asdict(args)}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
