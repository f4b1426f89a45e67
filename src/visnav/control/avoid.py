"""Obstacle avoidance on the sonar ring, shared by every mission.

Both steps work on :meth:`visnav.robot.SonarReading.corridor_clearance`: the
free distance of the corridor a round body sweeps along a heading.

* :func:`drive_checked` drives straight a given distance, stopping where the
  corridor ahead (or behind, reversing) is shorter than a stop distance;
* :func:`free_heading` picks, among candidate headings, the one nearest a
  target whose corridor has enough room: a vector-field-histogram step
  (Borenstein and Koren 1991) over the sonars' echo points.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

from visnav.geometry.pose import wrap_angle
from visnav.robot import Robot, SonarReading

__all__ = ["drive_checked", "free_heading"]


def drive_checked(robot: Robot, v: float, distance_m: float, *, stop_m: float, body_radius_m: float,
                  margin_m: float = 0.0, period_s: float = 0.2) -> float:
    """Drive ``robot`` straight ``distance_m`` (m) at ``v`` (m/s; negative:
    backwards), one period of at most ``period_s`` at a time, stopping where
    the sonar ring finds less than ``stop_m`` free in the corridor the body
    (``body_radius_m`` plus ``margin_m`` either side) sweeps along the
    direction of travel, or on a bump. Returns the distance driven (m)."""
    heading = math.pi if v < 0 else 0.0
    done = 0.0
    while done < distance_m - 1e-6:
        if robot.sonar().corridor_clearance(body_radius_m, margin_m, heading) < stop_m:
            break
        dt = min(period_s, (distance_m - done) / abs(v))
        rep = robot.drive(v, 0.0, dt, stop_on_bump=True)
        done += abs(v) * rep.duration_s
        if rep.bumped:
            break
    return done


def free_heading(reading: SonarReading, target_rad: float, need_m: float, headings_rad: Iterable[float], *,
                 body_radius_m: float, margin_m: float = 0.0) -> float | None:
    """The heading (rad, base frame) nearest ``target_rad`` among
    ``headings_rad`` whose straight corridor has ``need_m`` free by the sonar
    ring (turning in place is safe: the chassis is round), or None."""
    for b in sorted(headings_rad, key=lambda b: abs(wrap_angle(b - target_rad))):
        if reading.corridor_clearance(body_radius_m, margin_m, b) >= need_m:
            return b
    return None
