"""`transport train --smoke`: checkpoints, TensorBoard, resume; PPOPolicy at another N."""

import json
import re
import shutil
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
# SB3's progress bar is tqdm.rich, which warns that it is experimental on every use.
pytestmark = pytest.mark.filterwarnings("ignore:rich is experimental")

from stable_baselines3 import PPO  # noqa: E402

from agents.config_source import ConfigSource  # noqa: E402
from agents.sb3.policy import PPOPolicy  # noqa: E402
from agents.sb3.train import train  # noqa: E402
from agents.train_config import TrainConfig  # noqa: E402
from transport_env.benchmark.evaluation import run_episode  # noqa: E402
from transport_env.cli import main  # noqa: E402
from transport_env.env import TransportEnv  # noqa: E402
from transport_env.errors import ConfigError  # noqa: E402


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("smoke")
    start = time.perf_counter()
    code = main(["train", "--smoke", "--out", str(out)])
    return out, code, time.perf_counter() - start


def test_smoke_run_writes_checkpoint_tensorboard_and_evaluations(smoke_run):
    out, code, wall_s = smoke_run
    assert code == 0
    assert wall_s < 60
    assert (out / "checkpoints" / "ppo_192_steps.zip").is_file()
    assert (out / "model.zip").is_file()
    events = list((out / "tb").glob("ppo_1/events.out.tfevents.*"))
    assert len(events) == 1 and events[0].stat().st_size > 0
    rows = [json.loads(line) for line in (out / "evaluations.jsonl").read_text().splitlines()]
    assert {r["policy"] for r in rows} >= {"ppo"}
    assert [r["timesteps"] for r in rows if r["policy"] == "ppo"] == [0, 192, 384]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["num_timesteps"] == 384
    t = summary["throughput"]
    assert t["agent_steps_per_s"] > 0 and t["learn_s"] > 0 and t["env_s"] > 0
    assert t["agent_steps"] == t["slot_steps"] == 384  # the vector env pads no slot


def test_tensorboard_has_reward_terms_and_evaluation(smoke_run):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    out, _, _ = smoke_run
    acc = EventAccumulator(str(next((out / "tb" / "ppo_1").glob("events.out.tfevents.*"))))
    acc.Reload()
    tags = set(acc.Tags()["scalars"])
    assert {"rollout/ep_rew_mean", "episode_terms/speed", "episode_terms/direction", "eval/success_rate",
            "eval/speed_error_rel", "time/agent_steps_per_s"} <= tags


def test_resume_continues_from_the_checkpoint(smoke_run):
    out, _, _ = smoke_run
    start = time.perf_counter()
    code = main(["train", "--smoke", "--out", str(out), "--resume",
                 str(out / "checkpoints" / "ppo_192_steps.zip")])
    assert code == 0
    assert time.perf_counter() - start < 60
    assert json.loads((out / "summary.json").read_text())["num_timesteps"] == 384
    assert (out / "train_config_resume_192.json").is_file()
    # The resumed run writes into the same TensorBoard run, from timestep 192 on.
    assert len(list((out / "tb").glob("ppo_1/events.out.tfevents.*"))) == 2
    assert not (out / "tb" / "ppo_2").exists()


def test_resume_takes_its_step_sizes_from_the_config(smoke_run, capsys):
    out, _, _ = smoke_run
    # n_steps differs from the checkpoint's 32 too: the rollout shape is the checkpoint's.
    cfg = TrainConfig(out_dir=str(out), progress_bar=False).smoke().replace(
        learning_rate=1e-5, target_kl=0.05, n_epochs=3, clip_range=0.1, n_steps=64)
    result = train(cfg, resume=out / "checkpoints" / "ppo_192_steps.zip")
    printed = capsys.readouterr().out
    assert "learning_rate 0.0003 (checkpoint) -> 1e-05 (config)" in printed
    assert "n_steps=64 in the config is ignored" in printed
    model = PPO.load(result.model_path, device="cpu")
    assert (model.learning_rate, model.target_kl, model.n_epochs) == (1e-5, 0.05, 3)
    assert model.policy.optimizer.param_groups[0]["lr"] == pytest.approx(1e-5)  # what Adam used
    assert model.clip_range(1.0) == pytest.approx(0.1)
    assert model.n_steps == 32 and model.num_timesteps == 384
    recorded = json.loads((out / "train_config_resume_192.json").read_text())
    assert recorded["n_steps"] == 32 and recorded["learning_rate"] == 1e-5


