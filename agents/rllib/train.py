"""``transport train --engine rllib``: PPO on Ray RLlib's new API stack, one shared policy.

``train_rllib(cfg, RLlibSettings(...))`` trains the same task as the SB3 engine
(``agents.sb3.train``) from the same ``TrainConfig``, on ``agents.rllib.env.TransportMultiAgentEnv``
with every robot mapped to one RLModule (``"shared"``), and writes into ``cfg.out_dir``:

    train_config.json, rllib_settings.json   the run's config (one more pair per resume)
    tb/rllib_1/                 TensorBoard: episode return and length, the named reward
                                terms (episode_terms/), N and episode ends (episode/),
                                evaluation (eval/, eval_reference/), losses (learner/),
                                throughput (time/)
    checkpoints/rllib_<T>_steps/  ``Algorithm.save_to_path`` every ``checkpoint_freq``
    checkpoint/                 the final checkpoint (``rllib:DIR/checkpoint`` loads it)
    evaluations.jsonl           every evaluation, as the SB3 engine writes it
    summary.json                timesteps, throughput, the last evaluation, and where the
                                env runners ran (node ids, from Ray's state API)

What maps from ``TrainConfig`` (the rest does not apply and is refused if set away from its
default, so nothing is silently ignored):
    learning_rate -> lr, gamma, gae_lambda -> lambda_, clip_range -> clip_param,
    ent_coef -> entropy_coeff, vf_coef -> vf_loss_coeff, max_grad_norm -> grad_clip
    (global norm), n_epochs -> num_epochs, batch_size -> minibatch_size,
    n_steps * n_envs -> train_batch_size_per_learner, in env steps (the SB3 engine's rollout:
    n_steps control steps of n_envs envs, however many runners sample it), net_arch -> fcnet_hiddens
    (tanh, separate value network), reward_scale -> the adapter's reward factor,
    the fixed observation scaling -> the adapter's ``scale_observations``.
    RLlib's KL penalty is off and its value-loss clip is off, as in SB3's PPO.
Timesteps are agent steps (the shared module's lifetime step count): RLlib does not pad, so
one robot's control step counts once, where SB3's timesteps also count padded slots.
Batches are counted in env steps: RLlib 2.60's ``count_steps_by="agent_steps"`` breaks
when N varies (a robot index absent from a sample reports NaN steps).
Not supported here: ``memory``, ``init_from``, ``target_kl``, ``critic``, ``residual_alpha``,
``internal_force_weight``, ``rolling_resistance``, and ``log_std_init`` other than RLlib's own
initialisation (the settings are checked in ``check_supported``).

Resume (``resume=CHECKPOINT``) restores the learner (weights, optimiser), the env runners'
modules and RLlib's metrics, whose lifetime counters carry the timestep count on; see
docs/scaling.md for what a resumed run reproduces.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from ray.rllib.callbacks.callbacks import RLlibCallback

from agents.progress import advance
from agents.rllib.env import OBS_SCALE_KEY, TransportMultiAgentEnv, termination_name
from agents.rllib.policy import META_FILE, MODULE_ID, RLlibPolicy
from agents.train_config import TrainConfig, TrainResult, derived_seed
from transport_env.benchmark.evaluation import evaluate, summary
from transport_env.errors import ConfigError
from transport_env.task import REWARD_TERMS, TERMINATION_REASONS

DEFAULT_ENV_RUNNERS = 2
"""Env runners when ``RLlibSettings.num_env_runners`` is None: the value of the removed
``TrainConfig.workers`` field's default, which this count used to follow."""


