"""Headless rendering with MuJoCo's own ``Renderer``.

The GL backend is chosen when the first frame is rendered, never at import:
``select_gl_backend`` keeps a ``MUJOCO_GL`` the user set, else picks EGL if libEGL is
present, else OSMesa. On Debian: ``apt-get install libegl1`` (EGL) or
``apt-get install libosmesa6`` (OSMesa).
"""

from __future__ import annotations

import ctypes.util
import importlib
import os
import sys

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
