"""Agent-side memory (``agents.memory``): the integrals, the vec env with memory, the warm
start of a memoryless model, and the same features in training and in ``PPOPolicy``."""

import json
import math

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
pytestmark = pytest.mark.filterwarnings("ignore:rich is experimental")

from agents.config_source import ConfigSource  # noqa: E402
from agents.memory import MEMORY_FIELDS, MemorySpec, VelocityErrorMemory  # noqa: E402
from agents.sb3.policy import PPOPolicy, load_model  # noqa: E402
from agents.sb3.train import make_model, make_vec_env, train, warm_start  # noqa: E402
from agents.sb3.vec_env import BatchedVecEnv  # noqa: E402
from agents.train_config import TrainConfig  # noqa: E402
from transport_env.env import TransportEnv  # noqa: E402
from transport_env.errors import ConfigError  # noqa: E402
from transport_env.observation import OBS_FIELDS, OBS_INDEX  # noqa: E402

SPEC = MemorySpec()
WIDTH = len(OBS_FIELDS) + len(MEMORY_FIELDS)


def _obs(heading: float, speed: float, target: float = 0.2) -> np.ndarray:
    o = np.zeros(len(OBS_FIELDS), dtype=np.float32)
    o[OBS_INDEX["cos_heading"]], o[OBS_INDEX["sin_heading"]] = math.cos(heading), math.sin(heading)
    o[OBS_INDEX["forward_speed"]], o[OBS_INDEX["target_speed"]] = speed, target
    return o


def test_errors_are_the_payload_velocity_error_for_pushers_and_pullers():
    memory = VelocityErrorMemory(SPEC, 3)
    obs = np.stack([_obs(0.0, 0.21), _obs(math.pi, -0.21), _obs(math.radians(2.0), 0.2)])
    e = memory.errors(obs)
    np.testing.assert_allclose(e[0], [0.05, 0.0], atol=1e-6)  # 5% fast
    np.testing.assert_allclose(e[1], [0.05, 0.0], atol=1e-6)  # a puller, backing at 0.21
    np.testing.assert_allclose(e[2], [math.cos(math.radians(2.0)) - 1.0, math.sin(math.radians(2.0))],
                               atol=1e-6)


HOLD = MemorySpec(outside_band="hold")


def test_integrals_leak_skip_large_errors_and_clip():
    memory = VelocityErrorMemory(HOLD, 2)
    biased, starting = _obs(0.0, 0.202), _obs(0.0, 0.0)  # 1% fast; at rest (100% slow)
    steps = 1000  # 10 s
    for _ in range(steps):
        out = memory.augment(np.stack([biased, starting]))
    assert out.shape == (2, WIDTH) and out.dtype == np.float32
    decay = math.exp(-SPEC.control_dt / SPEC.time_constant_s)
    expected = 0.01 * SPEC.control_dt * (1 - decay**steps) / (1 - decay)  # a leaky sum
    assert out[0, len(OBS_FIELDS)] == pytest.approx(expected, rel=1e-4)
    assert expected < 0.01 * steps * SPEC.control_dt  # it leaks
    np.testing.assert_array_equal(out[1, len(OBS_FIELDS):], 0.0)  # outside the band: skipped
    np.testing.assert_array_equal(out[:, : len(OBS_FIELDS)], np.stack([biased, starting]))
    tight = VelocityErrorMemory(MemorySpec(limit=0.05), 1)
    for _ in range(steps):
        out = tight.augment(biased[None])
    assert out[0, len(OBS_FIELDS)] == pytest.approx(0.05)
    memory.reset()
    np.testing.assert_array_equal(memory.state, 0.0)


def test_outside_the_band_clip_keeps_integrating_where_hold_latches():
    # A standing error of 10.7% (where ppo seed 1 of v2 settled, docs/training.md): the
    # "hold" memory keeps the integral it had, the "clip" memory pulls at band * dt a step.
    settled = _obs(0.0, 0.2 * (1 - 0.107))
    for spec, per_step in ((HOLD, 0.0), (SPEC, -SPEC.band * SPEC.control_dt)):
        memory = VelocityErrorMemory(spec.__class__(**{**spec.to_dict(), "time_constant_s": None}), 1)
        memory.state[:] = 0.3  # what it held when the error left the band
        out = memory.augment(settled[None])
        assert out[0, len(OBS_FIELDS)] == pytest.approx(0.3 + per_step)
        assert out[0, len(OBS_FIELDS) + 1] == pytest.approx(0.3)  # no lateral error
    clip = VelocityErrorMemory(MemorySpec(time_constant_s=None, limit=0.5), 1)
    for _ in range(2000):  # 20 s of a payload at rest: clipped samples, then the limit
        out = clip.augment(_obs(0.0, 0.0)[None])
    assert out[0, len(OBS_FIELDS)] == pytest.approx(-0.5)