@dataclass(frozen=True)
class RLlibSettings:
    """Where the RLlib run's work runs.

    Attributes:
        num_env_runners: remote env-runner actors (0: sample in the driver). None:
            ``DEFAULT_ENV_RUNNERS``.
        envs_per_runner: sub-envs each runner steps (RLlib vectorisation). None:
            ``ceil(n_envs / max(num_env_runners, 1))``, so the run steps ``n_envs`` envs.
        num_learners: remote learner actors (0: learn in the driver).
        address: an existing Ray cluster (``ray://HOST:PORT``, ``HOST:PORT`` or ``auto``);
            None starts a local Ray instance sized to this machine.
    """

    num_env_runners: int | None = None
    envs_per_runner: int | None = None
    num_learners: int = 0
    address: str | None = None

    def resolved(self, cfg: TrainConfig) -> RLlibSettings:
        k = DEFAULT_ENV_RUNNERS if self.num_env_runners is None else self.num_env_runners
        m = math.ceil(cfg.n_envs / max(k, 1)) if self.envs_per_runner is None else self.envs_per_runner
        for name, value, low in (("num_env_runners", k, 0), ("envs_per_runner", m, 1),
                                 ("num_learners", self.num_learners, 0)):
            if not isinstance(value, int) or value < low:
                raise ConfigError(f"{name} must be an integer >= {low}, got {value!r}")
        return dataclasses.replace(self, num_env_runners=k, envs_per_runner=m)


def policy_mapping(agent_id, episode, **kwargs) -> str:
    """Every robot to the one shared module (module level: RLlib pickles it to runners)."""
    return MODULE_ID


def check_supported(cfg: TrainConfig) -> None:
    """Refuse the ``TrainConfig`` settings the RLlib engine does not implement."""
    default = TrainConfig()
    for name in ("memory", "init_from", "target_kl", "log_std_init", "critic", "residual_alpha",
                 "internal_force_weight", "rolling_resistance"):
        if getattr(cfg, name) != getattr(default, name):
            raise ConfigError(f"{name}={getattr(cfg, name)!r} is not supported by --engine rllib "
                              f"(leave it at {getattr(default, name)!r}, or use the SB3 engine)")


def env_config(cfg: TrainConfig) -> dict[str, Any]:
    """The adapter's ``env_config`` for the training episodes of ``cfg``."""
    source = cfg.source()
    return {"scenario": source.scenario, "n_range": source.n_range, "duration_s": source.duration_s,
            "reward": source.reward, "target_speed_range": source.target_speed_range,
            "reward_scale": cfg.effective_reward_scale, OBS_SCALE_KEY: True, "seed": cfg.seed}


class EpisodeTermsCallback(RLlibCallback):
    """Logs, per finished episode, the sums of the named reward terms
    (``episode_terms/<term>``, in the env's reward units, before ``reward_scale``), N
    (``episode/n_robots`` mean, min and max) and how it ended (``episode/end_<reason>``),
    from the infos the adapter leaves on the episode's last step."""

    def on_episode_end(self, *, episode, metrics_logger=None, **kwargs) -> None:
        infos = episode.get_infos(-1)
        info = next(iter(infos.values()), None) if infos else None
        if metrics_logger is None or not info or "n_robots" not in info:
            return
        for name in REWARD_TERMS:
            metrics_logger.log_value(f"episode_terms/{name}", float(info[f"episode_{name}"]),
                                     reduce="mean", window=100)
        n = int(info["n_robots"])
        metrics_logger.log_value("episode/n_robots_mean", n, reduce="mean", window=100)
        metrics_logger.log_value("episode/n_robots_min", n, reduce="min", window=100)
        metrics_logger.log_value("episode/n_robots_max", n, reduce="max", window=100)
        reason = termination_name(info)
        for name in (*TERMINATION_REASONS, None):
            metrics_logger.log_value(f"episode/end_{name or 'truncated'}", float(reason == name),
                                     reduce="mean", window=100)


