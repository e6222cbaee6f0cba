"""Headless rendering with MuJoCo's own ``Renderer``.

The GL backend is chosen when the first frame is rendered, never at import:
``select_gl_backend`` keeps a ``MUJOCO_GL`` the user set, else picks EGL if libEGL is
present, else OSMesa. On Debian: ``apt-get install libegl1`` (EGL) or
``apt-get install libosmesa6`` (OSMesa).
"""

from __future__ import annotations

import atexit
import ctypes.util
import importlib
import os
import sys
import threading
import time

DEFAULT_WIDTH = 640
DEFAULT_HEIGHT = 480
DEFAULT_CAMERA = "track"


def select_gl_backend() -> str:
    """Set ``MUJOCO_GL`` to egl or osmesa unless the user already chose; return it.

    MuJoCo binds its GL context class from ``MUJOCO_GL`` when it is imported (to GLFW,
    which needs a display, if the variable is unset). If it was imported before this
    choice, its ``gl_context`` module is reloaded so that the next ``Renderer`` uses the
    backend chosen here.
    """
    chosen = os.environ.get("MUJOCO_GL")
    if chosen:
        return chosen
    if ctypes.util.find_library("EGL"):
        backend = "egl"
    elif ctypes.util.find_library("OSMesa"):
        backend = "osmesa"
    else:
        return ""
    os.environ["MUJOCO_GL"] = backend
    gl_context = sys.modules.get("mujoco.rendering.classic.gl_context")
    if gl_context is not None:
        importlib.reload(gl_context)
    return backend


def display_available() -> bool:
    """Whether a window can be opened: an X11 or Wayland display is named."""
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


class HumanViewer:
    """``render_mode="human"``: MuJoCo's passive viewer, refreshed on every ``render()``.

    MuJoCo's ``launch_passive`` starts GLFW on a thread and waits forever if GLFW cannot
    start, so the display and GLFW are checked here first, and every failure becomes one
    ``RuntimeError`` that says what to do instead (``render_mode="rgb_array"`` works headless).
    """

    def __init__(self, model, data):
        if not display_available():
            raise RuntimeError(
                "render_mode='human' needs a display, and neither DISPLAY nor WAYLAND_DISPLAY is "
                "set; use render_mode='rgb_array' for frames without a window"
            )
        try:
            import glfw
            import mujoco.viewer
        except Exception as exc:  # ImportError, or GLFW's missing shared library
            raise RuntimeError(
                f"render_mode='human' needs MuJoCo's viewer (pip install glfw): {exc}; "
                "use render_mode='rgb_array' for frames without a window"
            ) from None
        if not glfw.init():
            raise RuntimeError(
                f"render_mode='human' could not start GLFW on display "
                f"{os.environ.get('DISPLAY') or os.environ.get('WAYLAND_DISPLAY')!r}; "
                "use render_mode='rgb_array' for frames without a window"
            )
        self._origin: tuple[float, float] | None = None  # (wall clock, sim time) of pacing
        before = set(threading.enumerate())
        self._handle = mujoco.viewer.launch_passive(model, data, show_left_ui=False, show_right_ui=False)
        # The viewer's render loop runs on a daemon thread that launch_passive does not hand
        # back. Left running at interpreter exit it draws into a dying GL context (seen here:
        # GLXBadDrawable or a segfault in 3 of 6 runs under Xvfb), so close() joins it, and
        # runs at exit if the user never calls it.
        self._threads = [t for t in threading.enumerate() if t not in before]
        atexit.register(self.close)
        camera = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, DEFAULT_CAMERA)
        if camera >= 0:
            with self._handle.lock():
                self._handle.cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
                self._handle.cam.fixedcamid = camera

    def is_running(self) -> bool:
        return self._handle is not None and self._handle.is_running()

    def render(self, data) -> None:
        # A window the user closed stays closed; the episode goes on without it.
        if self.is_running():
            self._handle.sync()
            self._pace(float(data.time))
        return None

    def _pace(self, sim_time: float) -> None:
        """Hold the simulation to real time: a person watches at 1 s per simulated second."""
        now = time.perf_counter()
        if self._origin is None or sim_time < self._origin[1]:  # first frame, or a reset
            self._origin = (now, sim_time)
            return
        ahead = (sim_time - self._origin[1]) - (now - self._origin[0])
        if ahead > 0:
            time.sleep(min(ahead, 0.1))

    def close(self) -> None:
        if self._handle is not None:
            self._handle.close()
            self._handle = None
            for thread in self._threads:
                thread.join(timeout=5.0)
            atexit.unregister(self.close)


class FrameRenderer:
    """Lazily created ``mujoco.Renderer`` bound to one model."""

    def __init__(self, model, width: int = DEFAULT_WIDTH, height: int = DEFAULT_HEIGHT,
                 camera: str = DEFAULT_CAMERA):
        self._model = model
        self._size = (height, width)
        self._camera = camera
        self._renderer = None

    def render(self, data):
        import mujoco

        if self._renderer is None:
            select_gl_backend()
            try:
                self._renderer = mujoco.Renderer(self._model, *self._size)
            except Exception as exc:  # the GL stack's errors have no common type
                raise RuntimeError(
                    f"headless rendering failed with MUJOCO_GL={os.environ.get('MUJOCO_GL')!r}: "
                    f"{exc}. Install EGL (apt-get install libegl1) or OSMesa "
                    "(apt-get install libosmesa6) and set MUJOCO_GL=egl or osmesa."
                ) from exc
        camera = self._camera if self._camera_exists() else -1
        self._renderer.update_scene(data, camera=camera)
        return self._renderer.render()

    def _camera_exists(self) -> bool:
        import mujoco

        return mujoco.mj_name2id(self._model, mujoco.mjtObj.mjOBJ_CAMERA, self._camera) >= 0

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
