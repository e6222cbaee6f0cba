"""``transport train``: PPO with one policy shared by every robot, on ``BatchedVecEnv``.

``train(TrainConfig(...))`` seeds everything from ``TrainConfig.seed`` (python, numpy,
torch, the action space, and every env copy: see ``agents.sb3.vec_env``), then runs SB3's
PPO with a progress bar and writes into ``out_dir``:

    train_config.json             the config of the run (one more file per resume)
    tb/ppo_1/                     TensorBoard: SB3's rollout/ and train/ scalars, the named
                                  reward terms (episode_terms/), episode ends (episode/),
                                  evaluation (eval/, eval_reference/), throughput (time/)
    checkpoints/ppo_<T>_steps.zip every ``checkpoint_freq`` timesteps
    evaluations.jsonl             every evaluation, with per-episode metrics
    model.zip, summary.json       the final model; throughput and the last evaluation

Timesteps are SB3's: one per VecEnv slot per step, and every slot is a robot (see
``agents.sb3.vec_env``); ``summary.json`` also counts agent steps. ``train(cfg,
resume=CHECKPOINT)`` continues a run: the networks, the optimiser state, the timestep
count and the rollout shape (n_steps, batch_size, gamma, gae_lambda) come from the
checkpoint; the step-size knobs in ``RESUME_OVERRIDES`` come from ``cfg``, so a later
stage can take smaller steps; ``total_timesteps`` counts from the run's start, and the envs
are re-seeded from (seed, timesteps) so the resumed run does not replay its first
episodes. ``TrainConfig.smoke()`` is a seconds-long run that exercises all of it.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import torch as th
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import CallbackList, CheckpointCallback
from stable_baselines3.common.save_util import load_from_zip_file

from agents.memory import recorded_memory
from agents.sb3.callbacks import (
    EpisodeStatsCallback,
    EvaluationCallback,
    ProgressCallback,
    ThroughputCallback,
    Timers,
)
from agents.sb3.networks import ScaledObservation, TeamCriticPolicy
from agents.sb3.policy import check_model_zip
from agents.sb3.vec_env import BatchedVecEnv, ScaledReward
from agents.train_config import TrainConfig, TrainResult, derived_seed
from transport_env.errors import ConfigError


def make_vec_env(cfg: TrainConfig, seed: int) -> BatchedVecEnv:
    venv = BatchedVecEnv(cfg.source(), cfg.n_envs, seed=seed, memory=cfg.memory_spec, nthread=cfg.nthread,
                         critic=cfg.critic == "team", residual=cfg.residual_spec,
                         internal_force_weight=cfg.internal_force_weight)
    if (cfg.n_steps * venv.num_envs) % cfg.batch_size:
        print(f"note: batch_size={cfg.batch_size} does not divide the rollout of n_steps * slots = "
              f"{cfg.n_steps} * {venv.num_envs}; the last minibatch of each epoch is smaller")
    return venv


def make_model(cfg: TrainConfig, env, tb_dir: Path) -> PPO:
    team = cfg.critic == "team"
    policy_kwargs = {
        "features_extractor_class": ScaledObservation,
        "features_extractor_kwargs": {
            "memory": None if cfg.memory_spec is None else cfg.memory_spec.to_dict(), "critic": team,
            "residual": None if cfg.residual_spec is None else cfg.residual_spec.to_dict()},
        "net_arch": {"pi": list(cfg.net_arch), "vf": list(cfg.net_arch)},
        "activation_fn": th.nn.Tanh,
        "log_std_init": cfg.log_std_init,
    }
    if team:
        policy_kwargs["actor_dim"] = cfg.actor_dim
    return PPO(
        TeamCriticPolicy if team else "MlpPolicy", env, learning_rate=cfg.learning_rate, n_steps=cfg.n_steps,
        batch_size=cfg.batch_size, n_epochs=cfg.n_epochs, gamma=cfg.gamma, gae_lambda=cfg.gae_lambda,
        clip_range=cfg.clip_range, ent_coef=cfg.ent_coef, vf_coef=cfg.vf_coef,
        max_grad_norm=cfg.max_grad_norm, target_kl=cfg.target_kl, policy_kwargs=policy_kwargs,
        tensorboard_log=str(tb_dir), seed=cfg.seed, device="cpu", verbose=0,
    )


RESUME_OVERRIDES = ("learning_rate", "clip_range", "n_epochs", "ent_coef", "vf_coef", "max_grad_norm",
                    "target_kl")
"""PPO settings a resumed run takes from its ``TrainConfig`` rather than its checkpoint."""


CHECKPOINT_FIELDS = ("n_steps", "batch_size", "gamma", "gae_lambda")
"""PPO settings a resumed run keeps from its checkpoint (``train_config_resume_*.json``
records these values, not the config's)."""


def _initial(value: Any) -> Any:
    """A hyperparameter as SB3 saves it (a number, None, or a schedule) at the run's start."""
    return value(1.0) if callable(value) else value


def _same_shape_space(saved_space, checkpoint: str | Path, space) -> dict[str, Any]:
    """Let a checkpoint resume on an env whose observation bounds moved but whose fields
    did not (an arm-angle bound that moved from 81 to 90 deg). The networks
    never read the bounds (``ScaledObservation`` uses fixed scales), so only the shape
    must agree; SB3 compares whole Boxes and would refuse."""
    if saved_space.shape != space.shape:
        raise ConfigError(f"checkpoint {checkpoint} takes observations of shape "
                          f"{saved_space.shape}, the env gives {space.shape}")
    return {"observation_space": space}


def _check_same_memory(saved: dict[str, Any], checkpoint: str | Path, cfg: TrainConfig) -> None:
    """Refuse to resume with another memory than the checkpoint's. The observation shape
    does not tell a leaky integral from a pure one, and the resumed model would keep the
    checkpoint's ``MemorySpec`` in its policy kwargs (which ``PPOPolicy`` and the
    evaluations use) while the training envs integrated with the config's."""
    recorded = recorded_memory(saved["policy_kwargs"])
    wanted = cfg.memory_spec
    if recorded != wanted:
        raise ConfigError(f"checkpoint {checkpoint} was trained with memory {recorded}, the config "
                          f"asks for {wanted}; a resume must keep the memory (use init_from for "
                          "a new run from its weights)")


def warm_start(model: PPO, path: str | Path) -> list[str]:
    """Load the weights of the model at ``path`` into ``model``; returns the names of the
    tensors that were widened. A first-layer weight of the old model may have fewer input
    columns than the new one: those are copied and the new columns stay zero, so the new
    model's outputs equal the old one's whatever the new inputs are. Any other mismatch
    is an error."""
    check_model_zip(path)
    _, params, _ = load_from_zip_file(path, device="cpu")
    old = params["policy"]
    new = model.policy.state_dict()
    if set(old) != set(new):
        raise ConfigError(f"init_from {path}: its networks differ from this run's "
                          f"(tensors {sorted(set(old) ^ set(new))})")
    widened = []
    for name, tensor in old.items():
        target = new[name]
        if name.endswith("inv_scale"):  # ScaledObservation's fixed scales: this run's own
            continue
        if tensor.shape == target.shape:
            target.copy_(tensor)
        elif tensor.ndim == 2 and tensor.shape[0] == target.shape[0] and tensor.shape[1] < target.shape[1]:
            target.zero_()
            target[:, : tensor.shape[1]] = tensor
            widened.append(name)
        else:
            raise ConfigError(f"init_from {path}: {name} has shape {tuple(tensor.shape)}, this run's "
                              f"{tuple(target.shape)}; only first-layer inputs may be added")
    model.policy.load_state_dict(new)
    return widened


def train(cfg: TrainConfig, resume: str | Path | None = None) -> TrainResult:
    """Run (or resume) one training run; see the module docstring for what it writes."""
    out = Path(cfg.out_dir)
    ckpt_dir, tb_dir = out / "checkpoints", out / "tb"
    if resume is None and ckpt_dir.is_dir() and any(ckpt_dir.iterdir()):
        raise ConfigError(f"{out} already holds a run; pass --resume CHECKPOINT or another --out")
    out.mkdir(parents=True, exist_ok=True)
    th.set_num_threads(cfg.torch_threads)

    venv = make_vec_env(cfg, cfg.seed)
    try:
        env = ScaledReward(venv, cfg.effective_reward_scale)
        record = cfg.to_dict()
        if resume is None:
            model = make_model(cfg, env, tb_dir)  # seeds python, numpy, torch and the envs
            if cfg.init_from is not None:
                widened = warm_start(model, cfg.init_from)
                print(f"init_from {cfg.init_from}: weights loaded" +
                      (f"; new inputs start at zero in {', '.join(widened)}" if widened else ""))
            config_name = "train_config.json"
        else:
            # The checkpoint's saved attributes, read without building a second model.
            check_model_zip(resume)
            saved, _, _ = load_from_zip_file(resume, device="cpu")
            for name in RESUME_OVERRIDES:
                before = _initial(saved[name])
                if before != getattr(cfg, name):
                    print(f"resume: {name} {before} (checkpoint) -> {getattr(cfg, name)} (config)")
            _check_same_memory(saved, resume, cfg)
            for name in CHECKPOINT_FIELDS:  # the rollout shape stays the checkpoint's
                if saved[name] != getattr(cfg, name):
                    print(f"resume: {name}={getattr(cfg, name)} in the config is ignored; the "
                          f"checkpoint's {saved[name]} is used")
                record[name] = saved[name]
            model = PPO.load(resume, env=env, device="cpu", tensorboard_log=str(tb_dir),
                             custom_objects=_same_shape_space(saved["observation_space"], resume,
                                                              env.observation_space),
                             **{name: getattr(cfg, name) for name in RESUME_OVERRIDES})
            # Fresh streams for the rest of the run, reproducible from (seed, timesteps).
            model.set_random_seed(derived_seed(cfg.seed, model.num_timesteps))
            config_name = f"train_config_resume_{model.num_timesteps}.json"
        remaining = cfg.total_timesteps - model.num_timesteps
        if remaining <= 0:  # refused before the run's folder records a resume that did not run
            raise ConfigError(f"the checkpoint is at {model.num_timesteps} timesteps, already at or past "
                              f"total_timesteps={cfg.total_timesteps}")
        (out / config_name).write_text(json.dumps(record, indent=2) + "\n")

        timers = Timers()
        throughput = ThroughputCallback(venv, timers)
        evaluation = EvaluationCallback(cfg.eval_episode_configs(), cfg.eval_freq, cfg.reference_policy,
                                        out / "evaluations.jsonl", timers)
        callbacks = CallbackList([
            throughput,  # first, so its end-of-training accounting precedes the final evaluation
            EpisodeStatsCallback(),
            CheckpointCallback(max(cfg.checkpoint_freq // venv.num_envs, 1), str(ckpt_dir),
                               name_prefix="ppo"),
            evaluation,
            *([ProgressCallback()] if cfg.progress_bar else []),  # SB3's own bar counts past its total
        ])
        vector = venv.venv
        groups = len(vector.groups)
        threads = (f"{groups} groups of one N on a pool of {vector.nthread} threads" if vector.pooled
                   else f"{groups} group(s) of one N, {vector.nthread} threads per batch")
        where = f"on mujoco.batch ({threads}), copies per N {vector.copies}"
        print(f"transport train: {cfg.n_envs} env copies, {venv.num_envs} slots, {where}, scenario "
              f"{cfg.scenario!r}, N in {cfg.n_range}, {remaining} timesteps to go, out {out}")
        model.learn(remaining, callback=callbacks, tb_log_name="ppo", reset_num_timesteps=resume is None)
        model_path = out / "model.zip"
        model.save(model_path)
        stats = throughput.summary()
        summary = {"num_timesteps": int(model.num_timesteps), "throughput": stats,
                   "last_eval": evaluation.last_summary, "reference_eval": evaluation.reference_summary,
                   "physics": venv.physics_stats()}
        (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
        _print_throughput(stats)
        return TrainResult(out, model_path, int(model.num_timesteps), stats, evaluation.last_summary)
    finally:
        venv.close()


def _print_throughput(s: dict[str, float]) -> None:
    print(f"throughput: {s['agent_steps_per_s']:.0f} agent-steps/s ({s['slot_steps_per_s']:.0f} "
          f"slot-steps/s; padding {s['padding_fraction']:.0%} of slots), excluding evaluation")
    print(f"time: env stepping {s['env_s']:.1f} s (inside the vector env's step and reset "
          f"{s['physics_s']:.1f} s), policy inference/bookkeeping {s['inference_s']:.1f} s, learning "
          f"{s['learn_s']:.1f} s, evaluation {s['eval_s']:.1f} s; env/learn = "
          f"{s['env_over_learn']:.2f}")


def run_from_cli(args, cfg: TrainConfig) -> int:
    """``transport train`` (``--engine sb3``) with the TrainConfig of ``config_from_cli``."""
    result = train(cfg, resume=args.resume)
    print(f"wrote {result.model_path} at {result.num_timesteps} timesteps")
    return 0
