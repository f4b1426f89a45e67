"""``visnav bench sim``: rendering and physics speed of the simulator.

Renders the robot's head camera in the default world while the robot turns
(so every frame differs), at 320x240 and 640x480, and counts raw ``mj_step``
calls per second. Writes ``render_fps_320x240``, ``render_fps_640x480`` and
``physics_steps_per_s`` (plus the machine and versions) to JSON.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

from visnav.experiments.common import Progress, versions, write_json
from visnav.sim.config import CameraConfig, RobotConfig
from visnav.sim.world import SimWorld

__all__ = ["bench_sim"]


def _render_fps(layout: str, seed: int, width: int, height: int, frames: int) -> float:
    world = SimWorld(layout, seed, robot_config=RobotConfig(camera=CameraConfig(width=width, height=height)))
    mj = world.mj
    for _ in range(5):  # warm-up: context creation, texture upload
        world.render()
    t0 = time.perf_counter()
    for _ in range(frames):
        world.step(10)
        mj.mj_forward(world.model, world.data)
        world.render()
    dt = time.perf_counter() - t0
    world.close()
    return frames / dt


def bench_sim(json_path: str | Path, *, layout: str = "lab-cluttered", seed: int = 0, frames: int = 300,
              physics_steps: int = 50_000, progress: bool = True) -> dict:
    """Measure and write the benchmark JSON; returns the result dict."""
    say = Progress("bench", progress)
    res = {}
    for w, h in ((320, 240), (640, 480)):
        fps = _render_fps(layout, seed, w, h, frames)
        res[f"render_fps_{w}x{h}"] = fps
        say(f"render {w}x{h}: {fps:.1f} frames/s")
    world = SimWorld(layout, seed, rendering=False)
    mj = world.mj
    t0 = time.perf_counter()
    for _ in range(physics_steps):
        mj.mj_step(world.model, world.data)
    res["physics_steps_per_s"] = physics_steps / (time.perf_counter() - t0)
    say(f"physics: {res['physics_steps_per_s']:.0f} steps/s")
    payload = {
        **res,
        "layout": layout,
        "seed": seed,
        "frames": frames,
        "physics_steps": physics_steps,
        "geoms": int(world.model.ngeom),
        "mujoco_gl": os.environ.get("MUJOCO_GL"),
        "cpu_count": os.cpu_count(),
        "versions": versions(),
    }
    if json_path is not None:
        write_json(json_path, payload)
    return payload
