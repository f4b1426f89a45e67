"""The examples run as a user would run them."""

import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def test_the_real_robot_adapter_implements_the_protocol_and_its_odometry_closes_a_square():
    sys.path.insert(0, str(EXAMPLES))
    try:
        import math

        import numpy as np

        from real_robot_adapter import FakeHardware, MyRobot
        from visnav.robot import Robot
    finally:
        sys.path.remove(str(EXAMPLES))
    robot = MyRobot(FakeHardware())
    assert isinstance(robot, Robot)
    for _ in range(4):
        robot.drive(0.25, 0.0, 4.0)
        robot.drive(0.0, math.pi / 8, 4.0)
    assert np.allclose(robot.odometry(), [0.0, 0.0, 0.0], atol=1e-3)
    frame = robot.capture()
    assert frame.image.shape == (240, 320, 3) and frame.image.dtype == np.uint8
    robot.drive(1.0, 5.0, 0.1)  # clipped to the speed limits
    assert robot.drive(1.0, 5.0, 0.1).v_mps == 0.3
    proc = subprocess.run([sys.executable, str(EXAMPLES / "real_robot_adapter.py")], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0 and "odometry after a 1 m square" in proc.stdout, proc.stderr


def test_explore_then_navigate_is_short():
    assert len((EXAMPLES / "explore_then_navigate.py").read_text().splitlines()) < 40


@pytest.mark.slow
def test_explore_then_navigate_through_the_public_api(tmp_path, gl_backend):
    proc = subprocess.run([sys.executable, str(EXAMPLES / "explore_then_navigate.py"), str(tmp_path), "90"],
                          capture_output=True, text=True, timeout=1200)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "explored:" in proc.stdout and "navigated to view" in proc.stdout
    assert ": reached," in proc.stdout.split("navigated to view")[1]  # the navigator's own verdict
    assert (tmp_path / "memory.sqlite").stat().st_size > 10_000
