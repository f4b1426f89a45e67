"""Ground truth, for evaluation only.

No algorithm may read the :class:`Oracle`: missions are handed a
:class:`~visnav.robot.Robot`. Experiments and tests use the oracle to score
what the algorithms did (poses, floor coverage, floor segmentation) and, when
they play the human teacher of a teach-and-repeat route, to drive.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import ndimage

from visnav.geometry.pose import wrap_angle
from visnav.sim.layouts import GRID_RESOLUTION, WorldSpec
from visnav.sim.world import SimWorld

__all__ = ["Oracle", "LABELS"]

#: Per-pixel classes of :meth:`Oracle.pixel_labels`.
LABELS = {0: "floor", 1: "wall", 2: "object", 3: "ceiling", 4: "robot", 255: "none"}

# OpenCV camera axes expressed in MuJoCo's camera frame (x right, y up, z back).
_CV_FROM_MJCAM = np.diag([1.0, -1.0, -1.0])


class Oracle:
    """The simulator's ground truth about a :class:`SimWorld`."""

    def __init__(self, world: SimWorld):
        self.world = world
        self.spec: WorldSpec = world.spec

    # ---------------------------------------------------------------- poses
    def robot_pose(self) -> np.ndarray:
        """World pose ``(x, y, theta)`` of the base, shape ``(3,)``."""
        w = self.world
        adr = w.joint_qpos_adr("robot_root")
        x, y = w.data.qpos[adr : adr + 2]
        qw, qx, qy, qz = w.data.qpos[adr + 3 : adr + 7]
        yaw = math.atan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))
        return np.array([float(x), float(y), float(wrap_angle(yaw))])

    def world_from_camera(self) -> np.ndarray:
        """Pose of the head camera in the world, ``(4, 4)``, camera axes as
        OpenCV (x right, y down, z forward)."""
        w = self.world
        w.mj.mj_forward(w.model, w.data)
        cid = w.mj.mj_name2id(w.model, w.mj.mjtObj.mjOBJ_CAMERA, "head")
        T = np.eye(4)
        T[:3, :3] = w.data.cam_xmat[cid].reshape(3, 3) @ _CV_FROM_MJCAM
        T[:3, 3] = w.data.cam_xpos[cid]
        return T

    def camera_from_world(self) -> np.ndarray:
        """Inverse of :meth:`world_from_camera`, ``(4, 4)``."""
        T = self.world_from_camera()
        R, t = T[:3, :3], T[:3, 3]
        out = np.eye(4)
        out[:3, :3] = R.T
        out[:3, 3] = -R.T @ t
        return out

    def camera_pose_2d(self) -> np.ndarray:
        """Planar camera pose ``(x, y, heading)``: optical centre on the floor
        plane and the heading of the optical axis, shape ``(3,)``."""
        T = self.world_from_camera()
        z = T[:3, 2]
        return np.array([T[0, 3], T[1, 3], math.atan2(z[1], z[0])])

    def person_position(self) -> np.ndarray | None:
        """World (x, y) of the walking person, or None without one."""
        if self.spec.person_path is None:
            return None
        w = self.world
        mocap = int(w.model.body_mocapid[w.body_id("person")])
        return np.array(w.data.mocap_pos[mocap][:2], dtype=float)

    # ---------------------------------------------------------------- maps
    def occupancy_grid(self) -> tuple[np.ndarray, dict]:
        """Free floor of the static world.

        Returns
        -------
        free : bool array, shape (rows, cols)
            True where the floor is free up to the robot's height. Row ``i``
            spans world ``y`` in ``[ymin + i res, ymin + (i + 1) res]``, column
            ``j`` likewise in x.
        meta : dict
            ``resolution_m``, ``origin_xy`` (world x, y of the grid's corner).
        """
        xmin, ymin, _, _ = self.spec.grid_bounds()
        return self.spec.free_mask().copy(), {"resolution_m": GRID_RESOLUTION, "origin_xy": (xmin, ymin)}

    def accessible_grid(self, clearance_m: float | None = None) -> np.ndarray:
        """Floor the robot's centre can reach from its start, bool (rows, cols).

        Obstacles are grown by ``clearance_m`` (default: the robot's radius);
        the free cells connected to the start cell are returned.
        """
        c = self.world.robot_config.base_radius_m if clearance_m is None else clearance_m
        free = self.spec.free_mask()
        ok = ndimage.distance_transform_edt(free) * GRID_RESOLUTION > c
        lab, _ = ndimage.label(ok, structure=np.ones((3, 3)))
        r, col = self.spec.world_to_cell(self.spec.start_pose[0], self.spec.start_pose[1])
        if lab[r, col] == 0:
            return ok & False
        return lab == lab[r, col]

    def clearance_at(self, x: float, y: float) -> float:
        """Distance (m) from the world point (x, y) to the nearest wall or
        obstacle of the (possibly changed) world, on the occupancy grid
        (good to a cell, GRID_RESOLUTION); 0 inside one."""
        free = self.spec.free_mask()
        r, c = self.spec.world_to_cell(x, y)
        return float(ndimage.distance_transform_edt(free)[r, c] * GRID_RESOLUTION)

    # ---------------------------------------------------------------- views
    def pixel_labels(self, camera="head", width: int | None = None, height: int | None = None) -> np.ndarray:
        """Class of each pixel of a view, uint8 ``(H, W)``: see :data:`LABELS`."""
        ids = self.world.render(camera, width, height, segmentation=True)
        lut = self.world.geom_labels()
        out = np.full(ids.shape, 255, np.uint8)
        valid = ids >= 0
        out[valid] = lut[ids[valid]]
        return out

    def ray_cast(self, origin: np.ndarray, direction: np.ndarray, *, exclude_robot: bool = True) -> float | None:
        """Distance along a ray to the first surface (MuJoCo ``mj_ray``), or None."""
        w = self.world
        w.mj.mj_forward(w.model, w.data)
        geomid = np.array([-1], dtype=np.int32)
        d = np.asarray(direction, float)
        d = d / np.linalg.norm(d)
        dist = w.mj.mj_ray(w.model, w.data, np.asarray(origin, float), d, None, 1,
                           w.body_id("robot") if exclude_robot else -1, geomid)
        return None if dist < 0 else float(dist)
