"""Reliability: stability under random actions, bounded constraint violation, a short
soak, determinism (same instance, two processes, events and rolling resistance on) and
safe loading of model and scenario files."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from gymnasium.utils.env_checker import data_equivalence

import transport_env
import transport_env.cli
from transport_env import ConfigError, TransportConfig
from transport_env.benchmark.soak import run_soak
from transport_env.geometry import plate_inertia
from transport_env.task import UNSTABLE, UNSTABLE_SPEED, termination_name

ROOT = Path(__file__).resolve().parents[1]
MODEL = ROOT / "agents" / "models" / "ppo.zip"

# Measured limits (docs/reliability.md has the current 10^6-step soak). A test fails
# if a change makes the grasp softer or the arm stops weaker than this.
MAX_STRETCH_MM = 0.5
"""Grasp stretch (arm tip to grasp point) under any full-torque pattern, mm: the 10^6-step
adversarial soak's worst was 0.412 mm on v1 and 0.297 mm on v2 (``arms-to-stop``, N = 2)."""
MAX_STRETCH_RANDOM_MM = 0.1
"""... and under independent random full-torque commands at capacity: 0.048 mm measured."""
MAX_PAST_STOP_DEG = 1.6
"""How far an arm may go past ``robot.arm_limit_deg`` under adversarial full torque
(every robot commanded alike, square waves), deg: the soak's worst was 1.457 deg."""
MAX_WHEEL_SPIN_RAD_S = 55.0
"""The fastest a drive wheel may spin under any full-torque pattern, rad/s: the v2 10^6-step
soak's fastest was 51.2 (a robot pirouetting about its grasp); v1's wheels, reversed by the
rolling-resistance moment, chattered to 113.9."""
MAX_PAST_STOP_RANDOM_DEG = 0.0
"""... and under independent random full-torque commands: never past the limit (the
compiled range sits ``scene.ARM_STOP_COMPLIANCE`` = 0.57 deg inside it; at most -0.20 deg
measured)."""


def payload(shape: str, n: int, mass_per_robot: float = 0.3) -> dict:
    """A payload of ``shape`` with room for ``n`` robots (as the robustness suite sizes it)."""
    scale = max(0.35, 0.055 * n + 0.1) * 1.2
    if shape == "disk":
        size = scale
    elif shape == "rectangle":
        size = (2.4 * scale, 1.6 * scale)
    else:
        angles = np.linspace(0, 2 * math.pi, 7, endpoint=False)
        size = [(1.2 * scale * math.cos(t), scale * math.sin(t)) for t in angles]
    mass = mass_per_robot * n
    return {"n_robots": n, "payload_shape": shape, "payload_size": size, "payload_mass": mass,
            "payload_inertia": plate_inertia(shape, size, mass)}


def run(env, actions, seed: int, stats: dict | None = None) -> list:
    """One episode: every step's (obs, rewards, terminations, truncations, infos)."""
    steps = [env.reset(seed=seed)]
    k = 0
    while env.agents:
        out = env.step(dict(zip(env.possible_agents, actions(k), strict=True)))
        steps.append(out)
        k += 1
        if stats is not None:
            phys = env.physics
            stats["stretch"] = max(stats["stretch"], 1e3 * float(phys.grasp_residuals().max()))
            past = float(np.abs(env.data.qpos[phys.arm_qpos]).max()) - env.config.robot.arm_limit
            stats["past"] = max(stats["past"], math.degrees(past))
    return steps


def full_torque(n: int, seed: int):
    rng = np.random.default_rng(seed)
    return lambda k: rng.choice([-1.0, 1.0], size=(n, 3))


# ----------------------------------------------------------------------- stability
@pytest.mark.parametrize("n", [2, 8, 32])
@pytest.mark.parametrize("shape", ["disk", "rectangle", "polygon"])
def test_random_in_limit_actions_never_end_unstable(n, shape):
    """Uniform random actions in [-1, 1] and random full torque, two episodes each: no
    NaN, no ``unstable`` ending (a defect, not a pass)."""
    for seed in range(2):
        env = transport_env.parallel_env(**payload(shape, n), duration_s=2.0 if n < 32 else 1.0)
        rng = np.random.default_rng(seed)

        def uniform(k, rng=rng):
            return rng.uniform(-1.0, 1.0, size=(n, 3))

        for actions in (uniform, full_torque(n, seed)):
            steps = run(env, actions, seed)
            for obs, rew, *_ in steps[1:]:
                assert all(np.isfinite(o).all() for o in obs.values())
                assert all(math.isfinite(r) for r in rew.values())
            reason = termination_name(steps[-1][4]["robot_0"]["termination_code"])
            assert reason != UNSTABLE, (n, shape, seed)
            assert np.isfinite(env.state()).all()


