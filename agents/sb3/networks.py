"""The networks in front of PPO: a fixed observation scaling, and the centralised critic.

Raw observations mix units whose typical sizes differ by an order of magnitude (a core's
forward speed is ~0.2 m/s, its yaw rate a few rad/s), and the Box bounds (+-20 rad/s,
+-50 rad/s) are far outside anything a carrying robot reaches, so they make poor
scales. Dividing by fixed typical magnitudes brings every input to O(1) without running
statistics: nothing to save next to the checkpoint, nothing that differs between worker
processes or drifts with the padded all-zero slots (which stay zero), and the same
network runs at any N. The scaling lives inside the SB3 policy (a features extractor
without parameters), so a saved model carries it.

``TeamCriticPolicy`` is SB3's ``ActorCriticPolicy`` with an asymmetric extractor: the
value network reads the whole input (the robot's observation and memory, then the
team's global state of ``agents.critic_features``), the policy network the first
``actor_dim`` columns alone. So the actor of a model trained with the team critic is a
function of what the robot observes, exactly as without it, and ``PPOPolicy`` runs it
with the critic's columns left at zero, which the actor never reads.
"""

from __future__ import annotations

import sys

import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

from agents.critic_features import CRITIC_FIELDS
from agents.input_scale import divisors
from agents.memory import MEMORY_FIELDS, MemorySpec
from agents.residual import RESIDUAL_FIELDS
from transport_env.errors import ConfigError
from transport_env.observation import OBS_FIELDS

# A model zip pickles its policy and extractor classes by module path, and models saved
# before agents/ was laid out by engine name this module ``agents.networks``: the alias
# lets PPO.load find their classes here.
sys.modules.setdefault("agents.networks", sys.modules[__name__])


class ScaledObservation(BaseFeaturesExtractor):
    """obs / OBS_SCALE, field by field; no parameters.

    ``memory``: the ``agents.memory.MemorySpec`` (as a dict) of a model whose observations
    carry the memory fields after the env's; ``residual``: the ``ResidualSpec`` (as a
    dict) of a residual model, whose inputs carry the adaptive law's actions next
    (``agents.residual``); ``critic``: they carry the critic's fields last
    (``agents.critic_features``). Those two are O(1) already: scale 1. All are kept in the
    saved policy kwargs, so a loaded model says which features it needs
    (``agents.sb3.policy`` reads them)."""

    def __init__(self, observation_space: spaces.Box, memory: dict | None = None, critic: bool = False,
                 residual: dict | None = None):
        super().__init__(observation_space, features_dim=int(observation_space.shape[0]))
        names = (OBS_FIELDS + (MEMORY_FIELDS if memory is not None else ())
                 + (RESIDUAL_FIELDS if residual is not None else ()) + (CRITIC_FIELDS if critic else ()))
        if observation_space.shape != (len(names),):
            raise ConfigError(f"expected observations of shape ({len(names)},) ({', '.join(names)}), "
                             f"got {observation_space.shape}")
        self.memory = None if memory is None else MemorySpec.from_dict(memory)
        self.register_buffer("inv_scale", th.as_tensor(1.0 / divisors(names)))

    def forward(self, observations: th.Tensor) -> th.Tensor:
        return observations * self.inv_scale


def _mlp(width_in: int, widths: list[int], activation: type[nn.Module]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for width in widths:
        layers += [nn.Linear(width_in, width), activation()]
        width_in = width
    return nn.Sequential(*layers)


class AsymmetricExtractor(nn.Module):
    """SB3's ``MlpExtractor`` contract (``latent_dim_pi``/``_vf``, ``forward_actor``/
    ``_critic``), with the policy MLP on the first ``actor_dim`` features only."""

    def __init__(self, feature_dim: int, actor_dim: int, net_arch: dict[str, list[int]],
                 activation_fn: type[nn.Module]):
        super().__init__()
        self.actor_dim = actor_dim
        self.policy_net = _mlp(actor_dim, net_arch["pi"], activation_fn)
        self.value_net = _mlp(feature_dim, net_arch["vf"], activation_fn)
        self.latent_dim_pi = net_arch["pi"][-1] if net_arch["pi"] else actor_dim
        self.latent_dim_vf = net_arch["vf"][-1] if net_arch["vf"] else feature_dim

    def forward(self, features: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        return self.forward_actor(features), self.forward_critic(features)

    def forward_actor(self, features: th.Tensor) -> th.Tensor:
        return self.policy_net(features[..., : self.actor_dim])

    def forward_critic(self, features: th.Tensor) -> th.Tensor:
        return self.value_net(features)


class TeamCriticPolicy(ActorCriticPolicy):
    """Decentralised actor, centralised critic (module docstring). ``actor_dim``: the
    width of the robot's own input (observation and memory), which alone the actor reads;
    ``net_arch`` must be ``{"pi": [...], "vf": [...]}``."""

    def __init__(self, *args, actor_dim: int, **kwargs):
        self.actor_dim = int(actor_dim)
        super().__init__(*args, **kwargs)

    def _build_mlp_extractor(self) -> None:
        if not isinstance(self.net_arch, dict):
            raise ConfigError(f"TeamCriticPolicy needs net_arch as {{'pi': [...], 'vf': [...]}}, got "
                              f"{self.net_arch!r}")
        self.mlp_extractor = AsymmetricExtractor(self.features_dim, self.actor_dim, self.net_arch,
                                                 self.activation_fn)

    def _get_constructor_parameters(self) -> dict:
        return {**super()._get_constructor_parameters(), "actor_dim": self.actor_dim}
