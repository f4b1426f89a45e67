"""visnav: vision-based robot navigation from an online visual experience.

The main objects, importable from here (each is imported on first use, so
``import visnav`` stays light and starts no simulator)::

    from visnav import SimWorld, SimRobot, VisualExperience, Localizer, explore, navigate

* the memory: :class:`VisualExperience` (views, graph, poses, one SQLite file);
* localization: :class:`Localizer` (retrieval and the floor check, read-only);
* missions: :func:`explore` (Ch. 3), :func:`navigate` / :class:`Navigator` (Ch. 4),
  :func:`servo_robot_to_view`;
* planning: :func:`view_path`;
* the robot: the :class:`Robot` protocol that a real robot implements, :class:`Frame`;
* the simulator: :class:`SimWorld`, :class:`SimRobot` (and :class:`Oracle`, the
  ground truth, for scoring only);
* experiments: :func:`run_stage` and the registry of stages.

Importing visnav also registers the Gymnasium environment ``visnav/NavWorld-v0``
(registration records an entry point only).
"""

from __future__ import annotations

import importlib

__version__ = "0.1.0"

from visnav.errors import VisnavError  # noqa: E402  (re-exported)

#: public name -> the module that defines it
_EXPORTS = {
    "VisualExperience": "visnav.memory.experience",
    "ExperienceConfig": "visnav.memory.experience",
    "Localizer": "visnav.localization",
    "Localization": "visnav.localization",
    "explore": "visnav.exploration.explorer",
    "ExplorerConfig": "visnav.exploration.explorer",
    "navigate": "visnav.navigation",
    "Navigator": "visnav.navigation",
    "NavigationConfig": "visnav.navigation",
    "servo_robot_to_view": "visnav.navigation.view_servo",
    "ViewServoConfig": "visnav.navigation.view_servo",
    "view_path": "visnav.planning",
    "Robot": "visnav.robot",
    "Frame": "visnav.robot",
    "FaultyRobot": "visnav.robot.faults",
    "IncrementalKernelPCA": "visnav.appearance.ikpca",
    "CameraMount": "visnav.robot",
    "TemplateFloor": "visnav.vision.floor",
    "SimWorld": "visnav.sim.world",
    "SimRobot": "visnav.sim.robot",
    "Oracle": "visnav.sim.oracle",
    "WorldOptions": "visnav.sim.config",
    "RobotConfig": "visnav.sim.config",
    "run_stage": "visnav.experiments.stage",
}


def __getattr__(name: str):
    if name in _EXPORTS:
        value = getattr(importlib.import_module(_EXPORTS[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'visnav' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *_EXPORTS])


def _register_envs() -> None:
    try:
        from gymnasium.envs.registration import register, registry
    except ImportError:  # gymnasium is a hard dependency; stay importable without it
        return
    if "visnav/NavWorld-v0" not in registry:
        # the environment truncates its episodes itself (max_episode_steps, and step after the end raises)
        register(id="visnav/NavWorld-v0", entry_point="visnav.sim.env:NavWorldEnv")


_register_envs()

__all__ = ["VisnavError", "__version__", *_EXPORTS]
