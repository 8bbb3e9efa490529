"""Headless OpenGL backend selection for MuJoCo (EGL, else OSMesa).

MuJoCo reads ``MUJOCO_GL`` once, when ``mujoco`` is first imported, so the choice must be made
before that import: the console script and the test suite call ``configure()`` first. A value
the user set is kept. Otherwise each backend is probed in a child process (a failed GL start
can abort a process) and the first that works is exported, so worker processes inherit it.
"""

from __future__ import annotations

import os
import subprocess
import sys

from sim.errors import RenderError

BACKENDS = ("egl", "osmesa")
#: Values that turn rendering off (``dm_control/_render/constants.py``, NO_RENDERER; MuJoCo takes them too).
RENDERING_OFF = ("off", "disable", "disabled", "false", "0")
#: GLFW's window, and the other names both libraries give it.
GLFW = ("glfw", "on", "enable", "enabled", "true", "1")
#: The values both MuJoCo (``mujoco/rendering/classic/gl_context.py``) and dm_control
#: (``dm_control/_render/constants.py``, which compares them as written) take on Linux.
MUJOCO_GL_VALUES = (*BACKENDS, *GLFW, *RENDERING_OFF)
_PROBE = "import mujoco; c = mujoco.GLContext(16, 16); c.make_current(); c.free()"
_HINT = (
    "install Mesa's EGL (Debian: apt-get install libegl1 libgl1) or OSMesa "
    "(apt-get install libosmesa6), or set MUJOCO_GL to a backend that works here"
)


def context_error(exc: BaseException) -> RenderError:
    """The error for a GL context or MuJoCo render context that would not start (``exc``)."""
    if LAST_ERROR:
        return RenderError(LAST_ERROR)
    chosen = os.environ.get("MUJOCO_GL", "")
    if chosen in RENDERING_OFF:
        return RenderError(f"MUJOCO_GL={chosen!r} turns rendering off, and this command renders; unset MUJOCO_GL "
                           "to let toolsynth probe " + " and ".join(BACKENDS) + ", or set it to one of them")
    return RenderError(f"could not start OpenGL with MUJOCO_GL={chosen!r} ({type(exc).__name__}: {exc}); "
                       + ("glfw needs a display; " if chosen in GLFW else "")
                       + "unset MUJOCO_GL to let toolsynth probe " + " and ".join(BACKENDS) + ", or " + _HINT)


def probe(backend: str, timeout: float = 60.0) -> str | None:
    """Returns None if ``backend`` starts a GL context in a child process, else the error text."""
    env = dict(os.environ, MUJOCO_GL=backend)
    if backend == "osmesa":
        env.setdefault("PYOPENGL_PLATFORM", "osmesa")
    try:
        out = subprocess.run([sys.executable, "-c", _PROBE], check=False, env=env, capture_output=True,
                             text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return f"timed out after {timeout:.0f} s"
    if out.returncode == 0:
        return None
    lines = (out.stderr or out.stdout).strip().splitlines()
    return lines[-1] if lines else f"exit code {out.returncode}"


#: Why ``configure(strict=False)`` found no backend (quoted by the renderer when it fails).
LAST_ERROR: str | None = None


def configure(strict: bool = True) -> str:
    """Chooses and exports the GL backend; returns its name.

    Raises RenderError for a ``MUJOCO_GL`` that MuJoCo does not know, and if no backend works,
    unless ``strict`` is False: then the reason is kept in ``LAST_ERROR`` and rendering fails
    later with it, while commands that never render still run.
    """
    global LAST_ERROR
    chosen = os.environ.get("MUJOCO_GL", "")
    if chosen:
        if chosen not in MUJOCO_GL_VALUES:  # importing mujoco or dm_control would fail with a traceback
            raise RenderError(f"MUJOCO_GL={chosen!r} is not a value MuJoCo and dm_control both take; valid values "
                              f"are {', '.join(MUJOCO_GL_VALUES)} (egl and osmesa need no display; "
                              f"{', '.join(RENDERING_OFF)}: no rendering), or leave it unset and toolsynth picks "
                              "a headless one that works")
        return chosen
    if "mujoco" in sys.modules:
        # Too late to choose: mujoco has already read the (unset) variable.
        return ""
    errors = {}
    for backend in BACKENDS:
        err = probe(backend)
        if err is None:
            os.environ["MUJOCO_GL"] = backend
            if backend == "osmesa":
                os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")
            return backend
        errors[backend] = err
    tried = "; ".join(f"{b}: {e}" for b, e in errors.items())
    LAST_ERROR = f"no headless OpenGL backend works (tried {tried}); {_HINT}"
    if strict:
        raise RenderError(LAST_ERROR)
    return ""