def test_a_spec_saved_before_outside_band_loads_as_hold():
    old = {k: v for k, v in MemorySpec().to_dict().items() if k != "outside_band"}
    assert MemorySpec.from_dict(old).outside_band == "hold"
    assert MemorySpec.from_dict(MemorySpec().to_dict()).outside_band == "clip"
    with pytest.raises(ConfigError, match=r"memory.outside_band must be one of \('clip', 'hold'\)"):
        MemorySpec(outside_band="leak")
    with pytest.raises(ConfigError, match="memory_outside_band must be one of"):
        TrainConfig(memory=True, memory_outside_band="skip")


def test_a_pure_integral_sums_every_sample_in_the_band():
    pure = VelocityErrorMemory(MemorySpec(time_constant_s=None), 1)
    biased = _obs(0.0, 0.202)  # 1% fast
    for _ in range(1000):  # 10 s
        out = pure.augment(biased[None])
    assert out[0, len(OBS_FIELDS)] == pytest.approx(0.01 * 10.0, rel=1e-4)  # no leak
    as_json = json.loads(json.dumps(MemorySpec(time_constant_s=None).to_dict()))
    assert as_json["time_constant_s"] is None and MemorySpec.from_dict(as_json).time_constant_s is None


def test_memory_spec_is_validated():
    for bad in (0.0, -1.0, float("inf"), True):
        with pytest.raises(ConfigError, match=r"memory.time_constant_s must be finite and > 0, or null"):
            MemorySpec(time_constant_s=bad)
    with pytest.raises(ConfigError, match="unknown memory key"):
        MemorySpec.from_dict({"tau": 1.0})
    with pytest.raises(ConfigError, match="memory.control_dt=0.01 must equal the env's control_dt=0.005"):
        SPEC.check_control_dt(0.005)


def test_vec_env_with_memory_resets_and_ends_like_without(small_disk, tmp_path):
    import json

    path = tmp_path / "n3.json"
    path.write_text(json.dumps(small_disk(3, layout="even")))
    source = ConfigSource(str(path), n_range=(2, 4), duration_s=0.3)
    plain = BatchedVecEnv(source, n_copies=1, seed=0, nthread=1)
    wide = MemorySpec(band=100.0, limit=100.0)  # random actions leave the default band
    with_memory = BatchedVecEnv(source, n_copies=1, seed=0, memory=wide, nthread=1)
    assert with_memory.num_envs == 3  # the scenario's N alone: no padded slot
    assert with_memory.observation_space.shape == (WIDTH,)
    np.testing.assert_array_equal(with_memory.observation_space.high[len(OBS_FIELDS):], wide.limit)
    a, b = plain.reset(), with_memory.reset()
    np.testing.assert_array_equal(b[:, : len(OBS_FIELDS)], a)  # the env's fields are untouched
    def first_step(obs):  # a fresh episode's memory holds its first sample only
        return VelocityErrorMemory(wide, 3).errors(obs[:3]) * wide.control_dt

    np.testing.assert_allclose(b[:3, len(OBS_FIELDS):], first_step(a), rtol=1e-6)
    rng = np.random.default_rng(0)
    for _ in range(30):  # 30 control steps: one episode end at the last
        actions = rng.uniform(-0.3, 0.3, (3, 3)).astype(np.float32)
        a, _, da, ia = plain.step(actions)
        b, _, db, ib = with_memory.step(actions)
        np.testing.assert_array_equal(b[:, : len(OBS_FIELDS)], a)
        np.testing.assert_array_equal(db, da)
    assert da.all()  # the episode ended on the last step
    terminal = ib[0]["terminal_observation"]
    assert terminal.shape == (WIDTH,) and np.abs(terminal[len(OBS_FIELDS):]).min() > 0.0
    np.testing.assert_allclose(b[:3, len(OBS_FIELDS):], first_step(a), rtol=1e-6)  # the next one too
    plain.close()
    with_memory.close()


