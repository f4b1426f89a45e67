"""The simulated world: MuJoCo indoor scenes, the robot in them, ground truth.

Only :mod:`visnav.experiments` and the tests use this package; missions are
handed a :class:`visnav.robot.Robot`.
"""

from visnav.sim.config import LIGHTING_PRESETS, CameraConfig, OdometryNoise, RobotConfig, SonarConfig, WorldOptions
from visnav.sim.layouts import LAYOUTS, WorldSpec, make_world
from visnav.sim.oracle import LABELS, Oracle
from visnav.sim.robot import SimRobot
from visnav.sim.world import SimWorld

__all__ = [
    "LAYOUTS",
    "LIGHTING_PRESETS",
    "LABELS",
    "CameraConfig",
    "OdometryNoise",
    "RobotConfig",
    "SonarConfig",
    "WorldOptions",
    "WorldSpec",
    "make_world",
    "Oracle",
    "SimRobot",
    "SimWorld",
]
