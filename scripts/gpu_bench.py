"""Throughput and memory of the warp backend at scale, written to one JSON file.

On a GPU machine, one command measures K = 1,024 ... 32,768 copies at N = 8 and 16:

    python scripts/gpu_bench.py --out gpu_bench.json

and finishes within ``--budget-s`` (540 s by default), smallest K first: each configuration gets the time
left divided by the configurations left, and one whose setup alone is predicted (from
the per-copy setup time measured so far) to overrun its share is skipped with the
reason in its row. Each row runs ``transport_env.benchmark.bench._WarpBench``: the
vector env's step against raw ``mjw.step`` on the same mjw Model, in chunks of
``--chunk`` control steps from the same state with the same random controls.

Output (``docs/gpu.md`` quotes a run): ``{"schema": "gpu_bench/1", "device", "device_name",
"versions": {...}, "budget_s", "elapsed_s", "argv", "rows": [...]}``, one row per (N, K):
``n_robots``, ``num_envs``, ``setup_s`` (build and first reset of K copies),
``first_step_s`` (kernel compile on a cold cache, CUDA graph capture),
``control_steps`` timed, ``env_steps_per_s`` (copy-steps/s), ``agent_steps_per_s``,
``physics_steps_per_s`` (raw mjw.step world-steps/s), ``ratio`` (env / raw),
``model_bytes`` and ``data_bytes`` (the mjw Model's and Data's Warp arrays),
``device_used_bytes`` (CUDA: total - free after setup; null on the CPU),
``host_peak_rss_bytes``, and ``skipped`` (null, or why the row was not measured).

The test (``tests/test_gpu_bench.py``) runs it on the CPU device with K <= 8.
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import json
import resource
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

SCHEMA = "gpu_bench/1"


@dataclass(frozen=True)
class Args:
    """The run's settings."""

    out: Path
    """JSON file to write."""
    device: str | None = None
    """Warp device (default Warp's: the first GPU if there is one)."""
    robots: tuple[int, ...] = (8, 16)
    """N values."""
    envs: tuple[int, ...] = (1024, 2048, 4096, 8192, 16384, 32768)
    """K values, each run at every N."""
    steps: int = 100
    """Control steps timed per configuration, at most (the budget may stop it earlier)."""
    chunk: int = 10
    """Control steps per timed chunk."""
    budget_s: float = 540.0
    """Wall time for the whole run, s."""
    seed: int = 0

    def __post_init__(self):
        for name in ("steps", "chunk"):
            if getattr(self, name) < 1:
                raise SystemExit(f"--{name} must be >= 1, got {getattr(self, name)}")
        if not self.budget_s > 0:
            raise SystemExit(f"--budget-s must be > 0, got {self.budget_s}")
        for name in ("robots", "envs"):
            if not getattr(self, name) or min(getattr(self, name)) < 1:
                raise SystemExit(f"--{name} must be positive integers, got {getattr(self, name)}")


