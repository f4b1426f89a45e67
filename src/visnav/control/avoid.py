"""Obstacle avoidance on the sonar ring, shared by every mission.

Both steps work on :meth:`visnav.robot.SonarReading.corridor_clearance`: the
free distance of the corridor a round body sweeps along a heading.

* :func:`drive_checked` drives straight a given distance, stopping where the
  corridor ahead (or behind, reversing) is shorter than a stop distance;
* :func:`free_heading` picks, among candidate headings, the one nearest a
  target whose corridor has enough room: a vector-field-histogram step
  (Borenstein and Koren 1991) over the sonars' echo points;
* :class:`EchoMemory` keeps the echoes of the last seconds in the odometry
  frame, so that what the sonars saw on the way in still counts once it is
  too near or too low for them (a chair's 6 cm base beside the chassis) or
  while their echoes flicker: a short-term local map in the spirit of sonar
  occupancy grids (Elfes 1989), with no grid.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np

from visnav.errors import InvalidInputError
from visnav.geometry.pose import wrap_angle
from visnav.robot import Robot, SonarReading, corridor_clearance

__all__ = ["drive_checked", "free_heading", "EchoMemory", "EchoMemoryConfig", "Echoes"]


@dataclass(frozen=True)
class EchoMemoryConfig:
    """How long :class:`EchoMemory` keeps an echo point.

    Only echoes heard within ``near_m`` of the rim are kept: that is where
    a low obstacle drops out of the fans and where an echo flickers at the
    limit of a cone; farther away the sonars keep seeing what is there, and
    remembering it would smear each obstacle over the cone's width (a
    sonar places its echo on its axis) as the robot turns. An echo is
    forgotten ``keep_s`` seconds after it was heard (a person walks on),
    once the robot has driven ``keep_travel_m`` since (odometry drifts), or
    when it is farther than ``radius_m`` from the base centre.
    ``keep_s = 0`` turns the memory off (every check sees the current
    reading only).
    """

    keep_s: float = 2.0
    keep_travel_m: float = 0.6
    radius_m: float = 1.0
    near_m: float = 0.15

    def validate(self) -> None:
        for name in ("keep_s", "keep_travel_m", "radius_m", "near_m"):
            val = getattr(self, name)
            if not (math.isfinite(val) and val >= 0):
                raise InvalidInputError(f"echo memory {name} must be finite and >= 0, got {val}")


@dataclass(frozen=True)
class Echoes:
    """The obstacle points a check should respect: the current reading's
    echoes and the remembered ones, in the current base frame.

    ``points_base`` (N, 2) m, base frame; ``reading`` the sonar reading they
    were merged with. Offers the :class:`~visnav.robot.SonarReading` methods
    the avoidance steps use, so either can be passed to them.
    """

    points_base: np.ndarray
    reading: SonarReading

    def echoes_base(self) -> np.ndarray:
        return self.points_base

    def corridor_clearance(self, body_radius_m: float, margin_m: float = 0.0, heading_rad: float = 0.0) -> float:
        """As :meth:`SonarReading.corridor_clearance`, over the merged points."""
        if len(self.points_base) == 0:
            return self.reading.corridor_clearance(body_radius_m, margin_m, heading_rad)
        return corridor_clearance(self.points_base, body_radius_m, margin_m, heading_rad)


class EchoMemory:
    """Short-term memory of sonar echoes in the odometry frame ``F``.

    A sonar ring has blind spots: near the rim between two cones, and for
    a low obstacle (a chair's base) nearer than its downward fans reach. An
    obstacle seen on the way in stays in memory while it passes through
    them, and an echo that flickers from one reading to the next (a low
    edge at the limit of a fan) is not forgotten by one empty reading. Each
    :meth:`observe` adds the reading's echo points, forgets those that
    :class:`EchoMemoryConfig` says are stale, and returns all points in the
    current base frame.
    """

    def __init__(self, config: EchoMemoryConfig | None = None):
        self.cfg = config or EchoMemoryConfig()
        self.cfg.validate()
        self.reset()

    def reset(self) -> None:
        """Forget every echo (for example after the robot was carried)."""
        self._pts_F = np.zeros((0, 2))
        self._t = np.zeros(0)
        self._at_travel = np.zeros(0)
        self._travel_m = 0.0
        self._last_xy: np.ndarray | None = None

    def __len__(self) -> int:
        """The echoes remembered (those of the latest reading within ``near_m`` included)."""
        return len(self._t)

    def observe(self, reading: SonarReading, odom_F: np.ndarray, t_s: float) -> Echoes:
        """Add ``reading`` heard at odometry pose ``odom_F`` ((3,) x, y m,
        theta rad in ``F``) and time ``t_s`` (s); returns the current and
        remembered echo points in the base frame at ``odom_F``."""
        cfg = self.cfg
        x, y, th = (float(v) for v in np.asarray(odom_F, float)[:3])
        if self._last_xy is not None:
            self._travel_m += float(np.hypot(x - self._last_xy[0], y - self._last_xy[1]))
        self._last_xy = np.array([x, y])
        c, s = math.cos(th), math.sin(th)
        now = np.asarray(reading.echoes_base(), float).reshape(-1, 2)
        if cfg.keep_s <= 0:
            return Echoes(now, reading)
        ranges = np.array([r for r in reading.ranges_m if r is not None], float)  # in echoes_base's order
        near = now[ranges <= cfg.near_m] if len(ranges) == len(now) else now[:0]
        R = np.array([[c, -s], [s, c]])
        old = (self._pts_F - (x, y)) @ R  # F -> base: R^T (p - t)
        keep = ((float(t_s) - self._t <= cfg.keep_s) & (self._travel_m - self._at_travel <= cfg.keep_travel_m)
                & (np.hypot(old[:, 0], old[:, 1]) <= cfg.radius_m))
        self._pts_F = np.vstack([self._pts_F[keep], near @ R.T + (x, y)])
        self._t = np.concatenate([self._t[keep], np.full(len(near), float(t_s))])
        self._at_travel = np.concatenate([self._at_travel[keep], np.full(len(near), self._travel_m)])
        return Echoes(np.vstack([now, old[keep]]), reading)


def drive_checked(robot: Robot, v: float, distance_m: float, *, stop_m: float, body_radius_m: float,
                  margin_m: float = 0.0, period_s: float = 0.2,
                  sense: Callable[[], SonarReading | Echoes] | None = None) -> float:
    """Drive ``robot`` straight ``distance_m`` (m) at ``v`` (m/s; negative:
    backwards), one period of at most ``period_s`` at a time, stopping where
    the sonar ring finds less than ``stop_m`` free in the corridor the body
    (``body_radius_m`` plus ``margin_m`` either side) sweeps along the
    direction of travel, or on a bump. ``sense`` gives the points to check
    (default ``robot.sonar``; an :class:`EchoMemory`'s view also works).
    Returns the distance driven (m)."""
    heading = math.pi if v < 0 else 0.0
    sense = sense or robot.sonar
    done = 0.0
    while done < distance_m - 1e-6:
        if sense().corridor_clearance(body_radius_m, margin_m, heading) < stop_m:
            break
        dt = min(period_s, (distance_m - done) / abs(v))
        rep = robot.drive(v, 0.0, dt, stop_on_bump=True)
        done += abs(v) * rep.duration_s
        if rep.bumped:
            break
    return done


def free_heading(reading: SonarReading | Echoes, target_rad: float, need_m: float, headings_rad: Iterable[float], *,
                 body_radius_m: float, margin_m: float = 0.0) -> float | None:
    """The heading (rad, base frame) nearest ``target_rad`` among
    ``headings_rad`` whose straight corridor has ``need_m`` free by the sonar
    ring (turning in place is safe: the chassis is round), or None."""
    for b in sorted(headings_rad, key=lambda b: abs(wrap_angle(b - target_rad))):
        if reading.corridor_clearance(body_radius_m, margin_m, b) >= need_m:
            return b
    return None
