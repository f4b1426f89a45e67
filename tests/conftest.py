"""Shared fixtures and domain-aware comparison helpers."""

from __future__ import annotations

import math
import os
import time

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


#: the longest tests (minutes each on two cores), longest first; the other ``slow`` tests follow them
LONGEST_FIRST = (
    "tests/exploration/test_explore.py::",  # two explorations sharing a classifier (xdist_group "explore")
    "tests/experiments/test_demo.py::test_demo_explores_then_navigates_to_a_goal_view",
    "tests/experiments/test_localization_eval.py::test_localization_report",
    "tests/appearance/test_retrieval.py::test_corridor_vpr_report",
)


def _start_rank(item) -> int:
    for rank, prefix in enumerate(LONGEST_FIRST):
        if item.nodeid.startswith(prefix):
            return rank
    return len(LONGEST_FIRST) if item.get_closest_marker("slow") is not None else len(LONGEST_FIRST) + 1


def pytest_collection_modifyitems(config, items):
    """Run the longest tests first, then the other whole-mission (``slow``)
    tests, then the rest, each kind in its collected order.

    With ``pytest -n N --dist loadgroup`` (scripts/test.sh) the tests go to
    the workers in this order, so the long missions start side by side on
    different cores instead of leaving one worker with a tail of them at the
    end (longest first: the classic rule for balancing jobs on machines).
    The order is the same on every worker, as xdist requires.
    """
    items[:] = sorted(items, key=_start_rank)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    """With ``VISNAV_TEST_TIMELINE=FILE``, append one line per test to FILE:
    worker, start and end (Unix seconds), node id, tab-separated. It shows
    how the tests were spread over the workers and which one ran last."""
    path = os.environ.get("VISNAV_TEST_TIMELINE")
    t0 = time.time()
    yield
    if path:
        worker = os.environ.get("PYTEST_XDIST_WORKER", "main")
        with open(path, "a", encoding="utf-8") as f:
            f.write(f"{worker}\t{t0:.1f}\t{time.time():.1f}\t{item.nodeid}\n")