@pytest.mark.parametrize("n", [2, 4, 8])
def test_grasp_stretch_and_arm_stop_bounded_at_capacity_under_full_torque(n):
    """At the robots' capacity, under random full-torque manoeuvres for 5 s."""
    config = TransportConfig(**payload("disk", n, mass_per_robot=0.4), duration_s=5.0)
    stats = {"stretch": 0.0, "past": -math.inf}
    steps = run(transport_env.TransportEnv(config), full_torque(n, n), seed=n, stats=stats)
    assert termination_name(steps[-1][4]["robot_0"]["termination_code"]) is None
    assert stats["stretch"] < MAX_STRETCH_RANDOM_MM, stats
    assert stats["past"] <= MAX_PAST_STOP_RANDOM_DEG, stats


def test_short_adversarial_soak_is_clean():
    """A few thousand steps of ``transport soak --adversarial``: random configs over
    N = 2..32, every shape, noise, motor failures, mass changes."""
    result = run_soak(3000, seed=1, adversarial=True, progress=False)
    assert result.steps == 3000 and result.episodes >= 3
    assert result.crashes == 0, result.crash_messages
    assert result.nan_steps == 0
    assert UNSTABLE not in result.endings, result.endings
    assert result.max_grasp_stretch_mm < MAX_STRETCH_MM
    assert result.max_arm_past_stop_deg <= MAX_PAST_STOP_DEG
    assert result.max_wheel_spin_rad_s < MAX_WHEEL_SPIN_RAD_S


def test_soak_cli_writes_its_json(tmp_path):
    out = tmp_path / "soak.json"
    code = transport_env.cli.main(["soak", "--steps", "200", "--seed", "3", "--no-progress",
                                   "--json", str(out)])
    data = json.loads(out.read_text())
    assert code == 0 and data["steps"] == 200 and data["crashes"] == 0
    assert data["command"] == f"transport soak --steps 200 --seed 3 --json {out}"
    assert sum(data["endings"].values()) == data["episodes"]


@pytest.mark.parametrize("steps", ["-5", "0"])
def test_soak_refuses_a_step_count_below_one(capsys, steps):
    """``transport soak --steps -5`` ran nothing and exited 0 with an empty report; it is
    refused, naming the option and its range, before any work (and ``run_soak`` too)."""
    with pytest.raises(SystemExit) as exc:
        transport_env.cli.main(["soak", "--steps", steps, "--no-progress", "--json", "-"])
    err = capsys.readouterr()
    assert exc.value.code == 2
    assert "--steps" in err.err and ">= 1" in err.err, err.err
    assert err.out == ""  # no report
    with pytest.raises(ConfigError, match=r"steps must be an integer >= 1, got -5"):
        run_soak(-5, progress=False)


def test_a_kept_soak_episode_replays_exactly():
    """``replay_episode`` runs an episode of the soak again from its record: the same
    steps, ending and worst grasp stretch and arm overshoot, bit for bit."""
    from transport_env.benchmark.soak import SoakResult, _Episode, replay_episode, soak_config

    config = soak_config(np.random.default_rng(7), n=6)
    first = SoakResult()
    episode = _Episode(transport_env.TransportEnv(config), 11, 12, adversarial=True)
    episode.run(10_000, first)
    again = replay_episode(json.loads(json.dumps(episode.record())))  # as read back from a soak JSON
    assert again.endings == {episode.ending: 1} and again.steps == episode.steps > 50
    assert again.max_grasp_stretch_mm == first.max_grasp_stretch_mm > 0
    assert again.max_arm_past_stop_deg == first.max_arm_past_stop_deg


def _replay_to_the_end(name: str) -> tuple[dict, float, float]:
    """A kept v1 soak episode (tests/data) run to its own end: its ending, the fastest
    wheel spin (rad/s) and the fastest robot yaw rate (rad/s) seen."""
    from transport_env.benchmark.soak import replay_episode

    record = json.loads((ROOT / "tests" / "data" / name).read_text())
    record["step"] = 10**6  # past its length: the episode ends by itself
    peak = {"spin": 0.0, "yaw": 0.0}

    def visit(env, k):
        phys = env.physics
        peak["spin"] = max(peak["spin"], float(np.abs(env.data.qvel[phys.wheel_dof]).max()))
        peak["yaw"] = max(peak["yaw"], float(np.abs(phys.proprioception().yaw_rate).max()))

    result = replay_episode(record, visit)
    return result.endings, peak["spin"], peak["yaw"]


