"""The ``transport`` command line: ``transport info``, ``transport bench``, ..."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from transport_env.config import TransportConfig
from transport_env.errors import ConfigError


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
    from transport_env.bench import run_bench

    robots = tuple(int(n) for n in args.robots.split(","))
    results = run_bench(robots, control_steps=args.steps)
    if args.json != "-":
        print(f"{'N':>3} {'env steps/s':>12} {'agent steps/s':>14} {'mj_step/s':>10} {'ratio':>6}")
        for r in results:
            print(f"{r.n_robots:>3} {r.env_steps_per_s:>12.0f} {r.agent_steps_per_s:>14.0f} "
                  f"{r.physics_steps_per_s:>10.0f} {r.ratio:>6.2f}")
        print("ratio = env simulated s per wall s / raw mj_step simulated s per wall s (same run)")
    if args.json:
        _write_json({"results": [r.as_dict() for r in results]}, args.json)
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="transport", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("info", help="print the config and the model's size")
    p.add_argument("--config", help="scenario JSON file (TransportConfig fields); default config if omitted")
    p.add_argument("--xml", action="store_true", help="print the generated MJCF instead")
    p.set_defaults(func=cmd_info)

    p = sub.add_parser("bench", help="env throughput against raw mj_step, at several N")
    p.add_argument("--robots", default="2,4,8,16", help="comma-separated N values (default 2,4,8,16)")
    p.add_argument("--steps", type=int, default=2000, help="control steps per timing (default 2000)")
    p.add_argument("--json", metavar="OUT", help="also write results as JSON to OUT ('-' for stdout)")
    p.set_defaults(func=cmd_bench)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except ConfigError as exc:
        print(f"transport: configuration error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
