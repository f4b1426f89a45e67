"""``visnav world show``: pictures of a world for a person to look at.

Writes ``map.png`` (floor map with furniture, start pose, person walk),
``overview.png`` (a top-down rendering without the ceiling), ``view_*.png``
(the robot's camera at the start pose, head panned to 0, 90, 180 and 270
degrees), ``labels_front.png`` (the oracle's floor / wall / object / ceiling
labels of the front view) and ``world.json``.
"""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np

from visnav.experiments.common import Progress, prepare_out_dir, versions, write_json
from visnav.experiments.figures import draw_floor_map
from visnav.sim.config import RobotConfig, WorldOptions, config_to_dict
from visnav.sim.oracle import Oracle
from visnav.sim.robot import SimRobot
from visnav.sim.world import SimWorld

__all__ = ["show_world"]

_LABEL_COLOURS = np.array([[90, 170, 90], [200, 200, 200], [200, 120, 40], [120, 160, 230], [230, 60, 60]], np.uint8)


def _save_rgb(path: Path, img: np.ndarray) -> None:
    cv2.imwrite(str(path), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))


def _plot_labels(image: np.ndarray, labels: np.ndarray, world: str, path: Path) -> None:
    """The front view beside the oracle's class of each of its pixels
    (:data:`visnav.sim.oracle.LABELS`), with a legend of the classes."""
    from matplotlib.patches import Patch  # noqa: PLC0415

    from visnav.experiments.figures import plt  # noqa: PLC0415
    from visnav.sim.oracle import LABELS  # noqa: PLC0415

    colour = np.zeros(labels.shape + (3,), np.uint8)
    known = labels < len(_LABEL_COLOURS)
    colour[known] = _LABEL_COLOURS[labels[known]]
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), layout="constrained")
    axes[0].imshow(image)
    axes[0].set_title("front view", fontsize=9)
    axes[1].imshow(colour)
    axes[1].set_title("ground-truth class of each pixel (oracle)", fontsize=9)
    for a in axes:
        a.set_xticks([])
        a.set_yticks([])
    present = sorted(int(v) for v in np.unique(labels))
    handles = [Patch(facecolor=(_LABEL_COLOURS[v] / 255.0) if v < len(_LABEL_COLOURS) else "black",
                     label=LABELS.get(v, str(v))) for v in present]
    fig.legend(handles=handles, loc="outside right center", fontsize=8, frameon=False)
    fig.suptitle(world, fontsize=10)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def show_world(layout: str, seed: int, out_dir: str | Path, *, options: WorldOptions | None = None,
               robot: RobotConfig | None = None, progress: bool = True) -> dict:
    """Render and save the pictures of one world; returns the world summary."""
    out = prepare_out_dir(out_dir)
    say = Progress("world", progress)
    world = SimWorld(layout, seed, options, robot_config=robot)
    oracle = Oracle(world)
    bot = SimRobot(world, 0)
    say(f"{layout} seed {seed}: {world.spec.floor_area_m2:.1f} m2 of floor, {len(world.spec.items)} pieces of furniture")

    import matplotlib.pyplot as plt  # noqa: PLC0415

    fig, ax = plt.subplots(figsize=(8, 7))
    draw_floor_map(world.spec, ax)
    x, y, th = world.spec.start_pose
    ax.arrow(x, y, 0.4 * math.cos(th), 0.4 * math.sin(th), width=0.03, color="k", length_includes_head=True)
    ax.set_title(f"{layout} seed {seed} ({world.spec.floor_area_m2:.0f} m$^2$), arrow = robot start")
    fig.tight_layout()
    fig.savefig(out / "map.png", dpi=120)
    plt.close(fig)

    _save_rgb(out / "overview.png", world.render(world.overview_camera(), 800, 600, show_ceiling=False, show_robot=True))
    tilt = bot.camera_mount.tilt_rad
    for deg in (0, 90, 180, 270):
        pan = math.radians(deg if deg <= 180 else deg - 360)
        bot.set_pan_tilt(pan, tilt)
        _save_rgb(out / f"view_pan{deg:03d}.png", bot.capture().image)
    bot.set_pan_tilt(0.0, tilt)
    _plot_labels(bot.capture().image, oracle.pixel_labels(), f"{layout} seed {seed}", out / "labels_front.png")
    summary = {
        "layout": layout,
        "seed": seed,
        "options": config_to_dict(world.spec.options),
        "floor_area_m2": world.spec.floor_area_m2,
        "bounds_m": world.spec.bounds,
        "furniture": [{"kind": it.kind, "pose": it.pose} for it in world.spec.items],
        "start_pose": world.spec.start_pose,
        "person_path": world.spec.person_path,
        "intrinsics": bot.intrinsics.to_dict(),
        "label_colours": {"floor": "green", "wall": "light grey", "object": "orange", "ceiling": "blue"},
        "versions": versions(),
    }
    write_json(out / "world.json", summary)
    world.close()
    say(f"pictures in {out}")
    return summary
