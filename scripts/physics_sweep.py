"""Physics settings sweep: the cost and the fidelity of each MuJoCo setting, one at a time.

    python scripts/physics_sweep.py --out docs/physics_sweep.json            # fidelity, ~15 min
    python scripts/physics_sweep.py --out docs/physics_sweep.json --costs 25  # on an idle machine
    python scripts/physics_sweep.py --out docs/physics_sweep.json --table     # the docs' table

For each setting the model is patched as it is built (``transport_env.physics.build_model``)
and, for ``physics_dt``, every config that keeps the 2 ms default is given the setting's
step; the shipped defaults are not changed. Each setting is scored on:

* cost: wall time of raw ``mj_step`` per simulated second at N = 8 (the bench config,
  random controls), and of the serial env's step per control step. The sweep's own
  timings run minutes apart; ``--costs`` times all settings in interleaved rounds, and
  the table compares those;
* the fidelity tests: ``tests/test_dynamics.py``, ``tests/test_carrying.py``,
  ``tests/test_kinematics.py``, ``tests/test_robustness.py`` and
  ``tests/test_rolling_resistance.py``, run under the patch;
* the arm-stop margin: the largest arm angle beyond ``RobotSpec.arm_limit`` (deg) while
  every arm pushes at full torque against its stop for 3 s, carrying 0.4 kg per robot;
* outcomes: the adaptive controller's ``converged``/``failure`` on ``paper`` (60 s) and
  ``robust`` seeds, compared seed by seed with the 2 ms baseline.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import time

import mujoco
import numpy as np
import pytest

import transport_env.physics as physics_module
from baselines.adaptive import AdaptiveController
from transport_env.benchmark.bench import bench_config
from transport_env.benchmark.evaluation import run_episode
from transport_env.benchmark.scenarios import get_scenario
from transport_env.config import TransportConfig
from transport_env.env import TransportEnv

DEFAULT_DT = 0.002
SETTINGS = {
    "baseline": {},
    "dt_4ms": {"physics_dt": 0.004, "control_dt": 0.008},
    "dt_5ms": {"physics_dt": 0.005},
    "pyramidal": {"cone": "pyramidal"},
    "iterations_10": {"iterations": 10, "ls_iterations": 10},
    "tolerance_1e-6": {"tolerance": 1e-6},
    "two_casters": {"casters": 2},
    "solver_cg": {"solver": "CG"},
    "solver_pgs": {"solver": "PGS"},
    "dense_jacobian": {"jacobian": "DENSE"},
    "no_warmstart": {"disable": ["WARMSTART"]},
}
DESCRIPTIONS = {
    "baseline": "the defaults: 2 ms, elliptic cones, Newton 100/50 iterations, tolerance 1e-8, 4 casters",
    "dt_4ms": "physics_dt 4 ms (control_dt 8 ms: 10 ms is no multiple of 4)",
    "dt_5ms": "physics_dt 5 ms",
    "pyramidal": "pyramidal friction cones",
    "iterations_10": "solver iterations 10, line-search iterations 10",
    "tolerance_1e-6": "solver tolerance 1e-6",
    "two_casters": "2 casters (front and back, on the centre line) instead of 4",
    "solver_cg": "conjugate-gradient solver instead of Newton",
    "solver_pgs": "projected Gauss-Seidel solver instead of Newton",
    "dense_jacobian": "dense constraint Jacobian (the default, auto, picks sparse at N = 8: nv = 78)",
    "no_warmstart": "solver not warm-started from the previous step's accelerations",
}
FIDELITY_TESTS = ["tests/test_dynamics.py", "tests/test_carrying.py", "tests/test_kinematics.py",
                  "tests/test_robustness.py", "tests/test_rolling_resistance.py"]


def patch_model(model: mujoco.MjModel, setting: dict) -> mujoco.MjModel:
    if "cone" in setting:
        model.opt.cone = mujoco.mjtCone.mjCONE_PYRAMIDAL
    for name in ("iterations", "ls_iterations", "tolerance"):
        if name in setting:
            setattr(model.opt, name, setting[name])
    if "solver" in setting:
        model.opt.solver = getattr(mujoco.mjtSolver, f"mjSOL_{setting['solver']}")
    if "jacobian" in setting:
        model.opt.jacobian = getattr(mujoco.mjtJacobian, f"mjJAC_{setting['jacobian']}")
    for flag in setting.get("disable", ()):
        model.opt.disableflags |= getattr(mujoco.mjtDisableBit, f"mjDSBL_{flag}")
    if setting.get("casters") == 2:
        # Keep one front and one back caster, on the centre line; drop the other two.
        for g in range(model.ngeom):
            name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or ""
            if "_caster_" not in name:
                continue
            k = int(name.rsplit("_", 1)[1])
            if k in (1, 3):
                model.geom_contype[g] = model.geom_conaffinity[g] = 0
            else:
                model.geom_pos[g, 1] = 0.0
    return model


@contextlib.contextmanager
def applied(setting: dict):
    """Build every model with ``setting`` and give 2 ms configs its time step."""
    original_build = physics_module.build_model
    original_post_init = TransportConfig.__post_init__

    def build(config):
        return patch_model(original_build(config), setting)

    def post_init(self):
        if "physics_dt" in setting and self.physics_dt == DEFAULT_DT:
            object.__setattr__(self, "physics_dt", setting["physics_dt"])
            object.__setattr__(self, "control_dt", setting.get("control_dt", self.control_dt))
        original_post_init(self)

    physics_module.build_model = build
    TransportConfig.__post_init__ = post_init
    try:
        yield
    finally:
        physics_module.build_model = original_build
        TransportConfig.__post_init__ = original_post_init


class _Failures:
    """A pytest plugin that keeps the ids of the tests that failed."""

    def __init__(self):
        self.ids: list[str] = []

    def pytest_runtest_logreport(self, report):
        if report.failed:
            self.ids.append(report.nodeid)


def cost(steps: int = 400) -> dict:
    env = TransportEnv(bench_config(8))
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    controls = rng.uniform(-1, 1, (steps, 8, 3))
    data = mujoco.MjData(env.model)
    mujoco.mj_copyData(data, env.model, env.data)
    start = time.perf_counter()
    for c in controls:
        data.ctrl[env.physics.actuators] = c
        mujoco.mj_step(env.model, data, env.config.frame_skip)
    raw = time.perf_counter() - start
    start = time.perf_counter()
    for c in controls:
        env.step(dict(zip(env.possible_agents, c, strict=True)))
    stepped = time.perf_counter() - start
    simulated = steps * env.config.control_dt
    return {"raw_ms_per_sim_s": 1e3 * raw / simulated, "env_ms_per_sim_s": 1e3 * stepped / simulated,
            "physics_dt": env.config.physics_dt, "control_dt": env.config.control_dt}


def arm_stop_overshoot_deg(seconds: float = 3.0) -> float:
    worst = 0.0
    for sign in (1.0, -1.0):
        env = TransportEnv(n_robots=4, payload_mass=1.6, layout="even", duration_s=seconds)
        env.reset(seed=0)
        push = {a: np.array([0.0, 0.0, sign]) for a in env.agents}
        while env.agents:
            env.step(push)
            worst = max(worst, float(np.abs(env.physics.arm_angles()).max()))
    return math.degrees(worst - env.config.robot.arm_limit)


def outcomes(paper_seeds, robust_seeds) -> dict:
    rows = {}
    paper = get_scenario("paper")
    for seed in paper_seeds:
        m = run_episode(AdaptiveController.for_env, paper.config(seed).replace(duration_s=60.0), seed,
                        record=False).metrics
        rows[f"paper/{seed}"] = (bool(m.converged), m.failure, round(m.speed_error_rel, 5))
    robust = get_scenario("robust")
    for seed in robust_seeds:
        m = run_episode(AdaptiveController.for_env, robust.config(seed), seed, record=False).metrics
        rows[f"robust/{seed}"] = (bool(m.converged), m.failure, round(m.speed_error_rel, 5))
    return rows


def table(results: dict) -> str:
    """The sweep as a markdown table: costs from the interleaved ``--costs`` rounds, as
    multiples of the baseline's; outcomes compared seed by seed with the baseline."""
    settings = [name for name in results if not name.startswith("_")]
    costs = results.get("_costs_interleaved", {})
    missing = [name for name in ["baseline", *settings] if name not in results or name not in costs]
    if missing:
        raise SystemExit(f"the record lacks the sweep or the --costs of {sorted(set(missing))}: "
                         f"run them first (module docstring)")
    seeds = results["baseline"]["outcomes"]
    lines = ["| setting | what | raw physics cost (x baseline) | env step cost (x baseline) | fidelity tests "
             "| arm past its limit under full torque, deg | adaptive outcomes the same as the baseline's |",
             "|---|---|---|---|---|---|---|"]
    for name in settings:
        row = results[name]
        same = sum(row["outcomes"][k][:2] == seeds[k][:2] for k in seeds)
        gained = sum(row["outcomes"][k][0] and not seeds[k][0] for k in seeds)
        lost = sum(seeds[k][0] and not row["outcomes"][k][0] for k in seeds)
        moves = ", ".join(f"{sign}{count} converged" for sign, count in (("+", gained), ("-", lost)) if count)
        moves = f" ({moves})" if moves else ""
        raw, env = (costs[name][key] / costs["baseline"][key]
                    for key in ("raw_ms_per_sim_s", "env_ms_per_sim_s"))
        lines.append(f"| {name} | {DESCRIPTIONS[name]} | {raw:.2f} | {env:.2f} | "
                     f"{'pass' if row['fidelity_tests_exit_code'] == 0 else 'FAIL'} | "
                     f"{row['arm_overshoot_deg']:+.2f} | {same}/{len(seeds)}{moves} |")
    return "\n".join(lines)


