"""SB3 callbacks for ``agents.sb3.train``: reward-term logging, evaluation, time accounting,
the progress bar (moved by ``agents.progress.advance``, as the RLlib engine's is)."""

from __future__ import annotations

import json
import math
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from agents.progress import advance
from agents.sb3.residual_policy import acting_policy
from agents.sb3.vec_env import BatchedVecEnv
from transport_env.benchmark.evaluation import EpisodeResult, evaluate, summary
from transport_env.config import TransportConfig
from transport_env.task import REWARD_TERMS, TERMINATION_REASONS


@dataclass
class Timers:
    """Wall-clock seconds, shared by the callbacks that fill them (mutable on purpose)."""

    rollout_s: float = 0.0  # collecting rollouts, evaluation excluded
    learn_s: float = 0.0  # PPO.train(): the gradient updates
    eval_s: float = 0.0  # evaluation episodes (run inside the rollout loop)


class EpisodeStatsCallback(BaseCallback):
    """Logs, over the last ``window`` episodes, the mean per-episode sum of each named
    reward term (``episode_terms/<term>``; they add up to ``rollout/ep_rew_mean``), the same
    per step (``episode_terms_per_step/<term>``: each episode's sum over its length, which
    the staggered first episodes of a run make differ), the mean N, and the fraction of
    episodes ending by each termination reason or by truncation."""

    def __init__(self, window: int = 100):
        super().__init__()
        self.terms: deque[dict[str, float]] = deque(maxlen=window)
        self.reasons: deque[str | None] = deque(maxlen=window)
        self.n_robots: deque[int] = deque(maxlen=window)
        self.lengths: deque[int] = deque(maxlen=window)

    def _on_step(self) -> bool:
        for info in self.locals["infos"]:
            terms = info.get("episode_reward_terms")
            if terms is not None:  # once per episode, on the copy's first slot
                self.terms.append(terms)
                self.reasons.append(info["termination_reason"])
                self.n_robots.append(info["n_robots"])
                self.lengths.append(max(int(info["episode"]["l"]), 1))
        return True

    def _on_rollout_end(self) -> None:
        if not self.terms:
            return
        for name in REWARD_TERMS:
            self.logger.record(f"episode_terms/{name}", float(np.mean([t[name] for t in self.terms])))
            self.logger.record(f"episode_terms_per_step/{name}", float(np.mean(
                [t[name] / n for t, n in zip(self.terms, self.lengths, strict=True)])))
        self.logger.record("episode/n_robots_mean", float(np.mean(self.n_robots)))
        for reason in (*TERMINATION_REASONS, None):
            share = float(np.mean([r == reason for r in self.reasons]))
            self.logger.record(f"episode/end_{reason or 'truncated'}", share)


