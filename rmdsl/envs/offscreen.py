"""Choosing MuJoCo's offscreen OpenGL backend before MuJoCo is imported.

MuJoCo reads ``MUJOCO_GL`` once, when it is first imported, so the choice
has to be made before anything imports it (Gymnasium's MuJoCo envs do).
:func:`choose_gl_backend` tries each candidate in a child interpreter, which
creates a tiny GL context and draws nothing: a library that is installed but
cannot give a context (EGL without a usable driver, say) is passed over
instead of failing half-way through a video.

Deliberate deviation: a ``MUJOCO_GL`` the user set is taken as it is, without
a probe, so that a user who knows their machine pays nothing; if it does not
work, rendering fails and its error carries :data:`OFFSCREEN_HINT`.
"""

from __future__ import annotations

import ctypes.util
import os
import subprocess
import sys

from rmdsl.errors import RmdslError

__all__ = ["BACKENDS", "OFFSCREEN_HINT", "choose_gl_backend"]

#: Candidate ``MUJOCO_GL`` values, in the order tried, with the library each loads.
BACKENDS = (("egl", "EGL"), ("osmesa", "OSMesa"))

#: What to install (or set) when no backend works; every rendering error ends with it.
OFFSCREEN_HINT = (
    "MuJoCo videos need an offscreen renderer: EGL (an EGL-capable GPU driver, or Mesa's libegl1 with "
    "libgl1-mesa-dri) or OSMesa (apt-get install libosmesa6); rmc eval picks whichever works, "
    "or set MUJOCO_GL=egl|osmesa yourself."
)

_PROBE = "import mujoco; c = mujoco.GLContext(16, 16); c.make_current(); c.free()"
_PROBE_TIMEOUT = 60  # seconds; importing MuJoCo on a loaded machine takes a few


def _works(backend: str) -> tuple[bool, str]:
    """Whether a child interpreter with ``MUJOCO_GL=backend`` gets a GL context; the last line of its error."""
    env = dict(os.environ, MUJOCO_GL=backend)
    if backend == "osmesa":
        env.setdefault("PYOPENGL_PLATFORM", "osmesa")
    try:
        done = subprocess.run(
            [sys.executable, "-c", _PROBE], env=env, capture_output=True, text=True, timeout=_PROBE_TIMEOUT
        )
    except (OSError, subprocess.TimeoutExpired) as exc:
        return False, str(exc)
    lines = done.stderr.strip().splitlines()
    return done.returncode == 0, lines[-1] if lines else f"exit status {done.returncode}"


def choose_gl_backend() -> str:
    """Sets ``MUJOCO_GL`` to the first backend that gives a context here, and returns it.

    A ``MUJOCO_GL`` already set is returned unchanged (see the module
    docstring). When MuJoCo is already imported the choice can no longer
    change anything; the variable is left alone and its value returned.

    Raises:
        RmdslError: No backend works; the message says what each attempt gave
            and what to install (:data:`OFFSCREEN_HINT`).
    """
    if os.environ.get("MUJOCO_GL"):
        return os.environ["MUJOCO_GL"]
    if "mujoco" in sys.modules:
        return ""
    tried = []
    for backend, lib in BACKENDS:
        if not ctypes.util.find_library(lib):
            tried.append(f"{backend}: lib{lib} not installed")
            continue
        ok, detail = _works(backend)
        if ok:
            os.environ["MUJOCO_GL"] = backend
            if backend == "osmesa":
                os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")
            return backend
        tried.append(f"{backend}: {detail}")
    raise RmdslError(f"no offscreen renderer works here ({'; '.join(tried)}). {OFFSCREEN_HINT}")
