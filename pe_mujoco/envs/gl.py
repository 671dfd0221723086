"""Choosing the headless OpenGL back-end before mujoco or dm_control is imported.

MuJoCo reads MUJOCO_GL, and PyOpenGL reads PYOPENGL_PLATFORM, once, at import; the two must
agree. `configure("auto")` keeps a back-end the user set, else tries EGL in a throw-away
process and falls back to OSMesa; `configure("egl")` or `configure("osmesa")` forces one.
"""
from __future__ import annotations

import os
import subprocess
import sys

from ..core.errors import ConfigError, Unavailable

BACKENDS = ("egl", "osmesa")
_PROBE = "import mujoco; c = mujoco.GLContext(16, 16); c.make_current(); c.free()"
INSTALL_HINT = ("no headless OpenGL back-end works: install Mesa's EGL (Debian: libegl1 libegl-mesa0) "
                "or OSMesa (Debian: libosmesa6), or set MUJOCO_GL to a back-end that works here")


class RenderingUnavailable(Unavailable):
    """Neither EGL nor OSMesa can start."""


_defaulted = False           # MUJOCO_GL is set_default()'s, not the user's: configure("auto") may still probe


def set_default() -> str:
    """The default before anything imports mujoco (called first thing by ``import pe_mujoco``):
    MUJOCO_GL=egl unless the user set it, and PyOpenGL's platform agreeing with it. Returns MUJOCO_GL.
    Until mujoco is imported, :func:`configure` may still replace this default by its probe."""
    global _defaulted
    if "MUJOCO_GL" not in os.environ:
        os.environ["MUJOCO_GL"], _defaulted = "egl", True
    if os.environ["MUJOCO_GL"] in BACKENDS:
        os.environ["PYOPENGL_PLATFORM"] = os.environ["MUJOCO_GL"]
    return os.environ["MUJOCO_GL"]


def _works(backend: str) -> bool:
    env = dict(os.environ, MUJOCO_GL=backend, PYOPENGL_PLATFORM=backend)
    try:
        result = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True, timeout=60)
    except (OSError, subprocess.TimeoutExpired):
        return False
    return result.returncode == 0


def _already_imported() -> bool:
    return "mujoco" in sys.modules or "dm_control" in sys.modules


def configure(backend: str = "auto") -> str:
    """Set MUJOCO_GL and PYOPENGL_PLATFORM; returns the back-end chosen."""
    if backend not in ("auto",) + BACKENDS:
        raise ConfigError(f"gl must be one of {['auto', *BACKENDS]}, got {backend!r}")
    current = None if _defaulted and not _already_imported() else os.environ.get("MUJOCO_GL")
    if backend == "auto":
        if current:
            backend = current
        elif _already_imported():
            backend = "egl"                       # what pe_mujoco sets by default before importing mujoco
        else:
            for candidate in BACKENDS:
                if _works(candidate):
                    backend = candidate
                    break
            else:
                raise RenderingUnavailable(INSTALL_HINT)
    if _already_imported() and current and current != backend:
        raise ConfigError(f"mujoco was already imported with MUJOCO_GL={current}; set MUJOCO_GL={backend} "
                           "before importing mujoco or dm_control (or pass --gl first thing)")
    os.environ["MUJOCO_GL"] = backend
    if backend in BACKENDS:
        os.environ["PYOPENGL_PLATFORM"] = backend
    return backend