class EvaluationCallback(BaseCallback):
    """Scores the current policy (deterministic) on fixed seeded episodes with
    ``transport_env.benchmark.evaluation`` at timestep 0, at every multiple of ``eval_freq`` and at
    the end, and logs ``eval/*`` next to a reference policy's ``eval_reference/*`` on the
    same episodes (evaluated once per launch; skipped with a message if it fails to load
    or run). Every evaluation is also appended to ``log_path`` as one JSON line."""

    def __init__(self, episodes: list[tuple[int, TransportConfig]], eval_freq: int,
                 reference: str | None, log_path: Path, timers: Timers, verbose: int = 1):
        super().__init__(verbose)
        self.episodes = episodes
        self.eval_freq = eval_freq
        self.reference = reference
        self.log_path = Path(log_path)
        self.timers = timers
        self.reference_summary: dict[str, float] | None = None
        self.last_summary: dict[str, float] | None = None
        self._next = 0
        self._last_eval_at = -1

    def _on_training_start(self) -> None:
        self._started = time.perf_counter()
        self._eval_before = self.timers.eval_s
        if self.reference is not None:
            self._evaluate_reference()
        if self.num_timesteps == 0:
            self._evaluate()
        else:  # a resumed run: its checkpoint step is not an evaluation point
            self._next = (self.num_timesteps // self.eval_freq + 1) * self.eval_freq

    def _on_step(self) -> bool:
        if self.num_timesteps >= self._next:
            self._evaluate()
        return True

    def _on_training_end(self) -> None:
        if self._last_eval_at != self.num_timesteps:
            self._evaluate()

    def _evaluate_reference(self) -> None:
        from transport_env.benchmark.registry import load_policy

        start = time.perf_counter()
        try:
            results = evaluate(load_policy(self.reference), self.episodes)
        except Exception as exc:  # the reference is optional and may be mid-development
            print(f"evaluation: reference policy {self.reference!r} skipped: "
                  f"{type(exc).__name__}: {exc}")
            return
        finally:
            self.timers.eval_s += time.perf_counter() - start
        self.reference_summary = summary(results)
        self._append("reference", results, self.reference_summary)

    def _evaluate(self) -> None:
        start = time.perf_counter()
        model = self.model
        results = evaluate(lambda env: acting_policy(model, env), self.episodes)
        self.timers.eval_s += time.perf_counter() - start
        self.last_summary = summary(results)
        self._append("ppo", results, self.last_summary)
        for key, value in self.last_summary.items():
            self.logger.record(f"eval/{key}", value)
        for key, value in (self.reference_summary or {}).items():
            self.logger.record(f"eval_reference/{key}", value)
        self.logger.dump(self.num_timesteps)
        self._last_eval_at = self.num_timesteps
        # The next multiple of eval_freq, so evaluation points do not drift with n_envs.
        self._next = (self.num_timesteps // self.eval_freq + 1) * self.eval_freq
        if self.verbose:
            ref = self.reference_summary
            print(f"eval @ {self.num_timesteps}: success {self.last_summary['success_rate']:.2f}, "
                  f"speed err {self.last_summary['speed_error_rel']:.3f}, "
                  f"heading err {self.last_summary['heading_error_deg']:.2f} deg"
                  + (f" (reference: success {ref['success_rate']:.2f}, speed err "
                     f"{ref['speed_error_rel']:.3f}, heading err {ref['heading_error_deg']:.2f} deg)"
                     if ref else ""))

    def _append(self, policy: str, results: list[EpisodeResult], summary: dict[str, float]) -> None:
        # Wall time of this launch's training so far, evaluation excluded (a resumed run
        # starts at 0 again): what "time to threshold" counts.
        train_wall = time.perf_counter() - self._started - (self.timers.eval_s - self._eval_before)
        row = {"timesteps": int(self.num_timesteps), "policy": policy, "summary": summary,
               "train_wall_s": round(train_wall, 3),
               "episodes": [r.metrics.as_dict() for r in results]}
        with self.log_path.open("a") as f:
            f.write(json.dumps(row) + "\n")


class ProgressCallback(BaseCallback):
    """A tqdm bar of the timesteps trained, from the run's start (a resume starts at its
    checkpoint's count). Its total is the count the run reaches: PPO trains whole rollouts
    of ``n_steps`` x slots, so a run asked for T timesteps trains T rounded up to whole
    rollouts (SB3's own bar has the total T and counts past it)."""

    def _on_training_start(self) -> None:
        from tqdm import tqdm

        start = self.model.num_timesteps
        rollout = self.model.n_steps * self.training_env.num_envs
        asked = self.locals["total_timesteps"] - start  # SB3 passes the absolute target
        self.bar = tqdm(total=start + math.ceil(asked / rollout) * rollout, initial=start,
                        unit="step", dynamic_ncols=True)

    def _on_step(self) -> bool:
        advance(self.bar, self.model.num_timesteps)
        return True

    def _on_training_end(self) -> None:
        self.bar.close()


class ThroughputCallback(BaseCallback):
    """Splits wall time into rollout collection (env stepping vs the rest) and learning,
    logs ``time/*`` every rollout and leaves a ``summary()`` at the end.

    Definitions: ``env_s`` is the trainer's wall time inside ``VecEnv.step``; ``physics_s``
    the time inside the vector env's step and reset; ``learn_s`` the time in
    ``PPO.train()``, i.e. between a rollout's end and the next one's start; evaluation
    time is kept apart.
    """

    def __init__(self, venv: BatchedVecEnv, timers: Timers):
        super().__init__()
        self.venv = venv
        self.timers = timers
        self._rollout_start = 0.0
        self._rollout_end: float | None = None
        self._eval_at_start = 0.0

    def _on_training_start(self) -> None:
        v = self.venv
        self._base = (v.step_wall_s, v.agent_steps, v.slot_steps, v.physics_stats()["physics_s"])
        self._started = time.perf_counter()

    def _on_rollout_start(self) -> None:
        now = time.perf_counter()
        if self._rollout_end is not None:
            self.timers.learn_s += now - self._rollout_end
        self._rollout_start = now
        self._eval_at_start = self.timers.eval_s

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        now = time.perf_counter()
        eval_in_rollout = self.timers.eval_s - self._eval_at_start
        self.timers.rollout_s += now - self._rollout_start - eval_in_rollout
        self._rollout_end = now
        s = self._counts()
        busy = self.timers.rollout_s + self.timers.learn_s
        self.logger.record("time/agent_steps_per_s", s["agent_steps"] / max(busy, 1e-9))
        if self.timers.learn_s > 0:  # no ratio before the first gradient update
            self.logger.record("time/env_over_learn", s["env_s"] / self.timers.learn_s)
        self.logger.record("time/padding_fraction", 1.0 - s["agent_steps"] / max(s["slot_steps"], 1))

    def _on_training_end(self) -> None:
        if self._rollout_end is not None:
            self.timers.learn_s += time.perf_counter() - self._rollout_end
            self._rollout_end = None

    def _counts(self) -> dict[str, float]:
        v = self.venv
        return {"env_s": v.step_wall_s - self._base[0], "agent_steps": v.agent_steps - self._base[1],
                "slot_steps": v.slot_steps - self._base[2]}

    def summary(self) -> dict[str, float]:
        s = self._counts()
        t = self.timers
        physics_s = self.venv.physics_stats()["physics_s"] - self._base[3]
        busy = t.rollout_s + t.learn_s
        return {
            "wall_s": time.perf_counter() - self._started,
            "agent_steps": s["agent_steps"],
            "slot_steps": s["slot_steps"],
            "agent_steps_per_s": s["agent_steps"] / max(busy, 1e-9),
            "slot_steps_per_s": s["slot_steps"] / max(busy, 1e-9),
            "rollout_s": t.rollout_s,
            "env_s": s["env_s"],
            "physics_s": physics_s,
            "inference_s": t.rollout_s - s["env_s"],
            "learn_s": t.learn_s,
            "eval_s": t.eval_s,
            "env_over_learn": s["env_s"] / max(t.learn_s, 1e-9),
            "padding_fraction": 1.0 - s["agent_steps"] / max(s["slot_steps"], 1),
        }
