"""The ``transport`` command line: ``transport info``, ``transport bench``, ..."""

from __future__ import annotations

import argparse
import json
import os
import select
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np

from transport_env.config import TransportConfig
from transport_env.errors import ConfigError


def _int_at_least(low: int) -> Callable[[str], int]:
    """An argparse type: an integer >= ``low`` (argparse names the option in its error)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be an integer >= {low}, got {text!r}") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"must be an integer >= {low}, got {value}")
        return value

    return parse


_positive_int = _int_at_least(1)
_seed = _int_at_least(0)


def _out_dir(text: str) -> str:
    """An argparse type: a folder to write into, refused before any work if it is a file."""
    if Path(text).exists() and not Path(text).is_dir():
        raise argparse.ArgumentTypeError(f"{text} is a file, not a folder")
    return text


def _json_out(text: str) -> str:
    """An argparse type: '-' or a JSON file to write, refused before any work if it is a
    folder or its folder does not exist."""
    if text != "-" and (Path(text).is_dir() or not Path(text).resolve().parent.is_dir()):
        raise argparse.ArgumentTypeError(f"{text} must be a file in an existing folder (or '-')")
    return text


def _json_in(text: str) -> dict:
    """An argparse type: a JSON object read from a file."""
    try:
        data = json.loads(Path(text).read_text())
    except (OSError, ValueError) as exc:
        raise argparse.ArgumentTypeError(f"cannot read JSON from {text}: {exc}") from None
    if not isinstance(data, dict):
        raise argparse.ArgumentTypeError(f"{text} holds no JSON object")
    return data


def _load_config(path: str | None) -> TransportConfig:
    return TransportConfig.from_json(path) if path else TransportConfig()


def _write_json(payload: dict, target: str) -> None:
    text = json.dumps(payload, indent=2)
    if target == "-":
        print(text)
    else:
        Path(target).write_text(text + "\n")


def cmd_info(args: argparse.Namespace) -> int:
    from transport_env.env import TransportEnv
    from transport_env.scene import build_xml

    config = _load_config(args.config)
    if args.xml:
        print(build_xml(config))
        return 0
    env = TransportEnv(config)
    m = env.model
    print(json.dumps(config.to_dict(), indent=2))
    print(
        f"model: nbody={m.nbody} njnt={m.njnt} nq={m.nq} nv={m.nv} nu={m.nu} neq={m.neq} "
        f"ngeom={m.ngeom}; timestep={m.opt.timestep} s, frame_skip={config.frame_skip}, "
        f"episode={config.max_steps} control steps"
    )
    agent = env.possible_agents[0]
    print(f"agents: {len(env.possible_agents)}; observation {env.observation_space(agent)}; "
          f"action {env.action_space(agent)}")
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    import os

    from transport_env.benchmark.bench import BenchResult, run_bench

    try:
        default = "8" if args.backend == "warp" else "2,4,8,16"
        robots = tuple(int(n) for n in (args.robots or default).split(","))
    except ValueError:
        raise ConfigError(f"--robots must be comma-separated integers, got {args.robots!r}") from None
    if args.backend == "warp":
        try:
            import warp
        except ImportError:
            raise ConfigError("--backend warp needs mujoco-warp: pip install 'transport-env[warp]'") from None

        from transport_env.benchmark.bench import bench_warp

        # Warp prints its banner and every kernel load on stdout, which --json - needs clean.
        warp.config.log_level = warp.LOG_WARNING
        print("transport bench: mujoco_warp compiles its kernels on a model's first step (~1.5 min on "
              "a CPU with a cold ~/.cache/warp)", file=sys.stderr)
        # A CPU device steps a few copies at ~20 ms a physics step: the defaults stay small.
        results = [bench_warp(n, num_envs=args.envs or 8, device=args.device, control_steps=args.steps or 20)
                   for n in robots]
    else:
        if args.device is not None:
            raise ConfigError(f"--device is for --backend warp only, got --device {args.device}")
        results = run_bench(robots, control_steps=args.steps or 2000, num_envs=args.envs or 32,
                            nthread=args.threads, vector=not args.serial_only)
    if args.json != "-":
        print(f"{'backend':>8} {'N':>3} {'K':>4} {'thr':>3} {'env steps/s':>12} {'agent steps/s':>14} "
              f"{'mj_step/s':>10} {'ratio':>6}")
        for r in results:
            if isinstance(r, BenchResult):
                print(f"{r.backend:>8} {r.n_robots:>3} {r.num_envs:>4} {r.nthread:>3} "
                      f"{r.env_steps_per_s:>12.0f} {r.agent_steps_per_s:>14.0f} "
                      f"{r.physics_steps_per_s:>10.0f} {r.ratio:>6.2f}")
            else:
                print(f"{r.backend:>8} {r.n_robots:>3} {r.num_envs:>4}: act {r.us_per_step:.0f} us per team "
                      f"and control step, env step {r.env_us_per_step:.0f} us "
                      f"(act {r.us_per_step / r.env_us_per_step:.2f} of it)")
        print("ratio = env simulated s per wall s / raw physics (mj_step or Batch.step) simulated s per "
              "wall s (same run)")
    if args.json:
        _write_json({"results": [r.as_dict() for r in results],
                     "load_average": list(os.getloadavg()), "cpus": os.cpu_count()}, args.json)
    return 0


def _format_metrics(metrics: dict) -> str:
    """Every metric but the seed, one line each, labelled and formatted by its ``MetricInfo``."""
    from transport_env.benchmark.metrics import METRICS

    lines = []
    for key, info in METRICS.items():
        if key == "seed":
            continue
        value = metrics[key]
        text = "-" if value is None else info.fmt.format(value)
        lines.append(f"  {info.title:<44} {text}")
    return "\n".join(lines)


def cmd_scenarios(args: argparse.Namespace) -> int:
    from transport_env.benchmark.scenarios import SCENARIOS

    for name, scenario in SCENARIOS.items():
        print(f"{name:<14} {scenario.description}")
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    from transport_env.benchmark.compare import single_threaded_inference
    from transport_env.benchmark.evaluation import run_episode
    from transport_env.benchmark.plots import plot_time_series, plot_trajectories
    from transport_env.benchmark.registry import checked_policy
    from transport_env.benchmark.scenarios import get_scenario
    single_threaded_inference()

    config = get_scenario(args.scenario).config(args.seed)
    if args.duration is not None:
        config = config.replace(duration_s=args.duration)
    make_policy = checked_policy(args.policy, config)  # a bad spec fails before anything is made
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    frames = []
    frame_every = max(1, round(1.0 / (VIDEO_FPS / VIDEO_SPEEDUP) / config.control_dt))
    counter = {"k": 0}

    def grab(env) -> None:
        if counter["k"] % frame_every == 0:
            frames.append(env.render())
        counter["k"] += 1

    print(f"transport demo: policy {args.policy!r}, scenario {args.scenario!r}, seed {args.seed}, "
          f"N={config.n_robots}, {config.duration_s:g} s simulated")
    result = run_episode(make_policy, config, args.seed, record=True,
                         frame_callback=grab if args.video else None)
    traj, metrics = result.trajectory, result.metrics.as_dict()
    plot_trajectories({args.policy: traj}, out / "trajectories.png",
                      title=f"{args.policy} on {args.scenario} (seed {args.seed})")
    plot_time_series(traj, out / "time_series.png")
    heading = np.degrees(traj.robot_headings[-1])
    robots = [{"robot": f"robot_{i}", "final_heading_deg": float(heading[i]),
               "final_speed": float(traj.forward_speeds[-1, i]),
               "final_arm_angle_deg": float(np.degrees(traj.arm_angles[-1, i]))}
              for i in range(config.n_robots)]
    report = {"policy": args.policy, "scenario": args.scenario, "seed": args.seed,
              "wall_time_s": result.wall_time_s, "metrics": metrics, "robots": robots,
              "config": config.to_dict()}
    print(_format_metrics(metrics))
    print("  final robot states (heading deg, speed m/s, arm deg):")
    for r in robots:
        print(f"    {r['robot']:<9} {r['final_heading_deg']:8.1f} {r['final_speed']:8.3f} "
              f"{r['final_arm_angle_deg']:7.1f}")
    _write_json(report, str(out / "metrics.json"))
    written = ["trajectories.png", "time_series.png", "metrics.json"]
    if args.video:
        import imageio.v3 as iio

        iio.imwrite(out / "demo.gif", np.stack(frames), duration=1000 / VIDEO_FPS, loop=0)
        written.append("demo.gif")
    print(f"wrote {', '.join(str(out / w) for w in written)} ({result.wall_time_s:.1f} s wall)")
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    from transport_env.benchmark.compare import single_threaded_inference
    from transport_env.benchmark.evaluation import evaluate, summary
    from transport_env.benchmark.registry import checked_policy
    from transport_env.benchmark.scenarios import get_scenario
    single_threaded_inference()

    scenario = get_scenario(args.scenario)
    seeds = range(args.seed, args.seed + args.episodes)
    make_policy = checked_policy(args.policy, scenario.config(args.seed))
    results = evaluate(make_policy, ((s, scenario.config(s)) for s in seeds))
    episodes = [r.metrics.as_dict() for r in results]  # every metric (metrics.METRICS)
    _write_json({"summary": summary(results), "episodes": episodes}, args.json)
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    from transport_env.benchmark.compare import (
        run_comparison,
        single_threaded_inference,
        summary_table,
        write_report,
    )
    single_threaded_inference()

    policies = [p for p in args.policies.split(",") if p]
    seeds = list(range(args.seed, args.seed + args.episodes))
    rows, trajectories = run_comparison(policies, args.scenario, seeds, workers=args.workers,
                                        progress=not args.no_progress, trajectory_seed=args.seed)
    command = (f"transport compare --policies {args.policies} --scenario {args.scenario} "
               f"--episodes {args.episodes} --seed {args.seed} --out {args.out}")
    write_report(rows, trajectories, args.scenario, args.seed, Path(args.out), command)
    print(summary_table(rows))
    print(f"wrote {args.out}/results.csv, summary.md, metrics.png, trajectories.png")
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    from transport_env.benchmark.compare import single_threaded_inference
    from transport_env.benchmark.report import REPORT_SUITES, parse_suites, run_report, success_table
    single_threaded_inference()

    policies = [p for p in args.policies.split(",") if p]
    suites = parse_suites(args.scenarios) if args.scenarios else REPORT_SUITES
    command = f"transport report --policies {args.policies} --seed {args.seed} --out {args.out}"
    if args.scenarios:
        command += f" --scenarios {args.scenarios}"
    results = run_report(policies, suites, Path(args.out), seed=args.seed, workers=args.workers,
                         progress=not args.no_progress, command=command)
    print(success_table(results, policies))
    print(f"wrote {args.out}/report.md, success.png and one folder per suite")
    return 0


def cmd_soak(args: argparse.Namespace) -> int:
    from transport_env.benchmark.soak import merge, run_soak

    if args.merge:
        try:
            data = merge(args.merge)
        except (KeyError, TypeError, AttributeError) as exc:
            raise ConfigError(f"--merge takes the JSON that transport soak --json writes; one lacks "
                              f"or mistypes {exc}") from None
    else:
        command = (f"transport soak --steps {args.steps} --seed {args.seed}"
                   + (" --adversarial" if args.adversarial else "")
                   + (f" --pattern {args.pattern}" if args.pattern else "") + f" --json {args.json}")

        def save(partial) -> None:
            if args.json != "-":
                _write_json({**partial.as_dict(), "command": command}, args.json)

        result = run_soak(args.steps, seed=args.seed, adversarial=args.adversarial,
                          progress=not args.no_progress, checkpoint=save, pattern=args.pattern)
        result.command = command
        data = result.as_dict()
    long = ("worst_stretch_config", "worst_past_stop_config", "crash_messages", "abnormal_episodes")
    summary = {k: v for k, v in data.items() if k not in long}
    print(json.dumps(summary, indent=2), file=sys.stderr if args.json == "-" else sys.stdout)
    _write_json(data, args.json)
    return 1 if data["crashes"] or data["nan_steps"] or data["endings"].get("unstable") else 0


def cmd_train(args: argparse.Namespace) -> int:
    # Imported here, not at the top: transport_env never imports agents (or torch) unless
    # training is asked for.
    try:
        from agents.sb3.train import run_from_cli
        from agents.train_config import config_from_cli
    except ImportError as exc:
        print(f"transport train needs the train extra (pip install -e '.[train]'): {exc}", file=sys.stderr)
        return 2
    cfg = config_from_cli(args)
    if args.engine == "rllib":
        try:
            from agents.rllib.train import run_from_cli
        except ImportError as exc:
            raise ConfigError(f"--engine rllib needs the rllib extra (pip install -e '.[rllib]', in "
                              f"its own venv: ray pins gymnasium 1.2.2): {exc}") from exc
    return run_from_cli(args, cfg)


VIDEO_FPS = 15
VIDEO_SPEEDUP = 5.0
"""The gif plays at this multiple of real time."""


POLICY_HELP = ("a registered policy (adaptive, calibrated, fixed-gain, naive, ppo, residual, zero, random; "
               "adaptive:PRESET with PRESET default|paper|fixed|no-adapt, calibrated:SECONDS, ppo:PATH to a "
               "model .zip, residual:PATH to a residual model .zip, rllib:PATH to a checkpoint folder of "
               "--engine rllib) or module.path:Class")


def _add_comparison_options(p: argparse.ArgumentParser, out: str) -> None:
    """The options ``compare`` and ``report`` share."""
    p.add_argument("--policies", required=True, help="comma-separated policy specs, as --policy of "
                   "transport evaluate")
    p.add_argument("--seed", type=_seed, default=0, help="first episode seed (default 0)")
    p.add_argument("--out", type=_out_dir, default=out, help="output folder")
    p.add_argument("--workers", type=_positive_int, default=1,
                   help="worker processes (default 1; results equal a serial run)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="transport", description="transport-env: decentralized "
                                     "multi-robot collective transport on MuJoCo. One subcommand per job; "
                                     "'transport SUBCOMMAND --help' for its options.")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("info", help="print the config and the model's size")
    p.add_argument("--config", help="scenario JSON file (TransportConfig fields); default config if omitted")
    p.add_argument("--xml", action="store_true", help="print the generated MJCF instead")
    p.set_defaults(func=cmd_info)

    p = sub.add_parser("bench", help="serial and vector env throughput against raw physics, at several N")
    p.add_argument("--robots", help="comma-separated N values (default 2,4,8,16; --backend warp: 8)")
    p.add_argument("--steps", type=_positive_int,
                   help="control steps per timing (default 2000; --backend warp: 20)")
    p.add_argument("--json", type=_json_out, metavar="OUT",
                   help="also write results as JSON to OUT ('-' for stdout)")
    p.add_argument("--envs", type=_positive_int, help="vector env copies K (default 32; --backend warp: 8)")
    p.add_argument("--threads", type=_positive_int,
                   help="mujoco.batch threads (default: the available cores)")
    p.add_argument("--serial-only", action="store_true", help="skip the vector rows")
    p.add_argument("--backend", choices=("c", "warp"), default="c",
                   help="c: serial and mujoco.batch rows; warp: MuJoCo Warp rows against raw mjw.step "
                        "(docs/gpu.md)")
    p.add_argument("--device", help="Warp device for --backend warp (cpu, cuda:0; default Warp's)")
    p.set_defaults(func=cmd_bench)

    p = sub.add_parser("scenarios", help="list the named scenarios")
    p.set_defaults(func=cmd_scenarios)

    p = sub.add_parser("demo", help="the paper's scenario under the adaptive controller, with figures")
    p.add_argument("--out", type=_out_dir, default="transport_demo",
                   help="output folder (default ./transport_demo)")
    p.add_argument("--policy", default="adaptive", help=POLICY_HELP + " (default adaptive)")
    p.add_argument("--scenario", default="paper", help="scenario name or JSON file (default paper)")
    p.add_argument("--seed", type=_seed, default=0, help="episode seed (default 0)")
    p.add_argument("--duration", type=float, help="override the scenario's duration, s")
    p.add_argument("--video", action="store_true", help="also render demo.gif headless")
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("evaluate", help="score one policy on a scenario over seeded episodes")
    p.add_argument("--policy", required=True, help=POLICY_HELP)
    p.add_argument("--scenario", required=True, help="scenario name or JSON file")
    p.add_argument("--episodes", type=_positive_int, default=1, help="episodes (default 1)")
    p.add_argument("--seed", type=_seed, default=0, help="first seed; episodes use seed, seed+1, ...")
    p.add_argument("--json", type=_json_out, default="-", metavar="OUT",
                   help="output JSON path, '-' for stdout (default)")
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser("compare", help="run several policies on identical seeded episodes")
    _add_comparison_options(p, out="compare_out")
    # --suite: the flag's former name, still accepted
    p.add_argument("--scenario", "--suite", dest="scenario", required=True,
                   help="scenario name (transport scenarios) or JSON file")
    p.add_argument("--episodes", type=_positive_int, default=10, help="episodes per policy (default 10)")
    p.set_defaults(func=cmd_compare)

    p = sub.add_parser("report", help="compare policies on every suite of the comparison report")
    _add_comparison_options(p, out="report_out")
    # --suites: the flag's former name, still accepted
    p.add_argument("--scenarios", "--suites", dest="scenarios", help="SCENARIO:EPISODES,... (default: "
                   "the report's, transport_env.benchmark.report.REPORT_SUITES)")
    p.set_defaults(func=cmd_report)

    p = sub.add_parser("soak", help="random full-torque actions over random configs; counts crashes, NaN, "
                       "endings and the worst grasp stretch")
    p.add_argument("--steps", type=_positive_int, default=100_000, help="env steps in all (default 100000)")
    p.add_argument("--seed", type=_seed, default=0, help="seed of the configs and actions (default 0)")
    p.add_argument("--adversarial", action="store_true", help="also structured patterns: all robots "
                   "alike, square waves, arms held at a stop, out-of-range commands")
    p.add_argument("--pattern", help="every episode in this one of "
                   "transport_env.benchmark.soak.ADVERSARIAL_PATTERNS (random, common, square, ...; the "
                   "same configs as without it)")
    p.add_argument("--json", type=_json_out, default="-", metavar="OUT",
                   help="output JSON path, '-' for stdout (default); "
                   "rewritten every 20000 steps with complete: false until the soak ends")
    p.add_argument("--merge", type=_json_in, nargs="+", metavar="JSON",
                   help="instead of soaking, merge the JSON of soaks "
                   "run side by side (different seeds) into one result")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_soak)

    p = sub.add_parser("train", help="train a shared PPO policy (needs the train extra)")
    p.add_argument("--config", help="TrainConfig JSON file (fields of agents.train_config.TrainConfig)")
    p.add_argument("--out", type=_out_dir, help="output folder (default runs/ppo)")
    p.add_argument("--timesteps", type=int, help="total timesteps from the run's start (slot steps; "
                   "agent steps with --engine rllib)")
    p.add_argument("--seed", type=_seed, help="the run's seed (default 0)")
    p.add_argument("--scenario", help="'random' (N from --robots), or a scenario/suite name or JSON file")
    p.add_argument("--robots", help="N range, e.g. 2-8")
    p.add_argument("--envs", type=int, help="env copies")
    p.add_argument("--resume", metavar="CHECKPOINT", help="continue from a checkpoint (.zip; with "
                   "--engine rllib a checkpoint folder)")
    p.add_argument("--engine", choices=("sb3", "rllib"), default="sb3",
                   help="sb3 (default) or rllib (Ray RLlib, needs the rllib extra; docs/scaling.md)")
    p.add_argument("--num-env-runners", type=int, help="rllib: remote env runners (default 2)")
    p.add_argument("--envs-per-runner", type=int, help="rllib: envs each runner steps "
                   "(default: env copies / runners)")
    p.add_argument("--num-learners", type=int, help="rllib: remote learners (default 0: in the driver)")
    p.add_argument("--address", help="rllib: join a Ray cluster (ray://HOST:PORT, HOST:PORT or auto); "
                   "default: start a local Ray instance")
    p.add_argument("--smoke", action="store_true", help="a few hundred timesteps through every part "
                   "(into a new temporary folder unless --out is given)")
    p.set_defaults(func=cmd_train)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        code = args.func(args)
        sys.stdout.flush()  # here, so that a reader gone away is met below and not at exit
        return code
    except ConfigError as exc:
        print(f"transport: configuration error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        if not _stdout_gone():
            raise  # some other pipe: not ours to hide
        # The reader of stdout went away (transport info --xml | head): stop quietly, and
        # point stdout at devnull so that the interpreter's last flush does not raise again.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1


def _stdout_gone() -> bool:
    """Is stdout a pipe whose reader has closed it? (A pipe's write end polls POLLERR then.)"""
    if not hasattr(select, "poll"):  # not on Linux or macOS: assume it was stdout
        return True
    poller = select.poll()
    poller.register(sys.stdout.fileno(), select.POLLOUT)
    return any(event & select.POLLERR for _, event in poller.poll(0))


if __name__ == "__main__":
    sys.exit(main())
