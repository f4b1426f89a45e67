"""Figures a person looks at: floor maps with routes and camera poses, view mosaics."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from visnav.sim.layouts import WorldSpec  # noqa: E402

__all__ = ["draw_floor_map", "save_mosaic"]

_KIND_COLOURS = {
    "workstation": "#8c6d46",
    "desk": "#8c6d46",
    "chair": "#3b5b92",
    "table": "#a0784c",
    "cabinet": "#666666",
    "box": "#c08a3e",
    "bench": "#7a5230",
    "bin": "#555555",
}


def draw_floor_map(spec: WorldSpec, ax=None, *, items: bool = True):
    """Draw the floor (free white, blocked grey) and the furniture footprints.

    Returns the matplotlib axes (world metres, x right, y up).
    """
    if ax is None:
        _, ax = plt.subplots(figsize=(7, 7))
    xmin, ymin, xmax, ymax = spec.grid_bounds()
    img = np.where(spec.free_mask(), 1.0, np.where(spec.floor_mask(), 0.75, 0.35))
    ax.imshow(img, origin="lower", extent=(xmin, xmax, ymin, ymax), cmap="gray", vmin=0, vmax=1, interpolation="nearest")
    if items:
        for it in spec.items:
            col = _KIND_COLOURS.get(it.kind, "#888888")
            for b in it.boxes:
                c, s = math.cos(b.yaw), math.sin(b.yaw)
                hx, hy = b.half[0], b.half[1]
                corners = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy], [-hx, -hy]])
                xy = corners @ np.array([[c, s], [-s, c]]) + np.array(b.center[:2])
                ax.plot(xy[:, 0], xy[:, 1], color=col, lw=0.6)
    if spec.person_path is not None:
        (x0, y0), (x1, y1) = spec.person_path
        ax.plot([x0, x1], [y0, y1], "--", color="#cc3366", lw=1.2, label="person walk")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    return ax


def floor_legend_handles() -> list:
    """Legend entries for what :func:`draw_floor_map` draws: free floor,
    floor under furniture, walls and outside, furniture outlines."""
    from matplotlib.lines import Line2D  # noqa: PLC0415
    from matplotlib.patches import Patch  # noqa: PLC0415

    return [Patch(facecolor="white", edgecolor="#999999", label="free floor"),
            Patch(facecolor=plt.cm.gray(0.75), label="floor under furniture"),
            Patch(facecolor=plt.cm.gray(0.35), label="walls, outside"),
            Line2D([], [], color=_KIND_COLOURS.get("desk", "#888888"), lw=1, label="furniture outline")]


def save_mosaic(images: list[np.ndarray], captions: list[str], path: str | Path, cols: int = 6) -> Path:
    """Save a grid of images with captions as a PNG."""
    n = max(1, len(images))
    cols = max(1, min(cols, n))
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(2.4 * cols, 2.0 * rows), squeeze=False)
    for k, ax in enumerate(axes.flat):
        ax.axis("off")
        if k < len(images):
            ax.imshow(images[k])
            ax.set_title(captions[k], fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)