def build_config(cfg: TrainConfig, settings: RLlibSettings, seed: int | None = None):
    """The ``PPOConfig`` of a run (new API stack); ``seed`` overrides ``cfg.seed`` (a resume
    re-seeds from (seed, timesteps), as the SB3 engine does)."""
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig
    from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec

    model = DefaultModelConfig(fcnet_hiddens=list(cfg.net_arch), fcnet_activation="tanh",
                               vf_share_layers=False)
    return (
        PPOConfig()
        .environment(TransportMultiAgentEnv, env_config=env_config(cfg))
        .framework("torch")
        .env_runners(num_env_runners=settings.num_env_runners,
                     num_envs_per_env_runner=settings.envs_per_runner,
                     num_cpus_per_env_runner=1, rollout_fragment_length="auto")
        .learners(num_learners=settings.num_learners)
        # Batches counted in env steps, RLlib's default: with agent steps, a sample in which
        # a robot index of a larger N took no step reports NaN for it and breaks sampling.
        .multi_agent(policies={MODULE_ID}, policy_mapping_fn=policy_mapping)
        .rl_module(rl_module_spec=MultiRLModuleSpec(
            rl_module_specs={MODULE_ID: RLModuleSpec(model_config=model)}))
        .training(lr=cfg.learning_rate, gamma=cfg.gamma, lambda_=cfg.gae_lambda,
                  clip_param=cfg.clip_range, entropy_coeff=cfg.ent_coef, vf_loss_coeff=cfg.vf_coef,
                  grad_clip=cfg.max_grad_norm, grad_clip_by="global_norm", num_epochs=cfg.n_epochs,
                  minibatch_size=cfg.batch_size, use_kl_loss=False, vf_clip_param=float("inf"),
                  train_batch_size_per_learner=cfg.n_steps * cfg.n_envs)
        .callbacks(EpisodeTermsCallback)
        .debugging(seed=cfg.seed if seed is None else seed)
        .reporting(metrics_num_episodes_for_smoothing=100)
    )


def _init_ray(settings: RLlibSettings) -> None:
    import ray

    if ray.is_initialized():
        return
    if settings.address is not None:
        ray.init(address=settings.address, log_to_driver=False)
        # Each runner and learner takes one CPU; on a cluster with fewer, RLlib waits for
        # actors that can never be placed, without a word.
        needed = settings.num_env_runners + settings.num_learners
        cpus = int(ray.cluster_resources().get("CPU", 0))
        if cpus < needed:
            ray.shutdown()
            raise ConfigError(f"the Ray cluster at {settings.address} has {cpus} CPU(s); "
                              f"num_env_runners={settings.num_env_runners} and "
                              f"num_learners={settings.num_learners} need {needed} (one each): start "
                              f"more nodes (docs/scaling.md) or ask for fewer")
    else:
        # Sized to this machine, but never below the runners asked for (each takes 1 CPU);
        # logical CPUs above the cores only oversubscribe them.
        cpus = max(os.cpu_count() or 1, settings.num_env_runners + settings.num_learners)
        ray.init(num_cpus=cpus, include_dashboard=True, log_to_driver=False)


def env_runner_placement() -> dict[str, Any]:
    """Node ids of the live env runners and of the cluster's live nodes (Ray's state API),
    or None for both, with the reason, where the state API does not answer (a cluster
    started without its dashboard): a report, which must not stop the run."""
    from ray.util.state import list_actors, list_nodes
    from ray.util.state.exception import RayStateApiException

    try:
        runners = [a for a in list_actors(filters=[("state", "=", "ALIVE")], limit=10_000)
                   if a.class_name.endswith("EnvRunner")]
        nodes = [n.node_id for n in list_nodes(filters=[("state", "=", "ALIVE")])]
    except RayStateApiException as exc:
        return {"env_runner_nodes": None, "nodes": None, "unavailable": f"{type(exc).__name__}: {exc}"}
    return {"env_runner_nodes": sorted(a.node_id for a in runners), "nodes": sorted(nodes)}


def _placement_text(placement: dict[str, Any]) -> str:
    if placement["nodes"] is None:
        return "placement unknown (Ray's state API did not answer)"
    return f"on {len(set(placement['env_runner_nodes']))} of {len(placement['nodes'])} node(s)"


def _finite(value) -> bool:
    return np.isscalar(value) and isinstance(value, int | float | np.number) and bool(np.isfinite(value))


