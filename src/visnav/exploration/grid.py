"""The explorer's map of what its camera has seen (Sect. 3.3).

A grid over the floor in the odometry frame F (x, y in metres; cell (row,
col) = (y, x) from the grid's origin), with evidence counts: a cell is
*free* once the camera has seen it as floor more often than as obstacle,
*obstacle* once the free-space boundary or the sonar / bumper put an
obstacle there, and *unknown* otherwise. Horizons (the thesis's frontiers)
are the free cells next to unknown ones.

Views enter through :meth:`ExplorationMap.integrate_view`: each image
column's free-space boundary (from a floor mask) becomes a floor point by
eqs. 3.2-3.3 (:func:`~visnav.geometry.ground.floor_points`), the cells on
the ray from the camera to it are free, and the boundary cell is an
obstacle unless the floor ran on to the horizon or out of range (an open
boundary: floor continues, unknown).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from visnav.errors import InvalidInputError
from visnav.geometry.ground import floor_points, horizon_row
from visnav.geometry.pose import compose

__all__ = ["MapConfig", "ExplorationMap", "UNKNOWN", "FREE", "OBSTACLE"]

UNKNOWN, FREE, OBSTACLE = 0, 1, 2


@dataclass(frozen=True)
class MapConfig:
    resolution_m: float = 0.05
    size_m: float = 40.0
    max_range_m: float = 3.0
    horizon_margin_px: float = 6.0
    obstacle_weight: float = 3.0
    column_step: int = 4


class ExplorationMap:
    """Evidence grid, at first ``size_m`` square centred on frame F's
    origin; :meth:`grow` extends it where the robot comes near its edge."""

    def __init__(self, config: MapConfig | None = None):
        self.config = config or MapConfig()
        n = int(round(self.config.size_m / self.config.resolution_m))
        self.shape = (n, n)
        self.free_ev = np.zeros(self.shape, np.float32)
        self.occ_ev = np.zeros(self.shape, np.float32)
        #: frame-F (x, y) of the corner of cell (0, 0), m
        self.origin_xy = np.full(2, -self.config.size_m / 2.0)

    @property
    def extent_m(self) -> np.ndarray:
        """The grid's size (x, y) in metres."""
        return np.array([self.shape[1], self.shape[0]], float) * self.config.resolution_m

    def grow(self, xy, margin_m: float, step_m: float) -> bool:
        """Extend the grid by ``step_m`` (whole cells, unknown) on each side
        that points ``xy`` (N, 2; frame F) come within ``margin_m`` of,
        until none does; returns whether it grew. Cells keep their evidence
        and their frame-F place."""
        p = np.asarray(xy, float).reshape(-1, 2)
        res = self.config.resolution_m
        k = max(1, int(round(step_m / res)))
        grew = False
        while True:
            lo, hi = self.origin_xy, self.origin_xy + self.extent_m
            add_lo = (p.min(axis=0) - margin_m < lo).astype(int) * k  # cells to add below x, y
            add_hi = (p.max(axis=0) + margin_m >= hi).astype(int) * k
            if not (add_lo.any() or add_hi.any()):
                return grew
            pad = ((add_lo[1], add_hi[1]), (add_lo[0], add_hi[0]))  # rows are y, columns x
            self.free_ev = np.pad(self.free_ev, pad)
            self.occ_ev = np.pad(self.occ_ev, pad)
            self.shape = self.free_ev.shape
            self.origin_xy = self.origin_xy - add_lo * res
            grew = True

    # ------------------------------------------------------------ coordinates
    def cell(self, xy) -> tuple[np.ndarray, np.ndarray]:
        """(rows, cols) of points (N, 2) in frame F; raises if any lies off the map."""
        p = np.asarray(xy, float).reshape(-1, 2)
        c = np.floor((p[:, 0] - self.origin_xy[0]) / self.config.resolution_m).astype(int)
        r = np.floor((p[:, 1] - self.origin_xy[1]) / self.config.resolution_m).astype(int)
        if (r < 0).any() or (c < 0).any() or (r >= self.shape[0]).any() or (c >= self.shape[1]).any():
            w, h = self.extent_m
            raise InvalidInputError(f"a point lies outside the {w:.1f} x {h:.1f} m map")
        return r, c

    def contains(self, xy, margin_m: float = 0.0) -> np.ndarray:
        """Whether points (N, 2) of frame F lie on the map, at least
        ``margin_m`` inside its edge; bool (N,)."""
        p = np.asarray(xy, float).reshape(-1, 2)
        lo, hi = self.origin_xy + margin_m, self.origin_xy + self.extent_m - margin_m
        return ((p >= lo) & (p < hi)).all(axis=1)

    def center(self, r, c) -> np.ndarray:
        """Frame-F (x, y) of cell centres, shape (N, 2)."""
        res = self.config.resolution_m
        return np.column_stack([self.origin_xy[0] + (np.asarray(c) + 0.5) * res,
                                self.origin_xy[1] + (np.asarray(r) + 0.5) * res])

    # ------------------------------------------------------------ state
    def state(self) -> np.ndarray:
        """UNKNOWN / FREE / OBSTACLE per cell, uint8 (rows, cols)."""
        s = np.zeros(self.shape, np.uint8)
        w = self.config.obstacle_weight
        s[(self.free_ev > 0) & (self.free_ev >= w * self.occ_ev)] = FREE
        s[(self.occ_ev > 0) & (w * self.occ_ev > self.free_ev)] = OBSTACLE
        return s

    def mark_free_disc(self, xy, radius_m: float, weight: float = 1.0) -> None:
        """Free evidence in a disc (the floor under the robot, which it stands on);
        a negative ``weight`` takes back what a mark with its opposite gave."""
        r0, c0 = self.cell(xy)
        k = int(math.ceil(radius_m / self.config.resolution_m))
        rr, cc = np.mgrid[-k : k + 1, -k : k + 1]
        sel = rr**2 + cc**2 <= k * k
        self.free_ev[np.clip(r0[0] + rr[sel], 0, self.shape[0] - 1), np.clip(c0[0] + cc[sel], 0, self.shape[1] - 1)] += weight

    def mark_obstacle(self, xy, weight: float = 5.0) -> None:
        """Obstacle evidence at points (N, 2), e.g. a sonar echo or the bumper;
        points off the map are left out."""
        p = np.asarray(xy, float).reshape(-1, 2)
        p = p[self.contains(p)]
        if not len(p):
            return
        r, c = self.cell(p)
        np.add.at(self.occ_ev, (r, c), weight)

    def integrate_view(self, base_pose, pan_rad: float, mask: np.ndarray, K: np.ndarray, height_m: float,
                       tilt_rad: float, forward_m: float = 0.0) -> int:
        """Add one floor mask seen from ``base_pose`` (frame F) with the head at ``pan_rad``.

        Returns the number of image columns that gave a floor ray.
        """
        from visnav.vision.floor import floor_boundary  # noqa: PLC0415 - perception helper

        cols, rows = floor_boundary(mask, self.config.column_step)
        return self.integrate_boundary(base_pose, pan_rad, cols, rows, mask.shape[0], K, height_m, tilt_rad, forward_m)

    def integrate_boundary(self, base_pose, pan_rad: float, cols: np.ndarray, rows: np.ndarray, image_height: int,
                           K: np.ndarray, height_m: float, tilt_rad: float, forward_m: float = 0.0,
                           weight: float = 1.0) -> int:
        """:meth:`integrate_view` of a mask's free-space boundary
        (:func:`visnav.vision.floor.floor_boundary`: ``cols``, ``rows`` (M,)
        int) in an image ``image_height`` pixels high. ``weight`` scales the
        evidence; -1 takes back exactly what the same view added (the counts
        are whole numbers, exact in float32)."""
        cfg = self.config
        cam = compose(np.asarray(base_pose, float), [forward_m, 0.0, pan_rad])
        res = cfg.resolution_m
        hr = horizon_row(K, tilt_rad)
        bottom = np.column_stack([cols, np.full(len(cols), image_height - 1)]).astype(float)
        near, _ = floor_points(bottom, K, height_m, tilt_rad)
        ok = rows >= 0
        # columns whose bottom pixel is not floor: something stands closer than the nearest visible floor
        # (math's functions, element by element, as they always were: numpy's may differ in the last bit, and a
        # map cell more or less changes where an exploration goes)
        if (~ok).any():
            marks = []
            for x, y in near[~ok]:
                b, d = math.atan2(y, x), math.hypot(x, y)
                marks.append([cam[0] + d * math.cos(cam[2] + b), cam[1] + d * math.sin(cam[2] + b)])
            self.mark_obstacle(marks, weight)
        if not ok.any():
            return 0
        px = np.column_stack([cols[ok], np.maximum(rows[ok], math.ceil(hr + 1))]).astype(float)
        pts, valid = floor_points(px, K, height_m, tilt_rad)
        dist = np.where(valid, np.hypot(pts[:, 0], pts[:, 1]), np.inf)
        bearing = np.where(valid, np.arctan2(pts[:, 1], pts[:, 0]), -np.arctan((px[:, 0] - K[0, 2]) / K[0, 0]))
        # the boundary is open (floor goes on, nothing to mark) at the horizon or past the trusted range
        open_end = (px[:, 1] <= hr + cfg.horizon_margin_px) | (dist > cfg.max_range_m)
        dist = np.minimum(dist, cfg.max_range_m)
        # every ray at once: samples every half cell from the camera's foot to the boundary (the floor between
        # the foot and the bottom image row is taken as free when the bottom row itself is floor), each cell
        # counted once a ray
        step = res / 2
        counts = np.array([len(np.arange(0.0, d1, step)) for d1 in dist])
        ray = np.repeat(np.arange(len(dist)), counts)
        k = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
        cos_b = np.array([math.cos(cam[2] + b) for b in bearing])
        sin_b = np.array([math.sin(cam[2] + b) for b in bearing])
        s = k * step
        xy = np.column_stack([cam[0] + s * cos_b[ray], cam[1] + s * sin_b[ray]])
        on = self.contains(xy)  # floor seen past the map's edge is left out
        if on.any():
            r, c = self.cell(xy[on])
            n_cells = self.shape[0] * self.shape[1]
            key = np.unique(ray[on] * n_cells + r * self.shape[1] + c) % n_cells
            np.add.at(self.free_ev.reshape(-1), key, weight)
        closed = ~open_end
        if closed.any():
            e = dist[closed] + res / 2
            self.mark_obstacle(np.column_stack([cam[0] + e * cos_b[closed], cam[1] + e * sin_b[closed]]), weight)
        return int(ok.sum())

    # ------------------------------------------------------------ queries
    def frontier_clusters(self, min_cells: int = 6) -> list[np.ndarray]:
        """Groups of frontier cells (free, 4-adjacent to unknown), each (M, 2) of (row, col)."""
        s = self.state()
        unknown = s == UNKNOWN
        near_unknown = ndimage.binary_dilation(unknown, structure=ndimage.generate_binary_structure(2, 1))
        frontier = (s == FREE) & near_unknown
        lab, n = ndimage.label(frontier, structure=np.ones((3, 3)))
        out = []
        for k in range(1, n + 1):
            cells = np.argwhere(lab == k)
            if len(cells) >= min_cells:
                out.append(cells)
        return out

    def traversable(self, clearance_m: float, unknown_clearance_m: float = 0.1) -> np.ndarray:
        """Free cells at least ``clearance_m`` from every obstacle cell and
        ``unknown_clearance_m`` from every unknown one."""
        s = self.state()
        res = self.config.resolution_m
        d_obs = ndimage.distance_transform_edt(s != OBSTACLE) * res
        d_unk = ndimage.distance_transform_edt(s != UNKNOWN) * res
        return (s == FREE) & (d_obs >= clearance_m) & (d_unk >= unknown_clearance_m)

    def clearance(self) -> np.ndarray:
        """Distance (m) of each cell to the nearest obstacle cell (unknown cells ignored)."""
        return ndimage.distance_transform_edt(self.state() != OBSTACLE) * self.config.resolution_m

    def visible_unknown_m2(self, xy, max_range_m: float, n_rays: int = 72) -> float:
        """Unknown floor a camera turned all the way round at ``xy`` (frame
        F) could see within ``max_range_m``: the unknown cells met by
        ``n_rays`` rays that run over free and unknown cells and stop at
        the first obstacle cell or the map's edge (each cell counted once), m2."""
        s = self.state()
        res = self.config.resolution_m
        steps = np.arange(0.0, max_range_m, res / 2)
        ang = np.arange(n_rays) * (2 * math.pi / n_rays)
        p = np.asarray(xy, float).reshape(2)
        pts = p + steps[None, :, None] * np.stack([np.cos(ang), np.sin(ang)], 1)[:, None, :]  # (rays, steps, 2)
        c = np.floor((pts[..., 0] - self.origin_xy[0]) / res).astype(int)
        r = np.floor((pts[..., 1] - self.origin_xy[1]) / res).astype(int)
        inside = (r >= 0) & (c >= 0) & (r < self.shape[0]) & (c < self.shape[1])
        st = np.where(inside, s[np.clip(r, 0, self.shape[0] - 1), np.clip(c, 0, self.shape[1] - 1)], OBSTACLE)
        # a ray sees up to its first obstacle (or the edge)
        seen = np.cumsum(st == OBSTACLE, axis=1) == 0
        hit = seen & (st == UNKNOWN)
        cells = np.unique(r[hit] * self.shape[1] + c[hit])
        return float(len(cells) * res * res)

    def free_area_m2(self) -> float:
        return float((self.state() == FREE).sum() * self.config.resolution_m**2)
