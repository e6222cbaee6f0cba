"""``ResidualPolicy``: a saved residual model (``agents.residual``) as a
``transport_env.Policy``: ``residual`` alone is the shipped model, ``residual:PATH`` another."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from agents.residual import law_controller, recorded_residual
from agents.sb3.policy import PPOPolicy, load_model
from transport_env.env import TransportEnv
from transport_env.errors import ConfigError

DEFAULT_RESIDUAL_MODEL = Path(__file__).resolve().parents[1] / "models" / "residual.zip"
"""The shipped residual model, which the spec ``residual`` alone loads."""


class ResidualPolicy:
    """``transport_env.Policy``: each robot's adaptive action plus its learned correction."""

    def __init__(self, model, env: TransportEnv):
        self.spec = recorded_residual(model.policy_kwargs)
        if self.spec is None:
            raise ConfigError("residual: the model was not trained as a residual (no ResidualSpec in "
                              "its policy kwargs); load it with ppo:PATH")
        self.controller = law_controller(env.config)
        self.learned = PPOPolicy(model)

    @classmethod
    def for_env(cls, env: TransportEnv, path: str | None = None) -> ResidualPolicy:
        return cls(load_model(DEFAULT_RESIDUAL_MODEL if path is None else path), env)

    def reset(self, seed: int | None = None) -> None:
        self.controller.reset(seed)
        self.learned.reset(seed)

    def act(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        adaptive = self.controller.act(observations)
        agents = list(observations)
        law = np.stack([adaptive[a] for a in agents])
        correction = self.learned.act(observations, extra=law)
        actions = self.spec.combine(law, np.stack([correction[a] for a in agents])).astype(np.float32)
        return {a: actions[i] for i, a in enumerate(agents)}


def acting_policy(model, env: TransportEnv):
    """The policy a trained model acts as on ``env``: ``ResidualPolicy`` for a residual
    model, else ``PPOPolicy`` (what training's evaluations run)."""
    return ResidualPolicy(model, env) if recorded_residual(model.policy_kwargs) else PPOPolicy(model)