def test_the_unstable_check_takes_a_wheel_spin_as_its_rim_speed():
    phys = transport_env.TransportEnv(TransportConfig(n_robots=2)).physics
    r = phys.config.robot.wheel_radius
    qvel = np.zeros(phys.model.nv)
    qvel[phys.wheel_dof[1, 0]] = -60.0  # rad/s: 1.8 m/s at a 3 cm rim
    assert phys.peak_speed_of(qvel) == pytest.approx(60.0 * r)
    qvel[phys.arm_dof[0]] = 2.5  # rad/s, compared as it is
    assert phys.peak_speed_of(qvel) == 2.5
    # the vector env's form: one radius per copy
    both = np.stack([qvel, 10 * qvel])
    np.testing.assert_allclose(phys.peak_speed_of(both, np.array([r, 2 * r])), [2.5, 1200.0 * r])


def test_rolling_resistance_cannot_reverse_a_wheel_after_a_landing():
    """transport_v1 soak episode (N = 16, ``square``, C_rr 0.18): the robots hop, the
    explicit rolling-resistance moment from the landing loads reversed wheels within a
    step, and they chattered to 113.9 rad/s, ``unstable`` at step 254. With the moment
    capped at the one that stops the wheel (v2) it runs to its end, its wheels at most
    35.1 rad/s (the v1 soak's pirouettes without rolling resistance reached 51.2)."""
    endings, spin, _ = _replay_to_the_end("soak_v1_rolling_chatter.json")
    assert endings == {"truncated": 1}
    assert spin < MAX_WHEEL_SPIN_RAD_S


def test_a_robot_pirouetting_about_its_grasp_is_not_unstable():
    """transport_v1 soak episode (N = 25, ``common``, 7.5 kg, no rolling resistance):
    the arm motors swing the robots round their grasps at up to 10 rad/s, and the floor
    spins their 3 cm wheels past 50 rad/s (1.5 m/s at the rim). v1 called that
    ``unstable`` at step 164; it is motion, and v2 compares a wheel's rim speed with
    ``UNSTABLE_SPEED``."""
    endings, spin, yaw = _replay_to_the_end("soak_v1_pirouette.json")
    assert endings == {"truncated": 1}
    assert spin > UNSTABLE_SPEED and yaw > 8.0  # the v1 criterion would fire; the robots do spin


# ----------------------------------------------------------------------- determinism
def eventful_config() -> TransportConfig:
    """Noise, a motor failure, a mass change and rolling resistance all on."""
    return TransportConfig(n_robots=4, payload_mass=0.8, payload_inertia=0.1, obs_noise=1.0,
                           duration_s=1.5, motor_failures=({"robot": 1, "time_s": 0.5},),
                           mass_change={"time_s": 0.7, "factor": 1.5},
                           robot={"wheel_rolling_resistance": 0.1})


def test_same_instance_reset_again_is_bit_identical():
    env = transport_env.TransportEnv(eventful_config())
    first = run(env, full_torque(4, 0), seed=7)
    run(env, full_torque(4, 1), seed=3)  # another episode in between
    again = run(env, full_torque(4, 0), seed=7)
    assert len(first) == len(again) == 151
    assert data_equivalence(first, again, exact=True)


def test_different_seed_differs():
    env = transport_env.TransportEnv(eventful_config())
    assert not data_equivalence(run(env, full_torque(4, 0), seed=7), run(env, full_torque(4, 0), seed=8),
                                exact=True)


EPISODE_SCRIPT = """
import pickle, sys
import numpy as np
sys.path.insert(0, {tests!r})
from test_reliability import eventful_config, full_torque, run
import transport_env
import transport_env.cli
env = transport_env.TransportEnv(eventful_config())
sys.stdout.buffer.write(pickle.dumps(run(env, full_torque(4, 0), seed=7)))
"""


def test_two_processes_give_bit_identical_episodes():
    import pickle

    script = EPISODE_SCRIPT.format(tests=str(ROOT / "tests"))
    episodes = [pickle.loads(subprocess.run([sys.executable, "-c", script], check=True, cwd=ROOT,
                                            capture_output=True).stdout) for _ in range(2)]
    here = run(transport_env.TransportEnv(eventful_config()), full_torque(4, 0), seed=7)
    assert data_equivalence(episodes[0], episodes[1], exact=True)
    assert data_equivalence(episodes[0], here, exact=True)