def test_training_curves_png(smoke_run, tmp_path):
    from agents.curves import main as curves_main
    from agents.curves import read_evaluation_launches, read_scalar_launches, stitch

    out, _, _ = smoke_run
    # A second launch from the 192-step checkpoint (the resume tests may have added more).
    assert main(["train", "--smoke", "--out", str(out), "--resume",
                 str(out / "checkpoints" / "ppo_192_steps.zip")]) == 0
    launches = read_evaluation_launches(out)
    assert len(launches) >= 2 and [t for t, _ in launches[0]["ppo"]] == [0, 192, 384]
    steps = [t for t, _ in stitch(launches)["ppo"]]
    assert steps[:2] == [0, 192] and steps == sorted(steps)  # the first launch is cut at 192
    scalar_steps = stitch(read_scalar_launches(out))["rollout/ep_rew_mean"][0]
    assert np.all(np.diff(scalar_steps) > 0)
    assert curves_main([str(out), str(tmp_path / "curves.png")]) == 0
    assert (tmp_path / "curves.png").stat().st_size > 20_000
    # A folder that is not a run is refused, not drawn as four empty axes.
    (tmp_path / "empty").mkdir()
    for bad in (tmp_path / "missing", tmp_path / "empty"):
        assert curves_main([str(bad), str(tmp_path / "bad.png")]) == 2
    assert not (tmp_path / "bad.png").exists()


def test_a_resume_already_at_total_timesteps_is_refused_and_records_nothing(smoke_run, tmp_path):
    checkpoint = tmp_path / "ppo_192_steps.zip"  # outside the run's folder, which stays empty
    shutil.copy(smoke_run[0] / "checkpoints" / checkpoint.name, checkpoint)
    out = tmp_path / "run"
    cfg = TrainConfig(out_dir=str(out), progress_bar=False).smoke().replace(total_timesteps=192)
    with pytest.raises(ConfigError, match="already at or past total_timesteps=192"):
        train(cfg, resume=checkpoint)
    assert list(out.iterdir()) == []


def test_the_progress_bar_ends_at_the_timesteps_trained_never_past_its_total(tmp_path, capsys):
    """PPO trains whole rollouts (the smoke's: 32 steps of 6 slots, 192), so a run asked
    for 300 timesteps trains 384; SB3's own bar ended at 384 of a total of 300. The bar's
    total is the count the run trains, and its count ends there."""
    cfg = TrainConfig(out_dir=str(tmp_path), reference_policy=None).smoke().replace(total_timesteps=300)
    result = train(cfg)
    printed = capsys.readouterr()  # SB3's own (rich) bar wrote to stdout, tqdm writes to stderr
    counts = [(int(n), int(total)) for n, total in re.findall(r"\b(\d+)/(\d+)\s", printed.out + printed.err)]
    assert result.num_timesteps == 384
    assert counts and counts[-1] == (384, 384), counts
    assert all(n <= total for n, total in counts), counts


def test_the_bar_of_batches_that_pass_the_total_ends_at_the_count_trained():
    """The RLlib engine's bar (``advance``, with the agent-step counts of an iteration
    each): a last batch past the total raises the total to the count trained, so the
    bar never counts past its total (the smoke printed 434 of 384)."""
    import io

    from tqdm import tqdm

    from agents.progress import advance

    with tqdm(total=384, initial=0, file=io.StringIO()) as bar:  # a disabled bar counts nothing
        seen = []
        for trained in (146, 290, 434):  # the smoke's lifetime agent-step counts
            advance(bar, trained)
            seen.append((bar.n, bar.total))
    assert seen == [(146, 384), (290, 384), (434, 434)]
    with tqdm(total=1000, initial=600, file=io.StringIO()) as bar:  # a resume at 600: counts from it
        advance(bar, 750)
        assert (bar.n, bar.total) == (750, 1000)


def test_a_fresh_run_refuses_to_overwrite(smoke_run):
    out, _, _ = smoke_run
    with pytest.raises(ConfigError, match="already holds a run"):
        train(TrainConfig(out_dir=str(out)).smoke())


def test_same_seed_trains_the_same_weights(tmp_path):
    def weights(name: str) -> list[np.ndarray]:
        cfg = TrainConfig(out_dir=str(tmp_path / name), progress_bar=False,
                          reference_policy=None).smoke()
        model = PPO.load(train(cfg).model_path, device="cpu")
        return [p.detach().numpy().copy() for p in model.policy.parameters()]

    a, b = weights("a"), weights("b")
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))


def test_ppo_policy_runs_at_another_n(smoke_run, small_disk):
    out, _, _ = smoke_run
    env = TransportEnv(**small_disk(6, duration_s=0.2))  # trained at N = 2-3
    policy = PPOPolicy.for_env(env, str(out / "model.zip"))
    obs, _ = env.reset(seed=0)
    policy.reset(0)
    actions = policy.act(obs)
    assert list(actions) == env.possible_agents
    for a in actions.values():
        assert a.shape == (3,) and a.dtype == np.float32 and np.all(np.abs(a) <= 1.0)
    again = policy.act(obs)
    assert all(np.array_equal(actions[k], again[k]) for k in actions)  # deterministic
    result = run_episode(lambda e: PPOPolicy.for_env(e, str(out / "model.zip")), env.config, seed=0)
    assert result.metrics.seed == 0


