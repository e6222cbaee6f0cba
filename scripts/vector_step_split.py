"""Where the batched training adapter's env step goes: the wall time of the pool's physics
phase against the rest (the groups' Python), on a training config's copies.

    python scripts/vector_step_split.py /tmp/rec_batched.json   # a TrainConfig JSON (docs/performance.md)

The step is the ``TransportVectorEnv.step`` inside the ``BatchedVecEnv`` that training
builds (random actions in place of a policy's; the adapter's own work around the step,
its memory features and conversions, is in neither part). It is timed from outside: the
physics phase runs from the first batch handed to the pool to the first group's
``_finish``, which starts once every batch has stepped, so it also holds the pool's own
hand-offs and any wait for the slower thread. A step with no env Python at all would
still take about the physics phase: ``docs/performance.md`` uses it for the ceiling of
the batched adapter's training speed.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from agents.sb3.train import make_vec_env
from agents.train_config import TrainConfig
from transport_env.vector import TransportBatch


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("config", help="a TrainConfig JSON file")
    parser.add_argument("--rollouts", type=int, default=3, help="rollouts of n_steps env steps each")
    args = parser.parse_args()
    cfg = TrainConfig.from_json(args.config)
    env = make_vec_env(cfg, cfg.seed).venv
    steps = args.rollouts * cfg.n_steps
    if not env.pooled:
        raise SystemExit("this split needs the pooled path: several N on more than one thread")
    marks: dict[str, float | None] = {"submit": None, "finish": None}
    submit, finish = env._pool.submit, TransportBatch._finish

    def first_submit(*a, **k):
        marks["submit"] = marks["submit"] or time.perf_counter()
        return submit(*a, **k)

    def first_finish(self, act):
        marks["finish"] = marks["finish"] or time.perf_counter()
        return finish(self, act)

    env._pool.submit = first_submit
    TransportBatch._finish = first_finish
    env.reset(seed=cfg.seed)
    rng = np.random.default_rng(0)
    physics = total = 0.0
    for _ in range(steps):
        actions = np.clip(rng.normal(0.0, 0.6, (env.num_envs, 3)), -1.0, 1.0)
        marks.update(submit=None, finish=None)
        start = time.perf_counter()
        env.step(actions)
        total += time.perf_counter() - start
        physics += marks["finish"] - marks["submit"]
    print(f"{steps} steps of {env.n_copies} copies in {len(env.groups)} groups on {env.nthread} "
          f"threads: {total:.2f} s; the pool's physics phase {physics:.2f} s ({physics / total:.0%}), "
          f"the rest {total - physics:.2f} s")


if __name__ == "__main__":
    main()
