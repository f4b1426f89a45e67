r"""Wandering to where the memory has no view: what selective learning needs to see.

A robot that only drives its routes sees what its memory already shows: its
frames are taken where the views were, facing as they faced, so selective
learning (:mod:`visnav.learning.selective`) finds little to learn. But the
robot may be anywhere on the floor, facing anywhere. After a mission, with a
fresh fix, the :class:`Wanderer` drives to camera poses the memory does not
cover and offers the frame taken at each to the learner, so the memory
spreads over the floor and the headings it lacked.

Coverage. A camera pose ``(x, y, psi)`` (frame M) is *covered* when a
stored view's camera lies within ``covered_m`` and ``covered_deg`` of it
(the learner's own tolerance for a right answer). The candidates are the
floor the explorer saw free (:meth:`~visnav.memory.VisualExperience.floor_map`,
the views' odometry frame), every ``spacing_m`` within ``radius_m`` of the
robot with ``clearance_m`` to anything not seen free, reached by a straight
segment with that clearance (or with the clearance the robot has where it
stands, if less), times ``headings`` camera headings. A target
is a candidate that is not covered but lies within ``reach_m`` and
``reach_deg`` of a view's camera, so that its frame can be registered on
that view's floor (a learnt view must be measured, not guessed); among
those, the one whose own tolerance covers the most uncovered candidates
(a greedy set cover), the nearest on a tie. Each view learnt covers what
it covers, so the next target is one step further out: registrations chain
from the explored views outward.

Driving. Turn toward the target, drive straight with the sonar checks of
:func:`visnav.control.avoid.drive_checked`, turn to the target's heading
with the head centred, take a frame, and re-fix the pose on it
(:meth:`visnav.navigation.Navigator.refix`): a frame whose fix agrees with
odometry goes to ``on_frame(frame, fix)`` (the :class:`PoseFix`: the base
pose in M and the view it registered on), as the navigator's believed
frames go to ``on_fix``. A target that gave no frame to learn from (no
fix, or the learner left the memory as it was) is not tried again, nor
are the candidates within 0.1 m of it at its heading. After
``max_misses`` targets in a row without a fix the wander ends (the
estimate may have drifted from the map).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from visnav.errors import InvalidInputError, LocalizationError
from visnav.geometry.pose import compose, inverse, poses_within, relative, wrap_angle
from visnav.navigation.navigator import Navigator

__all__ = ["WanderConfig", "WanderResult", "Wanderer"]


@dataclass(frozen=True)
class WanderConfig:
    """Where and how far a wander goes (module docs)."""

    #: targets visited per wander
    targets: int = 8
    #: candidates lie within this distance (m) of the robot
    radius_m: float = 1.5
    #: grid step (m) of the candidate positions
    spacing_m: float = 0.25
    #: camera headings per candidate position (evenly spaced; finer than the gap between covered_deg and reach_deg)
    headings: int = 36
    #: free floor (m) a candidate and the straight way to it keep to anything not seen free
    clearance_m: float = 0.35
    #: a camera pose is covered by a view within this distance (m) and heading (deg)
    covered_m: float = 0.5
    covered_deg: float = 30.0
    #: a target lies within this distance (m) and heading (deg) of a view it can be registered on
    reach_m: float = 0.65
    reach_deg: float = 42.0
    #: the stored views nearest a frame that its re-fix tries
    refix_candidates: int = 3
    #: straight-line speed (m/s) and turn rate (rad/s)
    speed_m_s: float = 0.2
    turn_rad_s: float = 0.8
    #: targets in a row without a fix that end the wander
    max_misses: int = 3

    def validate(self) -> None:
        if self.targets < 0 or self.headings < 1 or self.refix_candidates < 1 or self.max_misses < 1:
            raise InvalidInputError("wander: targets >= 0, headings, refix_candidates and max_misses >= 1")
        if min(self.radius_m, self.spacing_m, self.covered_m, self.reach_m, self.speed_m_s, self.turn_rad_s) <= 0 \
                or self.clearance_m < 0:
            raise InvalidInputError("wander: distances, speeds and tolerances must be > 0 (clearance >= 0)")
        if self.reach_m < self.covered_m or self.reach_deg < self.covered_deg:
            raise InvalidInputError("wander: the reach must be at least the coverage tolerance (a target must "
                                    "be uncovered and yet reachable)")


@dataclass
class WanderResult:
    """What one :meth:`Wanderer.wander` did: targets driven to, frames
    re-fixed (and so offered), frames ``on_frame`` said were learnt, the
    odometry path (m, straight stretches), and why it ended (``"done"``:
    all its targets; ``"covered"``: no target left near the robot;
    ``"lost"``: ``max_misses`` targets in a row without a fix)."""

    visited: int = 0
    fixed: int = 0
    learnt: int = 0
    path_m: float = 0.0
    reason: str = "done"

    def to_dict(self) -> dict:
        return asdict(self)


class Wanderer:
    """Wanders a :class:`Navigator`'s robot to uncovered camera poses (module
    docs). ``on_frame(frame, fix)`` gets every frame re-fixed at a target
    (with its :class:`~visnav.navigation.PoseFix`) and returns whether the memory learnt it (a false answer marks the
    target tried). InvalidInputError when the memory has no floor map."""

    def __init__(self, navigator: Navigator, config: WanderConfig | None = None, on_frame=None):
        self.cfg = config or WanderConfig()
        self.cfg.validate()
        self.nav = navigator
        self.exp = navigator.exp
        fmap = self.exp.floor_map()
        if fmap is None:
            raise InvalidInputError("this memory has no floor map (it was explored by an older visnav): explore "
                                    "the world again to wander in it")
        self.map = fmap
        self._free_m = fmap.free_distance_m()
        self.on_frame = on_frame
        self._tried: list[np.ndarray] = []  # camera poses (M) that gave nothing to learn

    def view_cameras(self) -> np.ndarray:
        """(N, 3) camera ground poses (x, y, psi) in M of the stored views taken at the robot's tilt."""
        fwd = self.nav.mount.forward_m
        infos = [self.exp.info(v) for v in self.exp.view_ids if self.nav.registrable(v)]
        out = [compose(np.asarray(i["odom_pose"], float), np.array([fwd, 0.0, i["pan_rad"]])) for i in infos]
        return np.array(out).reshape(-1, 3)

    def candidates(self, pose_M: np.ndarray) -> np.ndarray:
        """(n, 3) camera poses in M (head centred) on the free floor near
        base pose ``pose_M`` (3,), reachable in a straight line (module docs)."""
        cfg, fmap = self.cfg, self.map
        fwd = self.nav.mount.forward_m
        k = int(math.ceil(cfg.radius_m / cfg.spacing_m))
        g = np.arange(-k, k + 1) * cfg.spacing_m
        X, Y = np.meshgrid(pose_M[0] + g, pose_M[1] + g)
        xy = np.column_stack([X.ravel(), Y.ravel()])
        xy = xy[np.linalg.norm(xy - pose_M[:2], axis=1) <= cfg.radius_m]
        r, c = fmap.cells(xy)
        ok = r >= 0
        ok[ok] = self._free_m[r[ok], c[ok]] >= cfg.clearance_m
        # the way out keeps the clearance, or what the robot has where it stands (a goal beside furniture)
        r0, c0 = fmap.cells(pose_M[None, :2])
        way = min(cfg.clearance_m, float(self._free_m[r0[0], c0[0]]) if r0[0] >= 0 else 0.0)
        xy = [p for p in xy[ok] if fmap.segment_clear(pose_M[:2], p, way, self._free_m)]
        psi = -math.pi + 2 * math.pi * np.arange(cfg.headings) / cfg.headings
        bases = np.array([(x, y, h) for x, y in xy for h in psi]).reshape(-1, 3)
        # the centred head's camera: fwd ahead of the base, facing as it faces
        bases[:, :2] += fwd * np.column_stack([np.cos(bases[:, 2]), np.sin(bases[:, 2])])
        return bases

    def pick(self, C: np.ndarray, V: np.ndarray, pose_M: np.ndarray) -> int | None:
        """Index into candidates ``C`` (n, 3) of the next target given the
        views' cameras ``V`` (N, 3) (module docs), or None."""
        cfg = self.cfg
        if not len(C):
            return None
        covered = poses_within(C, V, cfg.covered_m, cfg.covered_deg).any(axis=1) if len(V) else np.zeros(len(C), bool)
        reach = poses_within(C, V, cfg.reach_m, cfg.reach_deg).any(axis=1) if len(V) else np.zeros(len(C), bool)
        ok = reach & ~covered
        if self._tried:
            ok &= ~poses_within(C, np.array(self._tried), 0.1, 1.0).any(axis=1)
        if not ok.any():
            return None
        gain = poses_within(C, C[~covered], cfg.covered_m, cfg.covered_deg).sum(axis=1)
        far = np.linalg.norm(C[:, :2] - pose_M[:2], axis=1)
        order = np.lexsort((far, -gain))
        return int(next(i for i in order if ok[i]))

    def _turn_to(self, heading_M: float) -> None:
        err = float(wrap_angle(heading_M - self.nav.pose_M()[2]))
        for _ in range(2):  # the second pass takes out what the first left
            if abs(err) < math.radians(1.0):
                break
            self.nav.robot.drive(0.0, math.copysign(self.cfg.turn_rad_s, err), abs(err) / self.cfg.turn_rad_s)
            err = float(wrap_angle(heading_M - self.nav.pose_M()[2]))

    def wander(self) -> WanderResult:
        """Visit up to ``targets`` uncovered camera poses (module docs).
        LocalizationError when the navigator has no fix to start from."""
        cfg, nav, robot = self.cfg, self.nav, self.nav.robot
        if nav.T_M_F is None:
            raise LocalizationError("wandering needs a fix to start from: navigate or localize first")
        out = WanderResult()
        misses = 0
        fwd = nav.mount.forward_m
        robot.set_pan_tilt(0.0, nav.mount.tilt_rad)
        while out.visited < cfg.targets:
            pose = nav.pose_M()
            C = self.candidates(pose)
            j = self.pick(C, self.view_cameras(), pose)
            if j is None:
                out.reason = "covered"
                break
            target_cam = C[j]
            base = compose(target_cam, inverse(np.array([fwd, 0.0, 0.0])))
            rel = relative(pose, base)
            dist = math.hypot(rel[0], rel[1])
            if dist > 0.02:
                self._turn_to(float(pose[2] + math.atan2(rel[1], rel[0])))
                before = robot.odometry()
                nav.drive_straight(math.hypot(*relative(nav.pose_M(), base)[:2]), cfg.speed_m_s)
                out.path_m += float(np.hypot(*(robot.odometry()[:2] - before[:2])))
            self._turn_to(float(base[2]))
            out.visited += 1
            frame = robot.capture()
            fix = nav.refix(frame, cfg.refix_candidates)
            learnt = False
            if fix is None:
                misses += 1
            else:
                misses = 0
                out.fixed += 1
                if self.on_frame is not None:
                    learnt = bool(self.on_frame(frame, fix))
            out.learnt += int(learnt)
            if not learnt:
                self._tried.append(target_cam)
            if misses >= cfg.max_misses:
                out.reason = "lost"
                break
        return out
