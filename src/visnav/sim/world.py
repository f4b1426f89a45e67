"""A MuJoCo world: model, physics state, rendering and the walking person.

:class:`SimWorld` owns the MuJoCo objects. The robot's view of it is
:class:`~visnav.sim.robot.SimRobot`; the evaluator's is
:class:`~visnav.sim.oracle.Oracle`. MuJoCo is addressed by names only.
"""

from __future__ import annotations

import contextlib
import math

import numpy as np

from visnav.errors import InvalidInputError
from visnav.sim.config import RobotConfig, WorldOptions
from visnav.sim.gl import import_mujoco
from visnav.sim.layouts import WorldSpec, make_world, relight
from visnav.sim.mjcf import CEILING_GEOM_GROUP, ROBOT_GEOM_GROUP, assets, lamp_look, world_xml

__all__ = ["SimWorld"]

PERSON_SPEED = 0.5  # m/s
PERSON_RADIUS = 0.2  # m, the body capsule's (see visnav.sim.mjcf)
PERSON_PATIENCE_S = 3.0  # a yielding person waits this long for the robot, then turns back


class SimWorld:
    """A built world with the robot at its start pose.

    Parameters
    ----------
    layout, seed, options
        Passed to :func:`~visnav.sim.layouts.make_world` (ignored when
        ``spec`` is given).
    robot_config : RobotConfig, optional
    spec : WorldSpec, optional
        A ready spec, e.g. one edited by a test.
    rendering : bool
        Probe the GL backend (set False for physics-only use).
    """

    def __init__(
        self,
        layout: str = "lab-open",
        seed: int = 0,
        options: WorldOptions | None = None,
        *,
        robot_config: RobotConfig | None = None,
        spec: WorldSpec | None = None,
        rendering: bool = True,
    ):
        self.robot_config = robot_config or RobotConfig()
        self.robot_config.camera.validate()
        self.spec = spec if spec is not None else make_world(layout, seed, options)
        self.mj = import_mujoco(rendering=rendering)
        cam = self.robot_config.camera
        xml = world_xml(self.spec, self.robot_config, width=cam.width, height=cam.height)
        self.model = self.mj.MjModel.from_xml_string(xml, assets(self.spec))
        # sensors (the sonar rays) are computed on demand only: see sensors_enabled()
        self.model.opt.disableflags |= int(self.mj.mjtDisableBit.mjDSBL_SENSOR)
        self.data = self.mj.MjData(self.model)
        self._renderers: dict[tuple[int, int], object] = {}
        self._geom_labels: np.ndarray | None = None
        self.reset()

    # ------------------------------------------------------------------ names
    def joint_qpos_adr(self, name: str) -> int:
        return int(self.model.jnt_qposadr[self.mj.mj_name2id(self.model, self.mj.mjtObj.mjOBJ_JOINT, name)])

    def joint_dof_adr(self, name: str) -> int:
        return int(self.model.jnt_dofadr[self.mj.mj_name2id(self.model, self.mj.mjtObj.mjOBJ_JOINT, name)])

    def actuator_id(self, name: str) -> int:
        return int(self.mj.mj_name2id(self.model, self.mj.mjtObj.mjOBJ_ACTUATOR, name))

    def sensor(self, name: str) -> np.ndarray:
        """A sensor's reading by name (a view into ``data.sensordata``)."""
        return self.data.sensor(name).data

    @contextlib.contextmanager
    def sensors_enabled(self):
        """Within this block MuJoCo computes sensors (call ``mj_forward`` to
        fill ``data.sensordata``). The world steps without its sensor stage:
        the sonar ring's rays would be cast on every 2 ms step otherwise
        (60 rays cost 0.04 ms a step)."""
        bit = int(self.mj.mjtDisableBit.mjDSBL_SENSOR)
        self.model.opt.disableflags &= ~bit
        try:
            yield
        finally:
            self.model.opt.disableflags |= bit

    def body_id(self, name: str) -> int:
        return int(self.mj.mj_name2id(self.model, self.mj.mjtObj.mjOBJ_BODY, name))

    # ------------------------------------------------------------------ state
    def reset(self, start_pose: tuple[float, float, float] | None = None) -> None:
        """Back to time 0 with the robot at ``start_pose`` (default: the spec's)."""
        self.mj.mj_resetData(self.model, self.data)
        x, y, th = start_pose if start_pose is not None else self.spec.start_pose
        adr = self.joint_qpos_adr("robot_root")
        self.data.qpos[adr : adr + 3] = (x, y, self.robot_config.wheel_radius_m)
        self.data.qpos[adr + 3 : adr + 7] = (math.cos(th / 2), 0.0, 0.0, math.sin(th / 2))
        tilt = math.radians(self.robot_config.camera.tilt_deg)
        self.data.qpos[self.joint_qpos_adr("tilt")] = tilt
        self.data.ctrl[self.actuator_id("tilt")] = tilt
        self._person_s = 0.0  # arc length walked along the back-and-forth path (m)
        self._person_t = 0.0
        self._person_waited = 0.0
        self._update_person()
        self.mj.mj_forward(self.model, self.data)
        # let the base settle on its wheels and casters
        for _ in range(50):
            self.mj.mj_step(self.model, self.data)
        self.data.time = 0.0

    def place_robot(self, base_pose, pan_rad: float = 0.0, tilt_rad: float | None = None) -> None:
        """Put the robot at ``base_pose`` (x, y, theta) with the head at
        (pan, tilt) kinematically -- no physics step, time unchanged -- for
        rendering views at chosen poses (experiments only; a mission moves
        the robot with ``SimRobot.drive``)."""
        x, y, th = map(float, base_pose)
        adr = self.joint_qpos_adr("robot_root")
        self.data.qpos[adr : adr + 3] = (x, y, self.robot_config.wheel_radius_m)
        self.data.qpos[adr + 3 : adr + 7] = (math.cos(th / 2), 0.0, 0.0, math.sin(th / 2))
        self.data.qvel[:] = 0.0
        tilt = math.radians(self.robot_config.camera.tilt_deg) if tilt_rad is None else float(tilt_rad)
        for joint, value in (("pan", float(pan_rad)), ("tilt", tilt)):
            self.data.qpos[self.joint_qpos_adr(joint)] = value
            self.data.ctrl[self.actuator_id(joint)] = value
        self.mj.mj_forward(self.model, self.data)

    def _update_person(self) -> None:
        """Move the person along its back-and-forth path to the current time.

        A yielding person (``WorldOptions.person_yields``) does not advance
        while the robot's base is ahead of it on its way: within the sum of
        both radii plus 0.1 m across its line of walking, and less than the
        yield distance ahead, surface to surface. After waiting
        ``PERSON_PATIENCE_S`` it turns back and walks the other way.
        """
        path = self.spec.person_path
        if path is None:
            return
        (x0, y0), (x1, y1) = path
        length = math.hypot(x1 - x0, y1 - y0)
        dt, self._person_t = self.data.time - self._person_t, self.data.time
        s = self._person_s % (2 * length)
        forward = s <= length
        f = s / length if forward else 2 - s / length
        px, py = x0 + f * (x1 - x0), y0 + f * (y1 - y0)
        opts = self.spec.options
        blocked = opts.person_yields and self._robot_in_the_way(px, py, (x1 - x0, y1 - y0), forward)
        self._person_waited = self._person_waited + dt if blocked else 0.0
        if blocked and self._person_waited > PERSON_PATIENCE_S:  # give up and walk back the other way
            s, self._person_waited, blocked = 2 * length - s, 0.0, False
        if dt > 0 and not blocked:
            self._person_s = s + PERSON_SPEED * dt
            s = self._person_s % (2 * length)
            f = s / length if s <= length else 2 - s / length
            px, py = x0 + f * (x1 - x0), y0 + f * (y1 - y0)
        mocap = int(self.model.body_mocapid[self.body_id("person")])
        self.data.mocap_pos[mocap] = (px, py, 0.0)

    def _robot_in_the_way(self, px: float, py: float, direction, forward: bool) -> bool:
        adr = self.joint_qpos_adr("robot_root")
        rx, ry = self.data.qpos[adr], self.data.qpos[adr + 1]
        n = math.hypot(*direction)
        dx, dy = (direction[0] / n, direction[1] / n) if forward else (-direction[0] / n, -direction[1] / n)
        ahead = (rx - px) * dx + (ry - py) * dy
        across = abs((rx - px) * dy - (ry - py) * dx)
        reach = PERSON_RADIUS + self.robot_config.base_radius_m
        return across < reach + 0.1 and 0.0 < ahead < reach + self.spec.options.person_yield_distance_m

    def step(self, n: int = 1) -> None:
        """Advance the physics by ``n`` steps of the model's timestep."""
        for _ in range(n):
            self._update_person()
            self.mj.mj_step(self.model, self.data)

    @property
    def timestep(self) -> float:
        return float(self.model.opt.timestep)

    @property
    def time(self) -> float:
        return float(self.data.time)

    # ------------------------------------------------------------------ rendering
    def set_lighting(self, preset: str) -> None:
        """Switch to another lighting preset in place (one of
        ``LIGHTING_PRESETS``), without compiling the world again.

        Sets the lamps' diffuse light, the lamp panels' material and the
        headlight's ambient term in ``model`` as :func:`~visnav.sim.layouts.make_world`
        would for that preset (:func:`~visnav.sim.layouts.relight`); the
        renders then equal those of a world built with it. A new lab world
        with its renderer costs about 2 s here (2026-12-16), most of it the
        renderer's texture upload.
        """
        spec = relight(self.spec, preset)
        mj, m = self.mj, self.model
        for li in spec.lights:
            diffuse, material = lamp_look(li)
            m.light_diffuse[mj.mj_name2id(m, mj.mjtObj.mjOBJ_LIGHT, li.name)] = diffuse
            m.geom_matid[mj.mj_name2id(m, mj.mjtObj.mjOBJ_GEOM, f"lamp/{li.name}")] = \
                mj.mj_name2id(m, mj.mjtObj.mjOBJ_MATERIAL, material)
        m.vis.headlight.ambient[:] = spec.ambient
        self.spec = spec

    def renderer(self, width: int, height: int, *, segmentation: bool = False):
        """The ``mujoco.Renderer`` of this world for ``width`` x ``height``
        pixels, switched to segmentation (geom ids) or to colour."""
        key = (int(width), int(height))
        buf = (int(self.model.vis.global_.offwidth), int(self.model.vis.global_.offheight))
        if not (0 < key[0] <= buf[0] and 0 < key[1] <= buf[1]):
            raise InvalidInputError(f"render size {width}x{height} is outside 1x1 .. {buf[0]}x{buf[1]} for this world")
        if key not in self._renderers:
            # one renderer a size serves colour and segmentation: each uploads the world's textures
            # (about 100 MB in a lab), 1.6 s a renderer with EGL here (2026-12-16)
            self._renderers[key] = self.mj.Renderer(self.model, height=int(height), width=int(width))
        r = self._renderers[key]
        if segmentation:
            r.enable_segmentation_rendering()
        else:
            r.disable_segmentation_rendering()
        return r

    def _scene_option(self, *, show_robot: bool, show_ceiling: bool):
        opt = self.mj.MjvOption()
        opt.geomgroup[ROBOT_GEOM_GROUP] = 1 if show_robot else 0
        opt.geomgroup[CEILING_GEOM_GROUP] = 1 if show_ceiling else 0
        opt.flags[self.mj.mjtVisFlag.mjVIS_RANGEFINDER] = 0
        return opt

    def render(self, camera="head", width: int | None = None, height: int | None = None, *, segmentation: bool = False,
               show_robot: bool = False, show_ceiling: bool = True) -> np.ndarray:
        """Render a camera (a name, or an ``MjvCamera``).

        Returns ``(H, W, 3)`` uint8 RGB, or with ``segmentation`` an
        ``(H, W)`` int32 array of geom ids (-1 for background). The robot's
        own geoms are hidden by default (the head camera never sees them).
        """
        cam = self.robot_config.camera
        w, h = width or cam.width, height or cam.height
        r = self.renderer(w, h, segmentation=segmentation)
        r.update_scene(self.data, camera=camera, scene_option=self._scene_option(show_robot=show_robot, show_ceiling=show_ceiling))
        out = r.render()
        if segmentation:
            ids = out[..., 0].astype(np.int32)
            ids[out[..., 1] != int(self.mj.mjtObj.mjOBJ_GEOM)] = -1
            return ids
        return out

    def overview_camera(self):
        """A free camera looking straight down on the whole world."""
        cam = self.mj.MjvCamera()
        cam.type = self.mj.mjtCamera.mjCAMERA_FREE
        xmin, ymin, xmax, ymax = self.spec.bounds
        cam.lookat[:] = ((xmin + xmax) / 2, (ymin + ymax) / 2, 0.0)
        cam.elevation = -90.0
        cam.azimuth = 90.0
        fovy = float(self.model.vis.global_.fovy)
        extent = max(xmax - xmin, (ymax - ymin) * 4 / 3) / 2 + 0.3
        cam.distance = extent / math.tan(math.radians(fovy) / 2) * 0.78
        return cam

    def geom_labels(self) -> np.ndarray:
        """Oracle class per geom id: 0 floor, 1 wall, 2 object, 3 ceiling, 4 robot."""
        if self._geom_labels is None:
            labels = np.full(self.model.ngeom, 2, dtype=np.int8)
            for g in range(self.model.ngeom):
                name = self.mj.mj_id2name(self.model, self.mj.mjtObj.mjOBJ_GEOM, g) or ""
                head = name.split("/")[0]
                labels[g] = {"floor": 0, "wall": 1, "poster": 1, "door": 1, "ceiling": 3, "lamp": 3, "robot": 4}.get(head, 2)
            self._geom_labels = labels
        return self._geom_labels

    def close(self) -> None:
        for r in self._renderers.values():
            r.close()
        self._renderers.clear()

    def __enter__(self) -> "SimWorld":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self):  # renderers hold GL contexts
        try:
            self.close()
        except Exception:
            pass
