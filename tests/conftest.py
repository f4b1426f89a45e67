"""Shared fixtures and domain-aware comparison helpers."""

from __future__ import annotations

import math

import numpy as np
import pytest


def assert_pose_close(a, b, *, pos_tol: float, ang_tol: float) -> None:
    """Planar poses (x, y, theta) equal within metres / radians."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    dpos = float(np.linalg.norm(a[:2] - b[:2]))
    dang = abs((a[2] - b[2] + math.pi) % (2 * math.pi) - math.pi)
    assert dpos <= pos_tol and dang <= ang_tol, f"poses differ by {dpos:.4f} m and {math.degrees(dang):.3f} deg: {a} vs {b}"


@pytest.fixture(scope="session")
def gl_backend() -> str:
    from visnav.errors import SimulatorUnavailableError
    from visnav.sim.gl import check_rendering

    try:
        return check_rendering()
    except SimulatorUnavailableError as exc:  # pragma: no cover - CI has EGL
        pytest.skip(f"no offscreen GL here: {exc}")
