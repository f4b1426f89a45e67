"""Choosing MuJoCo's headless OpenGL backend.

MuJoCo reads ``MUJOCO_GL`` once, when it is first imported, so the choice has
to be made before that. :func:`import_mujoco` is the only place visnav imports
``mujoco`` for rendering: when ``MUJOCO_GL`` is unset it tries EGL, then
OSMesa, each in a short child process (a failing GL driver can abort a
process), and keeps the first that creates a context. If none works it raises
:class:`~visnav.errors.SimulatorUnavailableError` with what to install.
"""

from __future__ import annotations

import os
import subprocess
import sys
from types import ModuleType

from visnav.errors import SimulatorUnavailableError

__all__ = ["import_mujoco", "check_rendering", "BACKENDS"]

BACKENDS = ("egl", "osmesa")

_PROBE = (
    "import mujoco\n"
    "c = mujoco.GLContext(16, 16)\n"
    "c.make_current()\n"
    "c.free()\n"
)

_checked: str | None = None

_HINT = (
    "MuJoCo cannot render headless here: install EGL (Debian: apt-get install libegl1) "
    "or OSMesa (apt-get install libosmesa6), or set MUJOCO_GL to a backend that works"
)


def _probe(backend: str) -> tuple[bool, str]:
    env = dict(os.environ, MUJOCO_GL=backend)
    try:
        proc = subprocess.run(
            [sys.executable, "-c", _PROBE], env=env, capture_output=True, text=True, timeout=60
        )
    except (OSError, subprocess.TimeoutExpired) as exc:
        return False, str(exc)
    tail = (proc.stderr.strip().splitlines() or [""])[-1]
    return proc.returncode == 0, tail


def check_rendering() -> str:
    """Make sure an offscreen GL backend works; return its name.

    Honours an explicit ``MUJOCO_GL``; otherwise probes :data:`BACKENDS` in
    order and sets ``MUJOCO_GL`` to the first that works (child processes
    inherit it). The answer is cached for the process.

    Raises
    ------
    SimulatorUnavailableError
        When no backend can create a context.
    """
    global _checked
    if _checked is not None:
        return _checked
    wanted = os.environ.get("MUJOCO_GL", "").strip().lower()
    candidates = (wanted,) if wanted else BACKENDS
    reasons = []
    for backend in candidates:
        ok, why = _probe(backend)
        if ok:
            os.environ["MUJOCO_GL"] = backend
            _checked = backend
            return backend
        reasons.append(f"{backend}: {why or 'failed'}")
    raise SimulatorUnavailableError(f"{_HINT} (tried {'; '.join(reasons)})")


def import_mujoco(*, rendering: bool = True) -> ModuleType:
    """Import and return the ``mujoco`` module with a working GL backend.

    With ``rendering=False`` only physics is needed and no backend is probed
    (``MUJOCO_GL`` defaults to ``egl`` so that a later renderer can still
    start if it works).
    """
    if rendering:
        check_rendering()
    else:
        os.environ.setdefault("MUJOCO_GL", "egl")
    import mujoco  # noqa: PLC0415  (deliberately late: MUJOCO_GL must be set first)

    return mujoco
