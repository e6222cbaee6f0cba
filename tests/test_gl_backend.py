"""``import transport_env`` leaves the environment alone; rendering picks a headless GL
backend itself when the user chose none, and keeps the one the user chose."""

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _run(code: str, **env) -> str:
    clean = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}
    clean["PYTHONPATH"] = str(ROOT) + os.pathsep + clean.get("PYTHONPATH", "")
    done = subprocess.run([sys.executable, "-c", code], env={**clean, **env}, capture_output=True,
                          text=True, timeout=120, check=True)
    return done.stdout.strip()


def test_import_does_not_write_mujoco_gl():
    assert _run("import os, transport_env; print(os.environ.get('MUJOCO_GL'))") == "None"


def test_rendering_without_a_chosen_backend_picks_a_headless_one_and_renders():
    out = _run("import os, transport_env\n"
               "env = transport_env.parallel_env(n_robots=4, layout='even', render_mode='rgb_array')\n"
               "env.reset(seed=0)\n"
               "frame = env.render()\n"
               "print(os.environ['MUJOCO_GL'], frame.shape, int(frame.std() > 1))")
    backend, rest = out.split(" ", 1)
    assert backend in ("egl", "osmesa")
    assert rest == "(480, 640, 3) 1"


def test_a_backend_the_user_chose_is_kept():
    out = _run("import os, transport_env\n"
               "from transport_env.rendering import select_gl_backend\n"
               "print(select_gl_backend(), os.environ['MUJOCO_GL'])", MUJOCO_GL="osmesa")
    assert out == "osmesa osmesa"