def test_warm_start_keeps_the_old_policy_and_value_exactly(tmp_path):
    import torch as th

    cfg = TrainConfig().smoke().replace(memory=True)
    venv = make_vec_env(cfg, 0)
    try:
        model = make_model(cfg, venv, tb_dir=tmp_path)
        # A memoryless model with random weights stands for a trained one: the check is
        # that the widened network computes exactly what the narrow one did.
        narrow_cfg = cfg.replace(memory=False)
        narrow_env = make_vec_env(narrow_cfg, 0)
        narrow = str(tmp_path / "memoryless.zip")
        make_model(narrow_cfg, narrow_env, tb_dir=tmp_path).save(narrow)
        narrow_env.close()
        old = load_model(narrow)
        widened = warm_start(model, narrow)
        assert widened == ["mlp_extractor.policy_net.0.weight", "mlp_extractor.value_net.0.weight"]
        rng = np.random.default_rng(0)
        obs = rng.normal(size=(32, len(OBS_FIELDS))).astype(np.float32)
        extra = rng.normal(size=(32, len(MEMORY_FIELDS))).astype(np.float32)
        wide = np.concatenate([obs, extra], axis=1)
        np.testing.assert_array_equal(model.predict(wide, deterministic=True)[0],
                                      old.predict(obs, deterministic=True)[0])
        with th.no_grad():
            np.testing.assert_array_equal(model.policy.predict_values(th.as_tensor(wide)).numpy(),
                                          old.policy.predict_values(th.as_tensor(obs)).numpy())
        smaller = cfg.replace(memory=False, net_arch=(32, 32))
        plain = make_model(smaller, make_vec_env(smaller, 0), tb_dir=tmp_path)
        with pytest.raises(ConfigError, match="init_from"):
            warm_start(plain, narrow)
    finally:
        venv.close()


def test_ppo_policy_builds_the_memory_as_training_does(tmp_path, small_disk):
    """A memory model's PPOPolicy feeds its network what the training vec env would."""
    out = tmp_path / "run"
    cfg = TrainConfig().smoke().replace(memory=True, out_dir=str(out), progress_bar=False,
                                        eval_episodes=1)
    train(cfg)
    policy = PPOPolicy.for_env(TransportEnv(**small_disk(3)), str(out / "model.zip"))
    assert policy.memory_spec == SPEC
    # The observation shape cannot tell a leaky integral from a pure one: a resume with
    # another memory would train on one and record (and evaluate) the other.
    pure = cfg.replace(memory_time_constant_s=None, total_timesteps=2 * cfg.total_timesteps)
    with pytest.raises(ConfigError, match="a resume must keep the memory"):
        train(pure, resume=out / "model.zip")
    # A barely trained policy's errors leave the default band; a wide band makes the
    # integrals move, on both sides alike.
    wide = MemorySpec(band=100.0, limit=100.0)
    policy.memory_spec = wide
    seen = []
    network = policy.model.predict

    def spy(batch, deterministic):
        seen.append(np.array(batch))
        return network(batch, deterministic=deterministic)

    policy.model.predict = spy
    import json

    path = tmp_path / "n3.json"
    path.write_text(json.dumps(small_disk(3, layout="even", duration_s=1.0)))
    venv = BatchedVecEnv(ConfigSource(str(path), n_range=(3, 3), duration_s=1.0), n_copies=1, seed=5,
                         memory=wide, nthread=1)
    obs = venv.reset()
    policy.reset(0)
    agents = [f"robot_{i}" for i in range(3)]  # slot i is robot i of the one copy
    for _ in range(60):
        actions = policy.act(dict(zip(agents, obs[:, : len(OBS_FIELDS)], strict=True)))
        np.testing.assert_allclose(seen[-1], obs, rtol=0, atol=1e-7)
        obs, _, dones, _ = venv.step(np.stack([actions[a] for a in agents]))
        assert not dones.any()
    venv.close()
    assert np.abs(seen[-1][:, len(OBS_FIELDS):]).min() > 0.0