# ----------------------------------------------------------------------- safe loading
@pytest.fixture(scope="module")
def env2():
    return transport_env.parallel_env(n_robots=2, payload_mass=0.5)


def load(env, path):
    from transport_env.benchmark.registry import load_policy

    return load_policy(f"ppo:{path}")(env)


def test_a_good_model_loads(env2):
    policy = load(env2, MODEL)
    obs, _ = env2.reset(seed=0)
    policy.reset(0)
    assert set(policy.act(obs)) == set(env2.agents)


def test_truncated_model_zip_is_refused_naming_the_file(env2, tmp_path):
    path = tmp_path / "truncated.zip"
    path.write_bytes(MODEL.read_bytes()[: MODEL.stat().st_size // 2])
    refused = rf"{path}: (not a readable model zip|a zip, but not a whole model)"
    with pytest.raises(ConfigError, match=refused):
        load(env2, path)
    path.write_bytes(MODEL.read_bytes()[:100])
    with pytest.raises(ConfigError, match=rf"{path}: not a readable model zip"):
        load(env2, path)


def test_corrupt_model_zip_is_refused_naming_the_file(env2, tmp_path):
    data = bytearray(MODEL.read_bytes())
    with zipfile.ZipFile(MODEL) as archive:
        info = archive.getinfo("policy.pth")
    start = info.header_offset + 30 + len(info.filename) + len(info.extra) + 100
    data[start : start + 64] = bytes(64)  # zeros over compressed bytes of policy.pth
    path = tmp_path / "corrupt.zip"
    path.write_bytes(bytes(data))
    with pytest.raises(ConfigError, match=rf"{path}: (corrupt model zip|not a readable model zip)"):
        load(env2, path)


def test_zip_of_the_wrong_kind_is_refused_naming_the_file(env2, tmp_path):
    path = tmp_path / "results.zip"
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("results.csv", "policy,seed\nzero,0\n")
    with pytest.raises(ConfigError, match=rf"{path}: a zip, but not a whole model saved by stable-"):
        load(env2, path)
    not_zip = tmp_path / "model.zip"
    not_zip.write_text("hello")
    with pytest.raises(ConfigError, match=rf"{not_zip}: not a readable model zip"):
        load(env2, not_zip)


def test_model_for_another_observation_size_is_refused_up_front(env2, tmp_path):
    import gymnasium as gym
    from stable_baselines3 import PPO

    class Other(gym.Env):
        observation_space = gym.spaces.Box(-1, 1, (4,), dtype=np.float32)
        action_space = gym.spaces.Box(-1, 1, (3,), dtype=np.float32)

    path = tmp_path / "other.zip"
    PPO("MlpPolicy", Other(), n_steps=8, batch_size=8, device="cpu").save(path)
    with pytest.raises(ConfigError, match=r"takes observations of shape \(4,\), the env gives"):
        load(env2, path)


def test_scenario_json_syntax_error_names_the_file_and_line(tmp_path):
    from transport_env.benchmark.scenarios import get_scenario

    path = tmp_path / "broken.json"
    path.write_text('{\n  "n_robots": 4,\n  "payload_mass": 0.8\n  "layout": "even"\n}\n')
    with pytest.raises(ConfigError, match=rf"{path}: not valid JSON: Expecting ',' delimiter at line 4"):
        get_scenario(str(path))
    assert transport_env.cli.main(["evaluate", "--policy", "zero", "--scenario", str(path)]) == 2


def test_soak_table_matches_its_json():
    """docs/reliability.md's soak table is the committed soak JSON, as the generator writes it."""
    from transport_env.benchmark.soak import BEGIN, END, markdown

    data = json.loads((ROOT / "docs" / "soak.json").read_text())
    doc = (ROOT / "docs" / "reliability.md").read_text()
    assert doc.split(BEGIN)[1].split(END)[0].strip() == markdown(data)


def test_committed_soak_has_no_crash_or_nan():
    data = json.loads((ROOT / "docs" / "soak.json").read_text())
    assert data["complete"] and data["steps"] == 1_000_000
    assert data["crashes"] == 0 and data["nan_steps"] == 0


def test_committed_soak_has_no_unstable_ending():
    data = json.loads((ROOT / "docs" / "soak.json").read_text())
    assert "unstable" not in data["endings"], data["endings"]
    assert 0 < data["max_wheel_spin_rad_s"] < MAX_WHEEL_SPIN_RAD_S