def _get(result: dict, *keys: str, default: float = 0.0) -> float:
    for key in keys:
        if not isinstance(result, dict) or key not in result:
            return default
        result = result[key]
    return float(result) if np.isscalar(result) else default


class _Run:
    """The evaluation, logging and checkpoint bookkeeping of one launch."""

    def __init__(self, cfg: TrainConfig, out: Path, algo, writer):
        self.cfg, self.out, self.algo, self.writer = cfg, out, algo, writer
        self.episodes = cfg.eval_episode_configs()
        self.reference_summary: dict[str, float] | None = None
        self.last_summary: dict[str, float] | None = None
        self.eval_s = 0.0
        self.last_eval_at = -1

    def module(self):
        algo = self.algo
        if algo.config.num_learners == 0:
            return algo.learner_group._learner.module[MODULE_ID]
        return algo.get_module(MODULE_ID)

    def evaluate_reference(self) -> None:
        if self.cfg.reference_policy is None:
            return
        from transport_env.benchmark.registry import load_policy

        start = time.perf_counter()
        try:
            results = evaluate(load_policy(self.cfg.reference_policy), self.episodes)
        except Exception as exc:  # the reference is optional and may be mid-development
            print(f"evaluation: reference policy {self.cfg.reference_policy!r} skipped: "
                  f"{type(exc).__name__}: {exc}")
            return
        finally:
            self.eval_s += time.perf_counter() - start
        self.reference_summary = summary(results)
        self._append(0, "reference", results, self.reference_summary)

    def evaluate(self, timesteps: int) -> dict[str, float]:
        start = time.perf_counter()
        module = self.module()
        results = evaluate(lambda env: RLlibPolicy(module, scale_observations=True), self.episodes)
        self.eval_s += time.perf_counter() - start
        self.last_summary = summary(results)
        self.last_eval_at = timesteps
        self._append(timesteps, "rllib", results, self.last_summary)
        for key, value in self.last_summary.items():
            self.writer.add_scalar(f"eval/{key}", value, timesteps)
        for key, value in (self.reference_summary or {}).items():
            self.writer.add_scalar(f"eval_reference/{key}", value, timesteps)
        ref = self.reference_summary
        print(f"eval @ {timesteps}: success {self.last_summary['success_rate']:.2f}, speed err "
              f"{self.last_summary['speed_error_rel']:.3f}"
              + (f" (reference: success {ref['success_rate']:.2f}, speed err "
                 f"{ref['speed_error_rel']:.3f})" if ref else ""))
        return self.last_summary

    def _append(self, timesteps: int, policy: str, results, summary_: dict[str, float]) -> None:
        row = {"timesteps": int(timesteps), "policy": policy, "summary": summary_,
               "episodes": [r.metrics.as_dict() for r in results]}
        with (self.out / "evaluations.jsonl").open("a") as f:
            f.write(json.dumps(row) + "\n")

    def log(self, result: dict, timesteps: int) -> None:
        """TensorBoard scalars of one iteration; episode means are NaN in an iteration in
        which no episode ended, and are left out there."""
        w = self.writer
        runners = result.get("env_runners", {})
        for key, value in runners.items():
            if key.startswith(("episode_terms/", "episode/")) and _finite(value):
                w.add_scalar(key, float(value), timesteps)
        for key in ("episode_return_mean", "episode_len_mean"):
            if _finite(runners.get(key)):
                w.add_scalar(f"rollout/{key}", float(runners[key]), timesteps)
        for key, value in result.get("learners", {}).get(MODULE_ID, {}).items():
            if key in ("policy_loss", "vf_loss", "entropy", "mean_kl_loss", "vf_explained_var",
                       "curr_entropy_coeff") and _finite(value):
                w.add_scalar(f"learner/{key}", float(value), timesteps)

    def save(self, path: Path, settings: RLlibSettings, timesteps: int) -> Path:
        self.algo.save_to_path(str(path.resolve()))
        meta = {OBS_SCALE_KEY: True, "module_id": MODULE_ID, "timesteps": int(timesteps),
                "train_config": self.cfg.to_dict(),
                "settings": dataclasses.asdict(settings)}
        (path / META_FILE).write_text(json.dumps(meta, indent=2) + "\n")
        return path


