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
from transport_env.task import REWARD_TERMS, TERMINATION_CODES, TERMINATION_REASONS

__version__ = "0.1.0"


ENV_ID = TransportEnv.metadata["name"]
"""The name ``pettingzoo.make`` knows this env by, ``transport_v<version>``."""
_VERSION = int(ENV_ID.rsplit("_v", 1)[1])


def parallel_env(config: TransportConfig | None = None, render_mode: str | None = None,
                 max_cycles: int | None = None, **fields):
    """The ``transport_v3`` ParallelEnv; ``fields`` are ``TransportConfig`` fields and
    ``max_cycles`` (control steps) wins over ``duration_s``."""
    return TransportEnv(config=config, render_mode=render_mode, max_cycles=max_cycles, **fields)


def env(config: TransportConfig | None = None, render_mode: str | None = None,
        max_cycles: int | None = None, **fields):
    """The AEC form of ``transport_v3``, derived with PettingZoo's ``parallel_to_aec``."""
    return parallel_to_aec(parallel_env(config=config, render_mode=render_mode, max_cycles=max_cycles,
                                        **fields))


def _register() -> None:
    """Enter ``transport_v3`` in PettingZoo's registries ("parallel" and "aec"), so that
    ``pettingzoo.make(env_type, "transport_v3", **kwargs)`` passes the kwargs to the entry
    point."""
    import pettingzoo

    registries = {"parallel": pettingzoo.parallel_registry, "aec": pettingzoo.aec_registry}
    for kind, entry_point in (("parallel", parallel_env), ("aec", env)):
        # Re-importing (importlib.reload) must not warn about overriding our own entry.
        known = registries[kind].values()
        if not any(spec.name == "transport" and spec.version == _VERSION for spec in known):
            pettingzoo.register(kind, ENV_ID, entry_point=entry_point)


_register()


__all__ = [
    "ACTION_FIELDS", "ENV_ID", "OBS_FIELDS", "REWARD_TERMS", "TERMINATION_CODES",
    "TERMINATION_REASONS", "OBS_INDEX", "ActionError", "ConfigError", "GlobalState",
    "Placement", "Policy", "RewardWeights", "RobotSpec", "TransportConfig", "TransportEnv",
    "env", "obs_field", "parallel_env", "state_fields",
]