def test_train_config_validates_and_round_trips(tmp_path):
    with pytest.raises(ConfigError, match="n_range"):
        TrainConfig(n_range=(1, 4))
    for n_range in ((2.7, 3.9), (2,), "28", 28):  # truncated, unpacked or iterated before
        with pytest.raises(ConfigError, match=r"n_range .* must be two integers"):
            ConfigSource(n_range=n_range)
    for duration in (0.0, -1.0):  # 0 became the random scenario's 40 s
        with pytest.raises(ConfigError, match="duration_s"):
            ConfigSource(duration_s=duration)
    with pytest.raises(ConfigError, match="unknown TrainConfig key"):
        TrainConfig.from_dict({"n_step": 64})
    for fields, match in (({"target_speed_range": (0.2,)}, r"target_speed_range must be \(low, high\)"),
                          ({"target_speed_range": 0.2}, r"target_speed_range must be \(low, high\)"),
                          ({"memory": True, "memory_time_constant_s": 0.0},
                           r"memory_time_constant_s must be finite and > 0, or null"),
                          ({"memory_time_constant_s": None}, "needs memory: true"),
                          ({"scenario": "waypoints", "n_range": (8, 8), "target_speed_range": (0.1, 0.3)},
                           "schedule of legs")):
        with pytest.raises(ConfigError, match=match):
            TrainConfig(**fields)
    cfg = TrainConfig(n_range=(3, 6), net_arch=(32, 32), batch_size=1024, memory=True,
                      memory_time_constant_s=None, target_speed_range=[0.1, 0.3])
    assert cfg.target_speed_range == (0.1, 0.3) and cfg.memory_spec.time_constant_s is None
    path = tmp_path / "train.json"
    path.write_text(json.dumps(cfg.to_dict()))
    assert TrainConfig.from_json(path) == cfg


MODELS = Path(__file__).resolve().parents[1] / "agents" / "models"


def test_the_package_ships_two_models_and_ppo_alone_loads_one():
    """The spec ``ppo`` with no path is the shipped model, and it runs out of the box at an
    N it was never trained on (it builds its memory inputs itself); ``residual`` is the
    other."""
    from agents.sb3.policy import DEFAULT_MODEL
    from agents.sb3.residual_policy import DEFAULT_RESIDUAL_MODEL
    from transport_env.benchmark.registry import load_policy
    from transport_env.config import TransportConfig

    assert sorted(p.name for p in MODELS.glob("*.zip")) == ["ppo.zip", "residual.zip"]
    assert DEFAULT_MODEL == MODELS / "ppo.zip" and DEFAULT_RESIDUAL_MODEL == MODELS / "residual.zip"
    config = TransportConfig(n_robots=20, payload_mass=4.0, layout="random", duration_s=1.0)
    result = run_episode(load_policy("ppo"), config, seed=0)
    assert result.trajectory.termination_reason is None  # no tip-over, drop or blow-up
    actions = result.trajectory.actions
    assert actions.shape[1:] == (20, 3) and np.all(np.abs(actions) <= 1.0)
    assert np.abs(actions).max() > 0.1  # it drives
    same = run_episode(load_policy(f"ppo:{MODELS / 'ppo.zip'}"), config, seed=0)
    np.testing.assert_array_equal(same.trajectory.actions, actions)  # ppo:PATH is the same file


def test_a_model_pickled_under_the_pre_engine_module_path_loads(tmp_path):
    """Zips saved before agents/ was laid out by engine pickle their classes as
    ``agents.networks``; they load, to the same network, through the alias that
    ``agents.sb3.networks`` leaves for them."""
    import base64
    import pickle
    import zipfile

    from agents.sb3.networks import TeamCriticPolicy
    from agents.sb3.policy import DEFAULT_MODEL, load_model

    old = tmp_path / "old_path.zip"
    with zipfile.ZipFile(DEFAULT_MODEL) as src, zipfile.ZipFile(old, "w") as dst:
        for info in src.infolist():
            member = src.read(info.filename)
            if info.filename == "data":
                data = json.loads(member)
                for key in ("policy_class", "policy_kwargs"):
                    value = pickle.loads(base64.b64decode(data[key][":serialized:"]))
                    # Protocol 2 names a class as text (module, newline, name).
                    raw = pickle.dumps(value, protocol=2).replace(b"agents.sb3.networks\n",
                                                                 b"agents.networks\n")
                    assert b"agents.networks\n" in raw
                    data[key][":serialized:"] = base64.b64encode(raw).decode()
                member = json.dumps(data).encode()
            dst.writestr(info, member)
    model, shipped = load_model(old), load_model(DEFAULT_MODEL)
    assert type(model.policy) is TeamCriticPolicy
    extractor = "features_extractor_class"
    assert model.policy_kwargs[extractor] is shipped.policy_kwargs[extractor]
    ours, theirs = model.policy.state_dict(), shipped.policy.state_dict()
    assert ours.keys() == theirs.keys()
    for name in ours:
        assert np.array_equal(ours[name].numpy(), theirs[name].numpy()), name