def _record(path: str) -> dict:
    """The sweep's record so far ({} if there is none yet)."""
    try:
        with open(path) as f:
            return json.load(f)
    except FileNotFoundError:
        return {}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="docs/physics_sweep.json")
    parser.add_argument("--table", action="store_true", help="print --out as a markdown table and stop")
    parser.add_argument("--costs", type=int, metavar="ROUNDS",
                        help="only time every setting, interleaved over ROUNDS rounds, and store the "
                             "medians in --out as _costs_interleaved")
    parser.add_argument("--settings", default=",".join(SETTINGS))
    parser.add_argument("--paper-seeds", type=int, default=4)
    parser.add_argument("--robust-seeds", type=int, default=8)
    args = parser.parse_args()
    if args.table:
        print(table(_record(args.out)))
        return 0
    if args.costs:
        # One setting after another in each round, so that the machine's load hits all alike.
        names = args.settings.split(",")
        samples: dict[str, list[dict]] = {name: [] for name in names}
        for _ in range(args.costs):
            for name in names:
                with applied(SETTINGS[name]):
                    samples[name].append(cost(200))
        medians = {name: {key: float(np.median([c[key] for c in rows])) for key in rows[0]}
                   for name, rows in samples.items()}
        print(json.dumps(medians, indent=1))
        results = _record(args.out)
        # Per setting: a later --costs over some settings keeps the others' costs.
        results["_costs_interleaved"] = {**results.get("_costs_interleaved", {}), **medians}
        with open(args.out, "w") as f:
            json.dump(results, f, indent=1)
        return 0
    results = _record(args.out)  # keeps the settings not run now, and the costs
    for name in args.settings.split(","):
        setting = SETTINGS[name]
        start = time.perf_counter()
        with applied(setting):
            row = {"setting": setting, **cost()}
            failed = _Failures()
            exit_code = pytest.main(["-q", "-p", "no:cacheprovider", *FIDELITY_TESTS], plugins=[failed])
            row["fidelity_tests_exit_code"] = int(exit_code)
            row["fidelity_tests_failed"] = failed.ids
            row["arm_overshoot_deg"] = arm_stop_overshoot_deg()
            row["outcomes"] = outcomes(range(args.paper_seeds), range(args.robust_seeds))
        row["wall_s"] = time.perf_counter() - start
        results[name] = row
        print(json.dumps({name: row}), flush=True)
        with open(args.out, "w") as f:
            json.dump(results, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
