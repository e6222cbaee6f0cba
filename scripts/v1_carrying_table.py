"""Issue 12, Done 1, as a table: zero action for 60 s, 0.8 kg, random layouts, N = 2, 3,
4, 8, seeds 0-5 (the transport_v1 entry of CHANGELOG.md). The same measurement as ``tests/test_carrying.py``.
Run: ``PYTHONPATH=. python scripts/v1_carrying_table.py``."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from test_carrying import _hold  # noqa: E402

import transport_env  # noqa: E402


def main() -> None:
    print("| N | seed | sink [mm] | tilt [deg] | steps on the floor | drift [mm] | ended |")
    print("|---|---|---|---|---|---|---|")
    worst = dict(sink=0.0, tilt=0.0, grounded=0, drift=0.0)
    for n in (2, 3, 4, 8):
        for seed in range(6):
            env = transport_env.parallel_env(n_robots=n, payload_mass=0.8, layout="random", duration_s=60.0)
            m = _hold(env, seed)
            for key in worst:
                worst[key] = max(worst[key], m[key])
            print(f"| {n} | {seed} | {m['sink'] * 1e3:.3f} | {m['tilt']:.4f} | {m['grounded']} | "
                  f"{m['drift'] * 1e3:.2f} | {m['reason'] or 'truncated at 60 s'} |", flush=True)
    print(f"\nworst: sink {worst['sink'] * 1e3:.3f} mm, tilt {worst['tilt']:.4f} deg, "
          f"{worst['grounded']} steps on the floor, drift {worst['drift'] * 1e3:.2f} mm")


if __name__ == "__main__":
    main()
