"""Explore a simulated lab from its camera, then drive back to a stored view:
the public API end to end. Usage: python explore_then_navigate.py [OUT_DIR] [SIM_SECONDS]"""

import sys
from pathlib import Path

from visnav import ExplorerConfig, SimRobot, SimWorld, TemplateFloor, VisualExperience, explore, navigate

out = Path(sys.argv[1] if len(sys.argv) > 1 else "out/example")
seconds = float(sys.argv[2]) if len(sys.argv) > 2 else 300.0
out.mkdir(parents=True, exist_ok=True)

with SimWorld("lab-open", 2) as world:
    robot = SimRobot(world, 1)  # a Robot: camera, encoders, sonar ring, bumper, pan-tilt head
    floor = TemplateFloor()
    floor.set_template(robot.capture().image)  # the floor in front of the robot at the start (Ch. 3)
    m = robot.camera_mount
    memory = VisualExperience.create(out / "memory.sqlite", robot.intrinsics, camera_height_m=m.height_m,
                                     camera_tilt_rad=m.tilt_rad, camera_forward_m=m.forward_m, overwrite=True)
    explored, _ = explore(robot, memory, floor.segment, ExplorerConfig(max_sim_time_s=seconds))
    memory.build_index()  # appearance models and visual words, stored with the views
    print(f"explored: {explored.views} views at {explored.places} places ({explored.reason})")

    goal = memory.view_ids[0]  # the first view stored, where the robot started
    trip = navigate(robot, memory, goal)
    print(f"navigated to view {goal}: {trip.reason}, {trip.path_length_m:.1f} m driven")
    memory.close()
