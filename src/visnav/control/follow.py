"""One waypoint follower for every mission that drives a path.

:func:`follow_command` steers the base toward an aim point in its own frame:
above ``turn_in_place_deg`` of heading error it turns on the spot; otherwise
it drives forward at the cruise speed, slowed near the end of the path
(``approach_gain`` per metre left, plus ``min_speed_m_s``) and by
``cos(error) ** speed_cos_power``, steering with ``steer_gain`` per radian.
The explorer, the teach route and the navigator's feed-forward each run it
with their own :class:`FollowerGains`. :func:`advance` and
:func:`lookahead_point` pick the aim point on a polyline (pure pursuit).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from visnav.geometry.pose import wrap_angle

__all__ = ["FollowerGains", "advance", "follow_command", "heading_error", "lookahead_point"]


@dataclass(frozen=True)
class FollowerGains:
    """Gains of :func:`follow_command` (m, s, rad; degrees where the name says so).

    ``turn_in_place_deg`` None: never turn on the spot (the speed still falls
    with ``cos(error) ** speed_cos_power``); ``approach_gain`` None: no
    slowing down near the end.
    """

    cruise_speed_m_s: float = 0.25
    turn_in_place_deg: float | None = 30.0
    turn_gain: float = 1.5
    steer_gain: float = 2.0
    approach_gain: float | None = 0.8
    min_speed_m_s: float = 0.05
    speed_cos_power: float = 0.0


def heading_error(pose: np.ndarray, aim_xy: np.ndarray) -> float:
    """Angle (rad, in (-pi, pi]) from the base's heading to the direction of
    ``aim_xy``; ``pose`` (3,) and ``aim_xy`` (2,) in one frame."""
    return float(wrap_angle(math.atan2(aim_xy[1] - pose[1], aim_xy[0] - pose[0]) - pose[2]))


def follow_command(err_rad: float, remaining_m: float, gains: FollowerGains,
                   max_speed: tuple[float, float]) -> tuple[float, float, bool]:
    """``(v m/s, omega rad/s, turning on the spot)`` for a heading error
    ``err_rad`` with ``remaining_m`` left to the aim point, within
    ``max_speed`` ``(v_max, omega_max)``."""
    vmax, wmax = max_speed
    if gains.turn_in_place_deg is not None and abs(err_rad) > math.radians(gains.turn_in_place_deg):
        return 0.0, float(np.clip(gains.turn_gain * err_rad, -wmax, wmax)), True
    if gains.approach_gain is None:
        v = min(gains.cruise_speed_m_s, vmax)
    else:
        v = min(gains.cruise_speed_m_s, vmax, gains.approach_gain * remaining_m + gains.min_speed_m_s)
    if gains.speed_cos_power:
        v = v * max(0.0, math.cos(err_rad)) ** gains.speed_cos_power
    return v, float(np.clip(gains.steer_gain * err_rad, -wmax, wmax)), False


def advance(waypoints: np.ndarray, k: int, xy: np.ndarray, lookahead_m: float) -> int:
    """The index of the waypoint to aim at: ``k`` moved on past every
    waypoint (but the last) within ``lookahead_m`` of ``xy``."""
    while k < len(waypoints) - 1 and np.linalg.norm(waypoints[k] - xy) < lookahead_m:
        k += 1
    return k


def lookahead_point(xy: np.ndarray, goal: np.ndarray, lookahead_m: float, last: bool) -> np.ndarray:
    """Pure pursuit on a segment: the point ``lookahead_m`` from ``xy`` toward
    ``goal``, or ``goal`` itself when nearer or the path's last point."""
    dist = float(np.linalg.norm(goal - xy))
    return goal if dist < lookahead_m or last else xy + (goal - xy) / dist * lookahead_m