def _ints(text: str) -> tuple[int, ...]:
    try:
        return tuple(int(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from None


def parse(argv: list[str] | None = None) -> Args:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--device")
    p.add_argument("--robots", type=_ints, default=Args.robots)
    p.add_argument("--envs", type=_ints, default=Args.envs)
    p.add_argument("--steps", type=int, default=Args.steps)
    p.add_argument("--chunk", type=int, default=Args.chunk)
    p.add_argument("--budget-s", type=float, default=Args.budget_s)
    p.add_argument("--seed", type=int, default=Args.seed)
    a = p.parse_args(argv)
    return Args(out=a.out, device=a.device, robots=a.robots, envs=a.envs, steps=a.steps, chunk=a.chunk,
                budget_s=a.budget_s, seed=a.seed)


def _array_bytes(obj) -> int:
    """Bytes of the Warp arrays an mjw Model or Data holds (its option/stat members too)."""
    import warp as wp

    total = 0
    for value in vars(obj).values():
        if isinstance(value, wp.array):
            total += value.capacity
        elif dataclasses.is_dataclass(value) and not isinstance(value, type):
            total += _array_bytes(value)
    return total


def _rss() -> int:
    # ru_maxrss is in KiB on Linux.
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def measure(n: int, k: int, args: Args, deadline: float) -> dict:
    """One row: build, warm up, then time chunks until ``args.steps`` or ``deadline``."""
    import warp as wp

    from transport_env.benchmark.bench import _WarpBench

    start = time.perf_counter()
    bench = _WarpBench(n, k, args.device, args.seed)
    setup = time.perf_counter() - start
    device = bench.env.device
    used = None
    if device.is_cuda:
        used = int(device.total_memory - device.free_memory)
    rng = np.random.default_rng(args.seed)
    start = time.perf_counter()
    bench.chunk(rng, 1, count=False)  # compiles on a cold cache; captures the CUDA graphs
    first = time.perf_counter() - start
    while bench.timings.steps < args.steps and time.perf_counter() < deadline:
        bench.chunk(rng, min(args.chunk, args.steps - bench.timings.steps))
    row = {"n_robots": n, "num_envs": k, "setup_s": setup, "first_step_s": first,
           "control_steps": bench.timings.steps, "env_steps_per_s": None, "agent_steps_per_s": None,
           "physics_steps_per_s": None, "ratio": None,
           "model_bytes": _array_bytes(bench.group.model), "data_bytes": _array_bytes(bench.group.data),
           "device_used_bytes": used, "host_peak_rss_bytes": _rss(), "skipped": None}
    if bench.timings.steps:
        r = bench.timings.result()
        row.update(env_steps_per_s=r.env_steps_per_s, agent_steps_per_s=r.agent_steps_per_s,
                   physics_steps_per_s=r.physics_steps_per_s, ratio=r.ratio)
    else:
        row["skipped"] = "the budget ran out before the first timed chunk"
    del bench
    gc.collect()
    wp.synchronize()
    return row


def run(args: Args) -> dict:
    import mujoco
    import warp as wp

    from transport_env.warp_backend import warp_device

    wp.config.log_level = wp.LOG_WARNING  # no banner and kernel-load lines between the rows on stdout
    began = time.perf_counter()
    device = warp_device(args.device)
    # Smallest K first, at every N: the largest configurations come last, where the
    # budget skips them, rather than crowding out all of the second N.
    configs = [(n, k) for k in sorted(args.envs) for n in args.robots]
    rows = []
    per_copy: dict[int, float] = {}  # setup seconds per copy, by N (largest N seen so far if new)
    for i, (n, k) in enumerate(configs):
        now = time.perf_counter()
        left = args.budget_s - (now - began)
        share = left / (len(configs) - i)
        rate = per_copy.get(n, max(per_copy.values(), default=0.0))
        if rate * k > share:
            rows.append({"n_robots": n, "num_envs": k, "skipped": f"setup predicted {rate * k:.0f} s "
                         f"({rate * 1e3:.2f} ms a copy) > this configuration's share {share:.0f} s"})
            continue
        try:
            row = measure(n, k, args, deadline=now + share)
        except (RuntimeError, MemoryError) as exc:  # out of device memory, above all
            row = {"n_robots": n, "num_envs": k, "skipped": f"{type(exc).__name__}: {exc}"}
        else:
            per_copy[n] = row["setup_s"] / k
        rows.append(row)
        print(json.dumps(row), flush=True)
    return {"schema": SCHEMA, "device": str(device), "device_name": device.name,
            "versions": {"mujoco": mujoco.__version__, "mujoco_warp": _version("mujoco-warp"),
                         "warp": wp.__version__, "numpy": np.__version__},
            "budget_s": args.budget_s, "elapsed_s": time.perf_counter() - began, "argv": sys.argv[1:],
            "rows": rows}


def _version(dist: str) -> str | None:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(dist)
    except PackageNotFoundError:
        return None


def main(argv: list[str] | None = None) -> int:
    args = parse(argv)
    result = run(args)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
