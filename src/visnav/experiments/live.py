"""A mission logged for the Rerun viewer as it happens (``--rerun``).

Optional: it needs the ``rerun-sdk`` package (``pip install 'visnav[rerun]'``)
and nothing else in visnav does. :class:`LiveLog` writes a recording, to a
``.rrd`` file that ``rerun FILE`` opens, or straight to a viewer already
running on this machine (``connect``), on the simulated-time timeline
``sim_time``:

* ``camera/image``: every frame the robot captures;
* ``map/views``: the memory's views (base positions in the memory frame M,
  static), ``map/plan``: the checkpoints of the current plan,
  ``map/robot``: the navigator's estimate of the base pose in M (position
  and heading), ``map/fixes``: the poses that registrations fixed;
* ``log``: what the navigator says (localization answers, detours, replans).

:class:`LiveRobot` wraps any :class:`~visnav.robot.Robot` to log its frames
and the estimated pose; the navigator's ``on_plan`` and ``on_fix`` hooks
and its progress messages give the rest.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from visnav.errors import InvalidInputError

__all__ = ["LiveLog", "LiveRobot", "CONNECT"]

#: ``--rerun connect``: send to a Rerun viewer already running here (``rerun`` in a shell)
CONNECT = "connect"


class LiveLog:
    """One recording. ``target`` is a ``.rrd`` path or :data:`CONNECT`."""

    def __init__(self, target: str | Path, application: str = "visnav"):
        try:
            import rerun as rr  # noqa: PLC0415
        except ImportError as exc:
            raise InvalidInputError("--rerun needs the optional rerun-sdk package: pip install 'visnav[rerun]'") from exc
        self.rr = rr
        self.rec = rr.RecordingStream(application)
        if str(target) == CONNECT:
            self.rec.connect_grpc()
        else:
            p = Path(target)
            if p.suffix != ".rrd":
                raise InvalidInputError(f"--rerun takes a .rrd file or '{CONNECT}', got {target}")
            p.parent.mkdir(parents=True, exist_ok=True)
            self.rec.save(str(p))
        self.target = str(target)
        self._fixes: list[list[float]] = []

    def at(self, t_s: float) -> None:
        """Log what follows at simulated time ``t_s`` (s)."""
        self.rec.set_time("sim_time", duration=float(t_s))

    def views(self, xy_M: np.ndarray) -> None:
        """The memory's view positions, (N, 2) m in M (static)."""
        self.rec.log("map/views", self.rr.Points2D(np.asarray(xy_M, float).reshape(-1, 2), radii=0.03,
                                                   colors=[150, 150, 150]), static=True)

    def frame(self, image: np.ndarray) -> None:
        """One camera image, (H, W, 3) uint8 RGB."""
        self.rec.log("camera/image", self.rr.Image(np.asarray(image)))

    def pose(self, pose_M: np.ndarray) -> None:
        """The estimated base pose (3,) (x, y m, theta rad) in M."""
        x, y, th = (float(v) for v in pose_M[:3])
        self.rec.log("map/robot", self.rr.Arrows2D(origins=[[x, y]], vectors=[[0.3 * math.cos(th), 0.3 * math.sin(th)]],
                                                   colors=[30, 120, 220]))

    def plan(self, views: list[int], xy_M: np.ndarray) -> None:
        """The current plan: its views and their base positions ((N, 2) m in M)."""
        pts = np.asarray(xy_M, float).reshape(-1, 2)
        self.rec.log("map/plan", self.rr.LineStrips2D([pts], colors=[230, 120, 20]))
        self.text(f"plan through views {views}")

    def fix(self, pose_M: np.ndarray) -> None:
        """A pose a registration fixed, (3,) in M; all fixes so far are drawn."""
        self._fixes.append([float(pose_M[0]), float(pose_M[1])])
        self.rec.log("map/fixes", self.rr.Points2D(self._fixes, radii=0.02, colors=[40, 170, 60]))

    def text(self, message: str) -> None:
        self.rec.log("log", self.rr.TextLog(message))

    def close(self) -> None:
        self.rec.flush()
        if self.target != CONNECT:
            self.rec.disconnect()


class LiveRobot:
    """A :class:`~visnav.robot.Robot` that logs each frame it captures, and
    the pose ``pose_M()`` returns (None before the first fix), to ``log``."""

    def __init__(self, robot, log: LiveLog, pose_M=None):
        self._r, self.log, self.pose_M = robot, log, pose_M

    def __getattr__(self, name):
        return getattr(self._r, name)

    def capture(self):
        frame = self._r.capture()
        self.log.at(self._r.time())
        self.log.frame(frame.image)
        pose = self.pose_M() if self.pose_M is not None else None
        if pose is not None:
            self.log.pose(pose)
        return frame
