"""A soak test: random full-torque actions over random configs, counting what went wrong.

Each episode draws a config (N in [2, 32], every payload shape, sensor noise, motor
failures, a mass change, rolling resistance) and drives every motor with full-torque
commands. ``adversarial`` adds structured patterns a random walk rarely hits: every
robot pushing the same way, square waves, arms slammed into their stops and
out-of-range commands (which the env clips). Every step is checked for NaN, and the
worst constraint violations are tracked: grasp stretch (arm tip to grasp point) and
how far an arm has gone past its stop.
"""

from __future__ import annotations

import math
import time
import traceback
from collections import Counter
from collections.abc import Callable
from dataclasses import asdict, dataclass, field

import mujoco
import numpy as np

from transport_env.benchmark.scenarios import _random_payload
from transport_env.config import MotorFailure, TransportConfig
from transport_env.env import TransportEnv
from transport_env.errors import ConfigError, check_int_range
from transport_env.robot import MAX_ROLLING_RESISTANCE, RobotSpec

SOAK_ROBOTS = (2, 32)
EPISODE_S = (1.0, 6.0)
"""Episode lengths are drawn from this range, s: short, so that many configs are seen."""
ADVERSARIAL_PATTERNS = ("random", "common", "square", "arms-to-stop", "out-of-range")


@dataclass
class SoakResult:
    """What a soak saw. Lengths in mm, angles in deg, throughput in env steps per wall s."""

    steps: int = 0
    episodes: int = 0
    refused_configs: int = 0
    endings: dict[str, int] = field(default_factory=dict)
    crashes: int = 0
    crash_messages: list[str] = field(default_factory=list)
    nan_steps: int = 0
    max_grasp_stretch_mm: float = 0.0
    max_arm_past_stop_deg: float = 0.0
    worst_stretch_config: dict | None = None
    worst_past_stop_config: dict | None = None
    max_wheel_spin_rad_s: float = 0.0
    """The fastest any drive wheel spun. ``unstable`` compares its rim speed with
    ``task.UNSTABLE_SPEED``, so this is what shows that no wheel chattered."""
    worst_wheel_spin_config: dict | None = None
    abnormal_episodes: list[dict] = field(default_factory=list)
    robots_seen: list[int] = field(default_factory=list)
    shapes_seen: dict[str, int] = field(default_factory=dict)
    wall_s: float = 0.0
    steps_per_s: float = 0.0
    cpu_s: float = 0.0
    """CPU time of the soak process: on a shared machine wall time also counts the waits."""
    complete: bool = False
    command: str = ""

    def as_dict(self) -> dict:
        return asdict(self)


def soak_config(rng: np.random.Generator, n: int | None = None) -> TransportConfig:
    """A random config: payload from the robustness suite's generator, plus noise, events,
    rolling resistance and any target speed and heading."""
    n = int(rng.integers(SOAK_ROBOTS[0], SOAK_ROBOTS[1] + 1)) if n is None else n
    payload = _random_payload(rng, n)
    duration = float(rng.uniform(*EPISODE_S))
    failures = tuple(MotorFailure(int(r), float(rng.uniform(0, duration)))
                     for r in rng.choice(n, size=int(rng.integers(0, min(n, 4))), replace=False))
    mass_change = None
    if rng.random() < 0.5:
        capacity = RobotSpec().payload_capacity * n
        top = min(10.0, capacity / payload["payload_mass"])
        mass_change = {"time_s": float(rng.uniform(0, duration)), "factor": float(rng.uniform(0.1, top))}
    rolling = float(rng.uniform(0, MAX_ROLLING_RESISTANCE)) if rng.random() < 0.5 else 0.0
    return TransportConfig(
        n_robots=n,
        target_speed=float(rng.uniform(0.0, 0.5)),
        target_heading_deg=float(rng.uniform(-180.0, 180.0)),
        duration_s=duration,
        obs_noise=float(rng.choice([0.0, 1.0, rng.uniform(0.0, 10.0)])),
        motor_failures=failures,
        mass_change=mass_change,
        robot={"wheel_rolling_resistance": rolling},
        **payload,
    )


