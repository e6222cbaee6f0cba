"""transport-env: decentralized multi-robot collective transport in MuJoCo.

    >>> import transport_env
    >>> env = transport_env.parallel_env(n_robots=4, layout="even")
    >>> obs, infos = env.reset(seed=0)
"""

from pettingzoo.utils.conversions import parallel_to_aec

from transport_env.config import Placement, RewardWeights, TransportConfig
from transport_env.env import ACTION_FIELDS, GlobalState, TransportEnv, state_fields
from transport_env.errors import ActionError, ConfigError
from transport_env.observation import OBS_FIELDS, OBS_INDEX, obs_field
from transport_env.policy import Policy
from transport_env.robot import RobotSpec

__version__ = "0.1.0"


def parallel_env(config: TransportConfig | None = None, render_mode: str | None = None, **fields):
    """The ``transport_v0`` ParallelEnv; ``fields`` are ``TransportConfig`` fields."""
    return TransportEnv(config=config, render_mode=render_mode, **fields)


def env(config: TransportConfig | None = None, render_mode: str | None = None, **fields):
    """The AEC form of ``transport_v0``, derived with PettingZoo's ``parallel_to_aec``."""
    return parallel_to_aec(parallel_env(config=config, render_mode=render_mode, **fields))


__all__ = [
    "ACTION_FIELDS", "OBS_FIELDS", "OBS_INDEX", "ActionError", "ConfigError", "GlobalState",
    "Placement", "Policy", "RewardWeights", "RobotSpec", "TransportConfig", "TransportEnv",
    "env", "obs_field", "parallel_env", "state_fields",
]
