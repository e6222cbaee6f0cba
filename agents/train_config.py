"""``TrainConfig``: everything that defines a ``transport train`` run, for either engine
(``agents.sb3.train``, ``agents.rllib.train``), validated on construction and saved as JSON
beside the run; ``TrainResult``, what a run returns; and the command line's config
(``config_from_cli``)."""

from __future__ import annotations

import dataclasses
import json
import math
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from agents.config_source import RANDOM, ConfigSource
from agents.memory import OUTSIDE_BAND, MemorySpec, obs_dim
from agents.residual import RESIDUAL_FIELDS, ResidualSpec
from transport_env.benchmark.scenarios import get_scenario
from transport_env.config import TransportConfig
from transport_env.errors import ConfigError, check_fields, check_int_range, check_range, coerce_fields

CRITICS = ("local", "team")
"""What the value network reads (``TrainConfig.critic``)."""

REMOVED_FIELDS = {
    "vec_env": "transport train always runs the batched adapter, agents.sb3.vec_env",
    "workers": "no worker processes step the copies; --engine rllib sets its env runners with "
               "--num-env-runners",
}
"""``TrainConfig`` fields that are gone, and what replaced them (``from_dict`` names them)."""


@dataclass(frozen=True)
class TrainConfig:
    """Everything that defines a training run. Validated on construction.

    Attributes (environment):
        scenario: ``"random"`` (payload, heading and N in ``n_range`` drawn per episode,
            as the random suites do), or a scenario/suite name or JSON file.
        n_range: (min N, max N); each copy runs one N in it, one slot per robot.
        duration_s: training episode length, s (None: the scenario's own). Shorter than
            evaluation: the task is stationary, time-limit ends are bootstrapped, and
            shorter episodes mean more layouts, payloads and N per update.
        reward: ``RewardWeights`` overrides for training episodes (see
            ``ConfigSource.reward``); evaluation keeps the scenario's reward, and its
            metrics do not use the reward at all. Default ``speed_scale=1.0`` (kernel
            width 0.2 m/s instead of 0.05): with the env's default width the speed term
            is exp(-16) ~ 0 for a payload at rest and has no gradient there, while the
            direction term pays its full weight for a payload at rest, and a pilot run
            (1.5M timesteps) converged to holding still.
        target_speed_range: (low, high) m/s, each training episode's target speed drawn
            uniformly from it (None: the scenario's, 0.2 m/s for ``"random"``); see
            ``ConfigSource``.
        rolling_resistance: (share, max C_rr): that share of the training episodes rolls
            on wheels with rolling resistance drawn up to max C_rr (None: none beyond the
            scenario's); see ``ConfigSource``.
        n_envs: env copies, every one in this process on ``mujoco.batch``
            (``agents.sb3.vec_env``): ``sum_k N_k`` slots, no padding.
        nthread: ``mujoco.batch`` threads (None: the available cores).
    Attributes (PPO, passed to SB3 unchanged unless noted):
        learning_rate, n_steps (per slot per rollout), batch_size, n_epochs, gamma,
        gae_lambda, clip_range, ent_coef, vf_coef, max_grad_norm, target_kl.
        net_arch: hidden sizes of the separate policy and value MLPs (tanh).
        log_std_init: initial log std of the Gaussian policy; -0.5 (std 0.6) explores
            without saturating most actions at the +-1 clip from the first step.
        reward_scale: factor on the rewards PPO learns from; None means 1 - gamma, which
            makes value targets O(1) (see ``agents.sb3.vec_env.ScaledReward``).
        memory: append each robot's velocity-error integrals (``agents.memory``, default
            ``MemorySpec``) to its observation, giving the policy integral action.
        memory_time_constant_s: the integrals' leak time constant, s; None: no leak, a
            pure integral, the only kind that drives a steady error to zero
            (``MemorySpec.time_constant_s``).
        memory_outside_band: what a sample outside the memory's band adds, ``"clip"``
            (its errors clipped to the band) or ``"hold"`` (nothing: the v0-v2 memory,
            which latches; ``MemorySpec.outside_band``).
        critic: ``"local"``: the value network reads what the actor reads (the robot's
            observation and memory); ``"team"``: it also reads the team's global state
            (``agents.critic_features``, ``agents.sb3.networks.TeamCriticPolicy``), a
            centralised critic. The actor, and so ``ppo`` at execution, reads the robot's
            own input either way.
        residual_alpha: train a residual on the adaptive law (``agents.residual``) whose
            corrections are at most this (None: a plain policy); the model then acts as
            ``residual:PATH``.
        internal_force_weight: weight of the training-only reward term on the team's
            internal force (``agents.sb3.vec_env``); 0: none.
        init_from: a saved model whose weights start a new run (not a resume: fresh
            optimiser, timesteps from 0). Its networks may read fewer inputs than this
            run's (a memoryless model starting a run with memory): the new inputs' first-
            layer weights start at zero, so the new model starts as the old one's policy.
    Attributes (run):
        total_timesteps: SB3 timesteps (slot steps, i.e. agent steps) from the run's start.
        seed: the one seed of the run.
        torch_threads: threads for torch; 1 leaves the other cores to ``mujoco.batch``.
        eval_freq: timesteps between evaluations.
        eval_scenario, eval_episodes, eval_seed: evaluation on seeds eval_seed,
            eval_seed + 1, ... of that scenario (the same episodes every time).
        eval_duration_s: evaluation episode length override, s (None: the scenario's).
        reference_policy: policy spec scored once on the same episodes (None: none).
        checkpoint_freq: timesteps between checkpoints.
        out_dir: output folder.
        progress_bar: a tqdm bar of the timesteps trained (``callbacks.ProgressCallback``).
    """

    scenario: str = RANDOM
    n_range: tuple[int, int] = (2, 8)
    duration_s: float | None = 20.0
    reward: tuple[tuple[str, float], ...] = (("speed_scale", 1.0),)
    target_speed_range: tuple[float, float] | None = None
    rolling_resistance: tuple[float, float] | None = None
    n_envs: int = 16
    nthread: int | None = None
    learning_rate: float = 3e-4
    n_steps: int = 128
    batch_size: int = 2048
    n_epochs: int = 10
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    ent_coef: float = 0.0
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    target_kl: float | None = None
    net_arch: tuple[int, ...] = (64, 64)
    log_std_init: float = -0.5
    reward_scale: float | None = None
    memory: bool = False
    memory_time_constant_s: float | None = 20.0
    memory_outside_band: str = "clip"
    critic: str = "local"
    residual_alpha: float | None = None
    internal_force_weight: float = 0.0
    init_from: str | None = None
    total_timesteps: int = 50_000_000
    seed: int = 0
    torch_threads: int = 1
    eval_freq: int = 5_000_000
    eval_scenario: str = "random-medium"
    eval_episodes: int = 4
    eval_seed: int = 0
    eval_duration_s: float | None = None
    reference_policy: str | None = "adaptive"
    checkpoint_freq: int = 5_000_000
    out_dir: str = "runs/ppo"
    progress_bar: bool = True

    def __post_init__(self) -> None:
        # Every field's type first (tuples from JSON lists); reward (pairs or a dict) and
        # target_speed_range are checked by the ConfigSource below, with their own messages.
        coerce_fields(self, skip=("reward", "target_speed_range", "rolling_resistance"))
        source = self.source()  # validates the environment fields
        object.__setattr__(self, "reward", source.reward)  # as sorted pairs
        object.__setattr__(self, "target_speed_range", source.target_speed_range)
        object.__setattr__(self, "rolling_resistance", source.rolling_resistance)
        try:
            MemorySpec(time_constant_s=self.memory_time_constant_s)
        except ConfigError:
            raise ConfigError(f"memory_time_constant_s must be finite and > 0, or null for no leak, "
                              f"got {self.memory_time_constant_s!r}") from None
        if self.residual_alpha is not None:
            ResidualSpec(self.residual_alpha)
        check_range("internal_force_weight", self.internal_force_weight, 0.0, math.inf)
        if self.critic not in CRITICS:
            raise ConfigError(f"critic must be one of {CRITICS}, got {self.critic!r}")
        if self.memory_outside_band not in OUTSIDE_BAND:
            raise ConfigError(f"memory_outside_band must be one of {OUTSIDE_BAND}, got "
                              f"{self.memory_outside_band!r}")
        if not self.memory and self.memory_time_constant_s != MemorySpec().time_constant_s:
            # A recipe that asks for a leak-free memory but forgot memory: true would
            # otherwise train a memoryless model without a word.
            raise ConfigError(f"memory_time_constant_s={self.memory_time_constant_s!r} needs "
                              "memory: true")
        get_scenario(self.eval_scenario)
        for name in ("n_envs", "n_steps", "batch_size", "n_epochs", "total_timesteps", "eval_freq",
                     "eval_episodes", "checkpoint_freq", "torch_threads"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise ConfigError(f"{name} must be a positive integer, got {value!r}")
        if self.nthread is not None and (not isinstance(self.nthread, int) or self.nthread < 1):
            raise ConfigError(f"nthread must be a positive integer or null, got {self.nthread!r}")
        if not 0.0 < self.gamma < 1.0 or not 0.0 < self.gae_lambda <= 1.0:
            raise ConfigError(f"need 0 < gamma < 1 and 0 < gae_lambda <= 1, got {self.gamma}, "
                              f"{self.gae_lambda}")
        for name in ("learning_rate", "clip_range", "vf_coef", "max_grad_norm"):
            if not getattr(self, name) > 0.0:
                raise ConfigError(f"{name} must be > 0, got {getattr(self, name)!r}")
        # Beyond these, Adam overflows, the policy's std is inf or 0, or the term turns round.
        check_range("learning_rate", self.learning_rate, 0.0, 1.0)
        check_range("log_std_init", self.log_std_init, -20.0, 2.0)
        check_range("ent_coef", self.ent_coef, 0.0, math.inf)
        if self.target_kl is not None and not self.target_kl > 0.0:
            raise ConfigError(f"target_kl must be > 0 or null, got {self.target_kl!r}")
        check_int_range("seed", self.seed, 0, 2**32 - 1)  # SB3 seeds numpy, whose range this is
        check_int_range("eval_seed", self.eval_seed, 0, 2**32 - 1)
        if self.reward_scale is not None and not self.reward_scale > 0.0:
            raise ConfigError(f"reward_scale must be > 0 or null, got {self.reward_scale!r}")
        if not self.net_arch:
            raise ConfigError("net_arch needs at least one hidden layer")
        for width in self.net_arch:
            check_int_range("net_arch width", width, 1, 1 << 16)

    # ------------------------------------------------------------------ derived
    def source(self) -> ConfigSource:
        return ConfigSource(self.scenario, self.n_range, self.duration_s, self.reward,
                            self.target_speed_range, self.rolling_resistance)

    @property
    def memory_spec(self) -> MemorySpec | None:
        if not self.memory:
            return None
        return MemorySpec(time_constant_s=self.memory_time_constant_s, outside_band=self.memory_outside_band)

    @property
    def residual_spec(self) -> ResidualSpec | None:
        return None if self.residual_alpha is None else ResidualSpec(self.residual_alpha)

    @property
    def actor_dim(self) -> int:
        """Width of the actor's input: observation, memory, the law's action (residual)."""
        return obs_dim(self.memory_spec) + (len(RESIDUAL_FIELDS) if self.residual_alpha is not None else 0)

    @property
    def effective_reward_scale(self) -> float:
        return 1.0 - self.gamma if self.reward_scale is None else self.reward_scale

    def eval_episode_configs(self) -> list[tuple[int, TransportConfig]]:
        scenario = get_scenario(self.eval_scenario)
        episodes = []
        for seed in range(self.eval_seed, self.eval_seed + self.eval_episodes):
            config = scenario.config(seed)
            if self.eval_duration_s is not None:
                config = config.replace(duration_s=self.eval_duration_s)
            episodes.append((seed, config))
        return episodes

    def smoke(self) -> TrainConfig:
        """A run of a few hundred timesteps through every part (the vector env,
        evaluation with the reference, checkpoints, TensorBoard); keeps ``out_dir`` and
        ``seed``. N = 3 on 2 copies: 6 slots."""
        return self.replace(
            scenario=RANDOM, n_range=(3, 3), duration_s=0.5, n_envs=2,
            n_steps=32, batch_size=64, n_epochs=2, total_timesteps=384, eval_freq=192,
            eval_scenario="random-small", eval_episodes=1, eval_duration_s=0.3, checkpoint_freq=192,
        )

    # ------------------------------------------------------------------ JSON
    def replace(self, **changes: Any) -> TrainConfig:
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        return {**dataclasses.asdict(self), "reward": dict(self.reward)}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TrainConfig:
        removed = [key for key in REMOVED_FIELDS if key in data]
        if removed:  # a config saved before they went: say why, not just "unknown"
            raise ConfigError(f"TrainConfig key(s) {removed} were removed with the process adapter "
                              f"({'; '.join(REMOVED_FIELDS[k] for k in removed)}); delete them")
        check_fields("TrainConfig", data, cls)
        return cls(**data)

    @classmethod
    def from_json(cls, path: str | Path) -> TrainConfig:
        if not Path(path).is_file():
            raise ConfigError(f"train config file {str(path)!r} does not exist")
        try:
            data = json.loads(Path(path).read_text())
        except json.JSONDecodeError as exc:
            raise ConfigError(f"{path}: not valid JSON: {exc}") from exc
        except (OSError, UnicodeDecodeError) as exc:  # found by tests/test_fuzz.py: `train --config 0`
            raise ConfigError(f"{path}: cannot read the TrainConfig file: {exc}") from exc
        if not isinstance(data, dict):
            raise ConfigError(f"{path}: a TrainConfig file must be a JSON object, got {type(data).__name__}")
        return cls.from_dict(data)


@dataclass(frozen=True)
class TrainResult:
    out_dir: Path
    model_path: Path
    num_timesteps: int
    throughput: dict[str, float]
    last_eval: dict[str, float] | None


def derived_seed(seed: int, timesteps: int) -> int:
    """The seed a run resumed at ``timesteps`` re-seeds everything with."""
    return int(np.random.SeedSequence([seed, timesteps]).generate_state(1)[0])


def _parse_range(text: str) -> tuple[int, int]:
    lo, _, hi = text.partition("-")
    try:
        return int(lo), int(hi or lo)
    except ValueError:
        raise ConfigError(f"--robots must look like 2-8 or 4, got {text!r}") from None


def config_from_cli(args) -> TrainConfig:
    """``transport train``'s TrainConfig: --config (or the defaults), the flags over it."""
    cfg = TrainConfig.from_json(args.config) if args.config else TrainConfig()
    overrides = {"out_dir": args.out, "total_timesteps": args.timesteps, "seed": args.seed,
                 "scenario": args.scenario, "n_envs": args.envs,
                 "n_range": _parse_range(args.robots) if args.robots else None}
    cfg = cfg.replace(**{k: v for k, v in overrides.items() if v is not None})
    if args.smoke:
        cfg = cfg.smoke()
        if args.out is None:  # a second smoke run must not find the first one's checkpoints
            cfg = cfg.replace(out_dir=tempfile.mkdtemp(prefix="transport-smoke-"))
    return cfg