class _Actions:
    """Full-torque commands of one episode, in one of ``ADVERSARIAL_PATTERNS``."""

    def __init__(self, rng: np.random.Generator, n: int, adversarial: bool, pattern: str | None = None):
        self.rng, self.n = rng, n
        self.pattern = str(rng.choice(ADVERSARIAL_PATTERNS)) if adversarial else "random"
        if pattern is not None:  # drawn all the same, so a forced pattern sees the same episodes
            self.pattern = pattern
        self.period = int(rng.integers(1, 60))  # control steps per half-wave / hold
        self.held = self._signs()

    def _signs(self) -> np.ndarray:
        return self.rng.choice([-1.0, 1.0], size=(self.n, 3))

    def __call__(self, k: int) -> np.ndarray:
        p = self.pattern
        if p == "random":
            return self._signs()
        if k % self.period == 0:
            self.held = self._signs()
        if p == "common":  # every robot the same command: the largest net force
            return np.broadcast_to(self.held[0], (self.n, 3)).copy()
        if p == "square":
            sign = 1.0 if (k // self.period) % 2 == 0 else -1.0
            return sign * np.broadcast_to(self.held[0], (self.n, 3))
        if p == "arms-to-stop":  # arms held against a stop, wheels full and random
            act = self._signs()
            act[:, 2] = self.held[:, 2]
            return act
        return self._signs() * self.rng.uniform(1.0, 1e3, size=(self.n, 3))  # clipped by the env


def run_soak(steps: int, seed: int = 0, adversarial: bool = False, robots: tuple[int, ...] | None = None,
             progress: bool = True, checkpoint: Callable[[SoakResult], None] | None = None,
             checkpoint_every: int = 20_000, pattern: str | None = None) -> SoakResult:
    """Step random episodes until ``steps`` env steps are done.

    ``robots``: cycle through these N values instead of drawing N at random (tests use it
    to cover given sizes). ``pattern``: every episode in this one of ``ADVERSARIAL_PATTERNS``
    (the configs and seeds are those of the same soak without it). ``checkpoint`` is called
    with the result so far (``complete`` False) about every ``checkpoint_every`` steps, at
    the end of an episode, so a long soak that is stopped keeps what it saw. An episode
    that ends ``unstable``, crashes or sees a NaN is kept in ``abnormal_episodes`` (the
    first ``MAX_KEPT``), with what ``replay_episode`` needs to run it again.
    """
    from tqdm import tqdm

    check_int_range("steps", steps, 1)  # 0 or fewer ran nothing and reported a clean, empty soak
    if pattern is not None and pattern not in ADVERSARIAL_PATTERNS:
        raise ConfigError(f"pattern must be one of {', '.join(ADVERSARIAL_PATTERNS)}, got {pattern!r}")
    rng = np.random.default_rng(seed)
    result = SoakResult()
    endings: Counter[str] = Counter()
    shapes: Counter[str] = Counter()
    seen: set[int] = set()
    bar = tqdm(total=steps, unit="step", desc="soak", disable=not progress, smoothing=0.05)
    start = time.perf_counter(), time.process_time()
    while result.steps < steps:
        n = None if robots is None else robots[result.episodes % len(robots)]
        config = soak_config(rng, n)
        # Seeds of their own, so that one episode can be replayed without the rest.
        env_seed, action_seed = (int(x) for x in rng.integers(2**31, size=2))
        try:
            env = TransportEnv(config)
        except ConfigError:
            result.refused_configs += 1  # e.g. a random layout with no room: refused by name
            continue
        seen.add(config.n_robots)
        shapes[config.payload_shape] += 1
        episode = _Episode(env, env_seed, action_seed, adversarial, pattern)
        episode.run(steps - result.steps, result)
        result.steps += episode.steps
        endings[episode.ending] += 1
        if episode.abnormal and len(result.abnormal_episodes) < MAX_KEPT:
            result.abnormal_episodes.append(episode.record())
        result.episodes += 1
        bar.update(episode.steps)
        bar.set_postfix(episodes=result.episodes, refused=result.refused_configs, **dict(endings))
        _tally(result, start, endings, shapes, seen)
        crossed = result.steps // checkpoint_every > (result.steps - episode.steps) // checkpoint_every
        if checkpoint is not None and crossed:
            checkpoint(result)
    bar.close()
    _tally(result, start, endings, shapes, seen)
    result.complete = True
    return result


MAX_KEPT = 20
"""Abnormal episodes (and crash messages) kept in a soak result; all are counted."""


class _Episode:
    """One soak episode: full-torque commands into ``env`` from its reset, checking every
    step (NaN in observations, reward and ``state()``; grasp stretch; arm past its stop)."""

    def __init__(self, env: TransportEnv, env_seed: int, action_seed: int, adversarial: bool,
                 pattern: str | None = None):
        self.env, self.env_seed, self.action_seed, self.adversarial = env, env_seed, action_seed, adversarial
        self.actions = _Actions(np.random.default_rng(action_seed), env.config.n_robots, adversarial, pattern)
        self.steps = self.nan_steps = 0
        self.ending = "truncated"
        self.message = ""
        self.max_abs_qvel = 0.0
        self.bad_qacc_warnings = 0

    @property
    def abnormal(self) -> bool:
        return self.ending in ("unstable", "crash") or self.nan_steps > 0

    def run(self, budget: int, result: SoakResult,
            visit: Callable[[TransportEnv, int], None] | None = None) -> None:
        """Step until the episode ends or ``budget`` steps are done, folding the checks into
        ``result`` (worsts, NaN steps, crashes); ``visit(env, k)`` after step k."""
        env, config, actions = self.env, self.env.config, self.actions
        limit = config.robot.arm_limit
        try:
            env.reset(seed=self.env_seed)
            agents = list(env.possible_agents)
            phys = env.physics
            while env.agents and self.steps < budget:
                obs, rew, term, trunc, info = env.step(dict(zip(agents, actions(self.steps), strict=True)))
                self.steps += 1
                if visit is not None:
                    visit(env, self.steps)
                if not (np.isfinite(np.stack(list(obs.values()))).all()
                        and math.isfinite(rew[agents[0]]) and np.isfinite(env.state()).all()):
                    self.nan_steps += 1
                stretch = 1e3 * float(phys.grasp_residuals().max())
                if stretch > result.max_grasp_stretch_mm:
                    result.max_grasp_stretch_mm = stretch
                    result.worst_stretch_config = self.where()
                past = math.degrees(float(np.abs(phys.data.qpos[phys.arm_qpos]).max()) - limit)
                if past > result.max_arm_past_stop_deg:
                    result.max_arm_past_stop_deg = past
                    result.worst_past_stop_config = self.where()
                spin = float(np.abs(phys.data.qvel[phys.wheel_dof]).max())
                if spin > result.max_wheel_spin_rad_s:
                    result.max_wheel_spin_rad_s = spin
                    result.worst_wheel_spin_config = self.where()
                if any(term.values()):
                    self.ending = env.termination_reason
                    self.max_abs_qvel = float(np.abs(phys.data.qvel).max())
                    self.bad_qacc_warnings = phys.warning_count(mujoco.mjtWarning.mjWARN_BADQACC)
            if env.agents:
                self.ending = "cut_short"  # the step budget ran out mid-episode
        except Exception as exc:  # noqa: BLE001 - a soak counts crashes instead of stopping
            result.crashes += 1
            self.ending = "crash"
            self.message = "".join(traceback.format_exception_only(exc)).strip()
            if len(result.crash_messages) < MAX_KEPT:
                result.crash_messages.append(self.message)
        result.nan_steps += self.nan_steps

    def where(self) -> dict:
        """The pattern, seeds and config of this episode (a worst case's provenance)."""
        return {"pattern": self.actions.pattern, "env_seed": self.env_seed, "action_seed": self.action_seed,
                "step": self.steps, **self.env.config.to_dict()}

    def record(self) -> dict:
        """What ``replay_episode`` needs, and what was seen."""
        return {"ending": self.ending, "step": self.steps, "nan_steps": self.nan_steps,
                "max_abs_qvel": self.max_abs_qvel, "bad_qacc_warnings": self.bad_qacc_warnings,
                "message": self.message, "pattern": self.actions.pattern,
                "env_seed": self.env_seed, "action_seed": self.action_seed, "adversarial": self.adversarial,
                "config": self.env.config.to_dict()}


def replay_episode(record: dict, visit: Callable[[TransportEnv, int], None] | None = None) -> SoakResult:
    """Run one kept episode of ``SoakResult.abnormal_episodes`` again (``visit(env, k)`` is
    called after each step), with the soak's checks; its ending is the one key of
    ``endings``."""
    env = TransportEnv(TransportConfig.from_dict(record["config"]))
    episode = _Episode(env, record["env_seed"], record["action_seed"], record["adversarial"],
                       record["pattern"])
    result = SoakResult()
    episode.run(record["step"], result, visit)
    result.steps, result.episodes, result.endings = episode.steps, 1, {episode.ending: 1}
    if episode.abnormal:
        result.abnormal_episodes.append(episode.record())
    return result


def _tally(result: SoakResult, start: tuple[float, float], endings: Counter, shapes: Counter,
           seen: set[int]) -> None:
    result.wall_s = time.perf_counter() - start[0]
    result.cpu_s = time.process_time() - start[1]
    result.steps_per_s = result.steps / result.wall_s
    result.endings = dict(sorted(endings.items()))
    result.shapes_seen = dict(sorted(shapes.items()))
    result.robots_seen = sorted(seen)


def merge(parts: list[dict]) -> dict:
    """One result from soaks run side by side (``as_dict`` of each, e.g. seeds 0, 1, 2):
    counts add up, worsts are the worst, throughput is total steps over summed wall time
    (so per process, as a single soak reports it)."""
    out = SoakResult().as_dict()
    for part in parts:
        for key in ("steps", "episodes", "refused_configs", "crashes", "nan_steps", "wall_s"):
            out[key] += part[key]
        out["cpu_s"] += part.get("cpu_s", 0.0)  # older soaks did not measure it
        for name, count in part["endings"].items():
            out["endings"][name] = out["endings"].get(name, 0) + count
        for name, count in part["shapes_seen"].items():
            out["shapes_seen"][name] = out["shapes_seen"].get(name, 0) + count
        out["crash_messages"] += part["crash_messages"]
        out["abnormal_episodes"] += part.get("abnormal_episodes", [])  # older soaks kept none
        out["robots_seen"] = sorted(set(out["robots_seen"]) | set(part["robots_seen"]))
        if part["max_grasp_stretch_mm"] >= out["max_grasp_stretch_mm"]:
            out["max_grasp_stretch_mm"] = part["max_grasp_stretch_mm"]
            out["worst_stretch_config"] = part["worst_stretch_config"]
        if part["max_arm_past_stop_deg"] >= out["max_arm_past_stop_deg"]:
            out["max_arm_past_stop_deg"] = part["max_arm_past_stop_deg"]
            out["worst_past_stop_config"] = part.get("worst_past_stop_config")  # older soaks kept none
        if part.get("max_wheel_spin_rad_s", 0.0) >= out["max_wheel_spin_rad_s"]:  # older soaks: none
            out["max_wheel_spin_rad_s"] = part.get("max_wheel_spin_rad_s", 0.0)
            out["worst_wheel_spin_config"] = part.get("worst_wheel_spin_config")
    out["endings"] = dict(sorted(out["endings"].items()))
    out["steps_per_s"] = out["steps"] / out["wall_s"] if out["wall_s"] else 0.0
    out["complete"] = all(p["complete"] for p in parts)
    out["command"] = "; ".join(p["command"] for p in parts)
    return out


BEGIN, END = "<!-- soak:begin -->", "<!-- soak:end -->"


def markdown(data: dict) -> str:
    """The soak result as the table of ``docs/reliability.md``."""
    endings = ", ".join(f"{name} {count}" for name, count in data["endings"].items())
    shapes = ", ".join(f"{name} {count}" for name, count in data["shapes_seen"].items())
    n = data["robots_seen"]
    rows = [
        ("command", f"`{data['command']}`" if "; " not in data["command"]
         else "<br>".join(f"`{c}`" for c in data["command"].split("; "))),
        ("complete", "yes" if data["complete"] else "**no** (a checkpoint of a soak stopped early)"),
        ("env steps", f"{data['steps']:,}"),
        ("episodes", f"{data['episodes']:,} ({data['refused_configs']} configs refused)"),
        ("endings", endings),
        ("crashes", str(data["crashes"])),
        ("steps with NaN", str(data["nan_steps"])),
        ("`unstable` endings", str(data["endings"].get("unstable", 0))),
        ("worst grasp stretch",
         f"{data['max_grasp_stretch_mm']:.3f} mm" + _where(data["worst_stretch_config"])),
        ("worst arm past `robot.arm_limit_deg`",
         f"{data['max_arm_past_stop_deg']:.3f} deg" + _where(data.get("worst_past_stop_config"))),
        ("fastest drive-wheel spin",
         f"{data.get('max_wheel_spin_rad_s', 0.0):.1f} rad/s" + _where(data.get("worst_wheel_spin_config"))),
        ("abnormal episodes (first 20, for `replay_episode`)", _abnormal(data.get("abnormal_episodes", []))),
        ("N seen", f"{len(n)} values, {min(n)}-{max(n)}" if n else "-"),
        ("payload shapes (episodes)", shapes),
        ("throughput", f"{data['steps_per_s']:.0f} env steps/s per process ({data['wall_s'] / 3600:.2f} "
                       "process-hours)" + (f", {data['steps'] / data['cpu_s']:.0f} per CPU-second"
                                           if data.get("cpu_s") else "")),
    ]
    lines = ["| quantity | value |", "|---|---|"] + [f"| {k} | {v} |" for k, v in rows]
    return "\n".join(lines)


def _abnormal(kept: list[dict]) -> str:
    if not kept:
        return "none"
    lines = []
    for e in kept:
        c = e["config"]
        seen = (f"`{e['message']}`" if e["message"] else f"max abs qvel {e['max_abs_qvel']:.1f}, "
                f"BADQACC {e['bad_qacc_warnings']}, NaN steps {e['nan_steps']}")
        lines.append(f"{e['ending']} at step {e['step']}: `{e['pattern']}`, N = {c['n_robots']}, "
                     f"{c['payload_shape']}, {c['payload_mass']:.2f} kg, "
                     f"C_rr {c['robot']['wheel_rolling_resistance']:.2f}; {seen}")
    return "<br>".join(lines)


def _where(config: dict | None) -> str:
    if not config:
        return ""
    rolling = config.get("robot", {}).get("wheel_rolling_resistance", 0.0)
    return (f" (pattern `{config['pattern']}`, N = {config['n_robots']}, {config['payload_shape']}, "
            f"{config['payload_mass']:.2f} kg, C_rr {rolling:.2f})")


def update_doc(json_path: str, doc_path: str) -> None:
    """Rewrite the block between ``BEGIN`` and ``END`` in ``doc_path`` from the soak JSON."""
    import json
    from pathlib import Path

    doc = Path(doc_path).read_text()
    head, _, rest = doc.partition(BEGIN)
    _, _, tail = rest.partition(END)
    table = markdown(json.loads(Path(json_path).read_text()))
    Path(doc_path).write_text(f"{head}{BEGIN}\n{table}\n{END}{tail}")


if __name__ == "__main__":  # python -m transport_env.benchmark.soak SOAK.json docs/reliability.md
    import sys

    update_doc(sys.argv[1], sys.argv[2])