def agent_steps(result: dict) -> int:
    """Agent steps sampled since the run's start: the shared module's lifetime step count."""
    return int(_get(result, "env_runners", "num_module_steps_sampled_lifetime", MODULE_ID))


def train_rllib(cfg: TrainConfig, settings: RLlibSettings | None = None,
                resume: str | Path | None = None) -> TrainResult:
    """Run (or resume) one RLlib training run; see the module docstring."""
    import ray
    from torch.utils.tensorboard import SummaryWriter
    from tqdm import tqdm

    check_supported(cfg)
    settings = (settings or RLlibSettings()).resolved(cfg)
    out = Path(cfg.out_dir)
    ckpt_dir = out / "checkpoints"
    if resume is None and ckpt_dir.is_dir() and any(ckpt_dir.iterdir()):
        raise ConfigError(f"{out} already holds a run; pass --resume CHECKPOINT or another --out")
    if resume is not None and not Path(resume).is_dir():
        raise ConfigError(f"--resume {resume}: no RLlib checkpoint folder there")
    # The checkpoint's count, read once: a resume with nothing left to run is refused before
    # Ray starts and before the run's folder records it, and the rest of a run is seeded from it.
    at = None if resume is None else _checkpoint_timesteps(Path(resume))
    if at is not None and at >= cfg.total_timesteps:
        raise ConfigError(f"the checkpoint is at {at} timesteps, already at or past "
                          f"total_timesteps={cfg.total_timesteps}")
    out.mkdir(parents=True, exist_ok=True)
    th.set_num_threads(cfg.torch_threads)
    started_ray = not ray.is_initialized()
    _init_ray(settings)
    algo = None
    try:
        # Fresh env streams for the rest of a resumed run, reproducible from (seed, timesteps);
        # RLlib's own seeding would replay the run's first episodes.
        seed = None if at is None else derived_seed(cfg.seed, at)
        algo = build_config(cfg, settings, seed).build_algo()
        if resume is not None:
            algo.restore_from_path(str(Path(resume).resolve()))
        placement = env_runner_placement()
        launch = sum(1 for p in out.glob("tb/rllib_*")) + 1
        writer = SummaryWriter(str(out / "tb" / f"rllib_{launch}"))
        run = _Run(cfg, out, algo, writer)
        timesteps = _restored_timesteps(algo) if resume is not None else 0
        suffix = "" if resume is None else f"_resume_{timesteps}"
        (out / f"train_config{suffix}.json").write_text(json.dumps(cfg.to_dict(), indent=2) + "\n")
        (out / f"rllib_settings{suffix}.json").write_text(
            json.dumps({**dataclasses.asdict(settings), "placement": placement}, indent=2) + "\n")
        print(f"transport train --engine rllib: {settings.num_env_runners} env runner(s) x "
              f"{settings.envs_per_runner} env(s), {settings.num_learners or 'local'} learner(s), "
              f"scenario {cfg.scenario!r}, N in {cfg.n_range}, from {timesteps} to "
              f"{cfg.total_timesteps} agent steps, out {out}; env runners {_placement_text(placement)}")
        run.evaluate_reference()
        run.evaluate(timesteps)  # at the start, and at a resume's checkpoint
        next_eval = (timesteps // cfg.eval_freq + 1) * cfg.eval_freq
        next_ckpt = (timesteps // cfg.checkpoint_freq + 1) * cfg.checkpoint_freq
        start_steps, sample_s, learn_s, iterations = timesteps, 0.0, 0.0, 0
        wall0 = time.perf_counter()
        with tqdm(total=cfg.total_timesteps, initial=timesteps, unit="step",
                  disable=not cfg.progress_bar, dynamic_ncols=True) as bar:
            while timesteps < cfg.total_timesteps:
                result = algo.train()
                iterations += 1
                now = agent_steps(result)
                advance(bar, now)  # an iteration's batch may end past the total
                timesteps = now
                # RLlib's per-iteration timers (ema-smoothed; summed here as an estimate).
                sample_s += _get(result, "timers", "env_runner_sampling_timer")
                learn_s += _get(result, "timers", "learner_update_timer")
                run.log(result, timesteps)
                busy = time.perf_counter() - wall0  # wall0 moves on past each evaluation
                writer.add_scalar("time/agent_steps_per_s", (timesteps - start_steps) / max(busy, 1e-9),
                                  timesteps)
                if learn_s > 0:
                    writer.add_scalar("time/env_over_learn", sample_s / learn_s, timesteps)
                if timesteps >= next_ckpt:
                    run.save(ckpt_dir / f"rllib_{timesteps}_steps", settings, timesteps)
                    next_ckpt = (timesteps // cfg.checkpoint_freq + 1) * cfg.checkpoint_freq
                if timesteps >= next_eval:
                    eval_before = run.eval_s
                    run.evaluate(timesteps)
                    wall0 += run.eval_s - eval_before  # throughput excludes evaluation
                    next_eval = (timesteps // cfg.eval_freq + 1) * cfg.eval_freq
        wall = time.perf_counter() - wall0
        if run.last_eval_at != timesteps:
            run.evaluate(timesteps)
        final = run.save(out / "checkpoint", settings, timesteps)
        steps = timesteps - start_steps
        stats = {"agent_steps": steps, "iterations": iterations, "wall_s": wall,
                 "agent_steps_per_s": steps / max(wall, 1e-9), "env_runner_sampling_s": sample_s,
                 "learner_update_s": learn_s, "env_over_learn": sample_s / max(learn_s, 1e-9),
                 "eval_s": run.eval_s}
        report = {"num_timesteps": timesteps, "throughput": stats, "last_eval": run.last_summary,
                  "reference_eval": run.reference_summary, "settings": dataclasses.asdict(settings),
                  "placement": placement}
        (out / "summary.json").write_text(json.dumps(report, indent=2) + "\n")
        writer.close()
        print(f"throughput: {stats['agent_steps_per_s']:.0f} agent-steps/s, excluding evaluation; "
              f"env-runner sampling {sample_s:.1f} s, learner updates {learn_s:.1f} s over "
              f"{iterations} iterations")
        return TrainResult(out, final, timesteps, stats, run.last_summary)
    finally:
        if algo is not None:
            algo.stop()
        if started_ray:
            ray.shutdown()


def _checkpoint_timesteps(path: Path) -> int:
    meta = path / META_FILE
    if not meta.is_file():
        raise ConfigError(f"--resume {path}: not a checkpoint of transport train --engine rllib "
                          f"(no {META_FILE})")
    return int(json.loads(meta.read_text())["timesteps"])


def _restored_timesteps(algo) -> int:
    """The agent-step count a restored Algorithm carries (RLlib's lifetime metric)."""
    from ray.rllib.utils.metrics import ENV_RUNNER_RESULTS, NUM_MODULE_STEPS_SAMPLED_LIFETIME

    return int(algo.metrics.peek((ENV_RUNNER_RESULTS, NUM_MODULE_STEPS_SAMPLED_LIFETIME, MODULE_ID),
                                 default=0))


def run_from_cli(args, cfg: TrainConfig) -> int:
    """``transport train --engine rllib`` with the ``TrainConfig`` of
    ``agents.train_config.config_from_cli``."""
    settings = RLlibSettings(num_env_runners=args.num_env_runners, envs_per_runner=args.envs_per_runner,
                             num_learners=args.num_learners or 0, address=args.address)
    if args.smoke:
        # SB3's batched smoke fixes N = 3 (no padding there); here N varies, as in a real run.
        cfg = cfg.replace(n_range=(2, 3))
        if args.num_env_runners is None:
            settings = dataclasses.replace(settings, num_env_runners=1)
    result = train_rllib(cfg, settings, resume=args.resume)
    print(f"wrote {result.model_path} at {result.num_timesteps} agent steps")
    return 0