def test_every_shipped_recipe_is_a_valid_train_config():
    """A recipe that no longer parses (a renamed field, a value out of range) is found
    here, not an hour into someone's re-run; and each writes under the git-ignored runs/."""
    recipes = sorted((Path(__file__).resolve().parents[1] / "agents" / "recipes").rglob("*.json"))
    assert len(recipes) == 3  # the shipped ppo model's two stages and the residual model's one
    scripts = sorted((Path(__file__).resolve().parents[1] / "scripts").rglob("*.json"))
    assert scripts  # the RLlib scaling runs of docs/scaling.md
    for path in recipes + scripts:
        cfg = TrainConfig.from_json(path)
        assert Path(cfg.out_dir).parts[0] == "runs", path


def test_smoke_without_out_can_run_twice(tmp_path, monkeypatch, capsys):
    """Each --smoke without --out gets its own fresh folder, so the check of an install
    can be repeated (the default runs/ppo would refuse the second run's checkpoints)."""
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    assert main(["train", "--smoke"]) == 0
    assert main(["train", "--smoke"]) == 0
    runs = sorted(p for p in tmp_path.iterdir() if p.name.startswith("transport-smoke-"))
    assert len(runs) == 2 and all((p / "model.zip").is_file() for p in runs)
    assert capsys.readouterr().out.count(f"wrote {tmp_path}") == 2




def test_shipped_ppo_tracks_as_well_as_adaptive_on_a_validation_seed():
    """Seed 1002 of random-full (N = 9), one of the validation seeds the shipped seed was
    chosen on (disjoint from the report's 0-29). It guards the shipped file: both converge,
    and the PPO's speed error is within twice the adaptive controller's (measured: 1.05x)."""
    from transport_env.benchmark.registry import load_policy
    from transport_env.benchmark.scenarios import get_scenario

    config = get_scenario("random-full").config(1002)
    metrics = {spec: run_episode(load_policy(spec), config, seed=1002, record=False).metrics
               for spec in ("adaptive", "ppo")}
    assert all(m.converged for m in metrics.values()), {s: m.failure for s, m in metrics.items()}
    assert metrics["ppo"].speed_error_rel <= 2.0 * metrics["adaptive"].speed_error_rel


@pytest.mark.parametrize("field, value, message", [
    ("net_arch", (0,), "net_arch width"), ("log_std_init", 100.0, "log_std_init"),
    ("learning_rate", 1e300, "learning_rate"), ("target_kl", -1.0, "target_kl"),
    ("ent_coef", -1.0, "ent_coef"), ("seed", 2**32, "seed"), ("eval_seed", -1, "eval_seed"),
])
def test_values_that_would_break_training_are_refused_by_name(field, value, message):
    with pytest.raises(ConfigError, match=message):
        TrainConfig(**{field: value})


def test_the_removed_process_adapter_is_refused_by_name(capsys):
    """``--vec-env``/``--workers`` are gone from ``transport train`` (argparse names the
    flag), and a config saved before them says why its keys are refused."""
    for flag, value in (("--vec-env", "process"), ("--workers", "2")):
        with pytest.raises(SystemExit) as exc:
            main(["train", "--smoke", flag, value])
        assert exc.value.code == 2
        assert f"unrecognized arguments: {flag} {value}" in capsys.readouterr().err
    saved = {**TrainConfig().to_dict(), "vec_env": "batched", "workers": 2}
    with pytest.raises(ConfigError, match=r"\['vec_env', 'workers'\] were removed with the process "
                                          r"adapter .*; delete them"):
        TrainConfig.from_dict(saved)


def test_init_from_a_file_that_is_no_model_is_refused(tmp_path):
    path = tmp_path / "not_a_model.zip"
    path.write_text("hello")
    config = tmp_path / "config.json"
    config.write_text(json.dumps({"init_from": str(path)}))
    assert main(["train", "--smoke", "--config", str(config), "--out", str(tmp_path / "run")]) == 2
