"""Render docs/transport.png, the README's picture: the paper scenario (seed 0) under the
adaptive controller, one frame 11.5 s in, with the project's own renderer."""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FRAME_STEP = 1150  # control steps of 10 ms: 11.5 s, the team at full speed


def main() -> None:
    sys.path.insert(0, str(ROOT))
    import imageio.v3 as iio

    from transport_env.benchmark.evaluation import run_episode
    from transport_env.benchmark.registry import load_policy
    from transport_env.benchmark.scenarios import get_scenario
    from transport_env.rendering import FrameRenderer

    config = get_scenario("paper").config(0).replace(duration_s=12.0)
    state = {"step": 0, "frame": None}

    def grab(env) -> None:
        state["step"] += 1
        if state["step"] == FRAME_STEP:
            renderer = FrameRenderer(env.model, width=800, height=500)
            state["frame"] = renderer.render(env.data)
            renderer.close()

    run_episode(load_policy("adaptive"), config, 0, record=False, frame_callback=grab)
    iio.imwrite(ROOT / "docs" / "transport.png", state["frame"])
    print("wrote docs/transport.png")


if __name__ == "__main__":
    main()
