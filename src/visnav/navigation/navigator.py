"""Navigation from the visual memory (Ch. 4): localize, plan, feed forward, servo.

Given a goal view of the memory, :func:`navigate` drives a :class:`Robot`
there with its camera, its encoders and its sonar only:

1. **Localize** (Sect. 4.2). The current image retrieves candidate views
   (:meth:`visnav.localization.Localizer.localize`); each of the first candidates is
   registered metrically on the floor (:mod:`visnav.vision.birdseye`), and
   the best registration places the robot in the memory's frame ``M`` (the
   odometry frame the memory's poses were stored in). If nothing registers,
   the head looks around and tries again. While it drives the robot keeps a
   belief over the views (:class:`~visnav.localization.PlaceBelief`: every
   accepted fix centres it, odometry carries it, each frame it localizes
   weighs it); a robot that lost its track registers the views it believes
   most besides the retrieved ones.
2. **Plan** (Sect. 4.3). Dijkstra over the view graph from the localized
   view to the goal view (:func:`visnav.planning.view_path`, edge cost
   ``length_m`` or ``time_s``); the places along the path become
   checkpoints.
3. **Feed forward** (Sect. 4.4). The robot drives through the checkpoints
   without stopping on any: it heads for the next one and takes the one
   after as soon as it is within ``pass_radius_m``. Odometry carries the
   estimate; every ``correct_every_s`` a frame is registered against the
   next checkpoint's view facing the robot's way, and a registration that
   agrees with the prediction re-anchors the odometry frame to the memory.
4. **Feedback** on the goal view (Sect. 4.4, the differential-drive law of
   :mod:`visnav.control.unicycle`). Within ``approach_m`` of the goal every
   frame is registered against the goal view; the metric goal pose in the
   base frame drives the Aicardi et al. polar law, and the head turns the
   camera to the goal view's heading so the same floor stays in sight. When
   the goal view stops registering (moved furniture, a person on its
   floor), the head turns to another view of the goal's place, which fixes
   the same pose (:meth:`Navigator.goal_anchors`). A robot stuck beside its
   goal backs off and parks again (``park_*``); a robot stopped by
   something in its way near the goal lines up behind the goal and comes
   in straight along the goal's heading (``lineup_*``). It stops when the
   estimate is within ``stop_translation_m`` and ``stop_rotation_deg``.
5. **Safety and recovery** (Sect. 3.4). A sonar echo (any sonar of the
   ring) in the body's path closer than ``sonar_stop_m`` stops the robot
   (:meth:`Navigator.clearance_ahead`); it waits for a moving obstacle to
   go, then backs off and takes the free heading nearest its target
   (:meth:`Navigator.free_heading`). Every check counts the echoes of the
   last seconds too (:class:`~visnav.control.avoid.EchoMemory`), so a low
   obstacle passing under the sonars' fans or an echo that flickers does
   not let the robot creep on. A bump backs it off and sends it
   around too. When registrations
   keep failing or keep disagreeing with the prediction (the robot is
   lost, or was carried away) it stops, localizes again from scratch and
   replans. When the way stays blocked on a leg (the detours gave up), the
   edge it was on is left out for the rest of the mission and the robot
   plans around it (``max_replans``). When the edges found blocked cut the
   goal off in the graph, the plan may take straight detours over floor the
   explorer saw free (the memory's floor map, :meth:`Navigator.floor_detours`)
   between the places it can still reach and those that lead to the goal;
   with none, it tries the edges near the obstacle that were not found
   blocked themselves. With no way left, or with something standing at the
   goal's place that does not move, it stops and says the goal cannot be
   reached now (:data:`UNREACHABLE`).

Frames: ``M`` the memory's odometry frame, ``F`` the robot's odometry frame
now (:meth:`Robot.reset_odometry`), base x forward, y left. A camera's
ground frame (:mod:`visnav.geometry.ground`) sits at ``(forward_m, 0)`` in
the base frame, turned by the head's pan.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import networkx as nx
import numpy as np

from visnav.appearance.retrieval import Ranking
from visnav.control.avoid import Echoes, EchoMemory, EchoMemoryConfig, drive_checked, free_heading
from visnav.control.follow import FollowerGains, follow_command
from visnav.control.unicycle import UnicycleGains, UnicycleServo
from visnav.errors import InvalidInputError, LocalizationError, NoPathError
from visnav.geometry.epipolar import epipolar_support
from visnav.geometry.pose import compose, inverse, relative, wrap_angle
from visnav.localization import Localizer
from visnav.localization.belief import PlaceBelief, PlaceBeliefConfig
from visnav.memory.experience import METHODS, VisualExperience
from visnav.navigation.view_servo import EssentialGoal, HomographyGoal, ViewServoConfig
from visnav.planning import checkpoints as plan_checkpoints
from visnav.planning import view_path
from visnav.robot import Frame, Robot
from visnav.vision.birdseye import BirdsEye, BirdsEyeConfig, FloorMatcher, FloorRegistration

__all__ = ["NavigationConfig", "NavigationResult", "Navigator", "navigate", "PoseFix", "UNREACHABLE"]

#: the navigator's final-approach servos (NavigationConfig.servo)
SERVOS = ("visnav", "thesis", "essential")

#: how a mission's reason begins when no way to the goal is left (the robot stops where it is)
UNREACHABLE = "the goal cannot be reached now"


@dataclass(frozen=True)
class NavigationConfig:
    """Parameters of a mission (speeds within the thesis's 0.3 m/s).

    Distances in metres, angles in degrees where the name says so, times in
    seconds of the robot's clock.
    """

    weight: str = "length_m"
    period_s: float = 0.1
    #: feed-forward through the checkpoints (visnav.control.follow): no turning on the spot, the speed
    #: falling with cos(heading error)^2
    follow: FollowerGains = FollowerGains(turn_in_place_deg=None, steer_gain=1.5, approach_gain=None,
                                          speed_cos_power=2.0)
    pass_radius_m: float = 0.3
    via_radius_m: float = 0.2
    approach_m: float = 1.2
    correct_every_s: float = 0.5
    #: a registration this far from the odometry prediction is not believed (m, deg)
    gate_m: float = 0.35
    gate_deg: float = 20.0
    #: lost: registrations contradict the prediction and none agreed for lost_after_m of driving, or none
    #: agreed for lost_blind_m (nothing registered: odometry alone carries the estimate) or lost_after_s
    lost_after_m: float = 0.6
    lost_blind_m: float = 2.0
    lost_after_s: float = 20.0
    max_relocalizations: int = 3
    #: when the way along an edge stays blocked (the detours gave up), that edge is left out of the plan for
    #: the rest of the mission and the robot plans again, at most this many times
    max_replans: int = 3
    #: with every way through the graph blocked, the robot plans over straight detours on the explorer's floor
    #: map (the memory's FloorMap; see Navigator.floor_detours): at most ``detour_edges`` of them (0: none), each
    #: at most ``detour_radius_m`` long with ``detour_clearance_m`` of floor seen free on either side, none
    #: passing within ``detour_avoid_m`` of an obstacle that blocked a way (m)
    detour_edges: int = 4
    detour_radius_m: float = 3.0
    detour_clearance_m: float = 0.3
    detour_avoid_m: float = 0.5
    candidates: int = 6
    #: a global fix needs this epipolar support (Sampson distance under epipolar_px), or agreement
    #: with another head angle's fix within confirm_m and confirm_deg (see Navigator.localize)
    min_support: int = 8
    epipolar_px: float = 1.5
    confirm_m: float = 0.15
    confirm_deg: float = 8.0
    #: with no confirmed fix, go on the strongest one on trial (tracking confirms or refutes it)
    provisional: bool = True
    look_around_deg: tuple[float, ...] = (0.0, 60.0, -60.0, 120.0, -120.0, 180.0)
    stop_translation_m: float = 0.004
    #: at the goal, a fix on a view of the goal's place this recent (s) confirms the arrival
    confirm_within_s: float = 1.0
    #: the goal view not registering this long: the servo turns the head to another view of its place
    anchor_patience_s: float = 1.5
    stop_rotation_deg: float = 0.3
    gains: UnicycleGains = UnicycleGains(e_final_m=0.008)
    aligned_deg: float = 0.25
    #: a goal heading farther off than this: drive to the goal's position first, then turn
    point_first_deg: float = 60.0
    point_first_radius_m: float = 0.08
    turn_done_deg: float = 15.0
    #: end game: beside the goal (within park_radius_m, more than park_lateral_m off its line), back off and retry
    park_radius_m: float = 0.1
    park_depth_m: float = 0.03
    park_lateral_m: float = 0.015
    park_backoff_m: float = 0.3
    park_speed_m_s: float = 0.1
    park_attempts: int = 3
    #: end game: something the sonars find in the way within ``approach_m`` of the goal (furniture beside a goal
    #: in a tight spot) sends the robot to the point ``lineup_m`` behind the goal on its line of heading (within
    #: ``lineup_reached_m``); it faces the goal (within ``lineup_face_deg``) and comes in straight along that
    #: line (aiming ``lineup_lookahead_m`` ahead on it) to the goal's depth, where it turns to the goal heading
    #: and stops; at most ``lineup_attempts`` times before the usual detours (the way a view was taken is floor
    #: it saw free). On that straight leg, driven at ``park_speed_m_s`` with the heading held on the line, the
    #: sonar check's corridor has ``lineup_margin_m`` either side of the body instead of ``corridor_margin_m``:
    #: a side sonar places its echo on its axis, up to half a cone nearer the path than the furniture beside it
    lineup_m: float = 0.5
    lineup_reached_m: float = 0.05
    lineup_face_deg: float = 1.0
    lineup_lookahead_m: float = 0.15
    lineup_attempts: int = 3
    lineup_margin_m: float = 0.02
    #: stop when the sonar array finds something this near in the body's path (m)
    sonar_stop_m: float = 0.3
    corridor_margin_m: float = 0.05
    #: how long echoes count after they were heard (see EchoMemory)
    echo_memory: EchoMemoryConfig = field(default_factory=EchoMemoryConfig)
    #: backing off stops with this little room behind (m)
    reverse_stop_m: float = 0.1
    obstacle_wait_s: float = 4.0
    avoid_drive_m: float = 0.4
    #: detours (backing off, a free heading) allowed on one way to the goal before it counts as blocked
    max_avoidances: int = 10
    #: headings (deg, base frame) a detour may take; the front sonars see them
    detour_headings_deg: tuple[float, ...] = tuple(range(-75, 76, 15))
    #: a mission's time limit (s of robot time): ``max_time_s``, or ``time_per_m_s`` for every metre of the
    #: longest plan of the mission (graph edges' length_m) where that is more (a 30 m mission across a floor needs
    #: longer than a mission across a room; 0 = max_time_s alone); a plan made after a way was found blocked has
    #: that time from when it was made
    max_time_s: float = 300.0
    time_per_m_s: float = 15.0
    birdseye: BirdsEyeConfig = field(default_factory=BirdsEyeConfig)
    #: the belief over places kept from the stream of frames and odometry while the robot drives; global
    #: localization registers its ``candidates`` most believed views besides the retrieved ones (0: none)
    belief: PlaceBeliefConfig = field(default_factory=PlaceBeliefConfig)
    #: how the robot retrieves its place and servos onto the goal: "visnav" (the memory's retrieval method and
    #: floor registration on the goal view), "thesis" (the thesis's pipeline: ``thesis_retrieval``, then the
    #: image homography to the goal view, its decomposition and the unicycle law, ``thesis_servo``) or
    #: "essential" (the same with the goal measured by the essential matrix and the goal scene's triangulated
    #: structure, :class:`~visnav.navigation.view_servo.EssentialGoal`, for goal views that are not one plane);
    #: see Navigator._feedback_thesis
    servo: str = "visnav"
    thesis_retrieval: str = "kpca"
    thesis_servo: ViewServoConfig = field(default_factory=lambda: ViewServoConfig(
        plane="wall", prefer_wall=False, gains=UnicycleGains(e_final_m=0.02)))

    def validate(self) -> None:
        self.echo_memory.validate()
        self.belief.validate()
        if self.servo not in SERVOS:
            raise InvalidInputError(f"servo must be one of {', '.join(SERVOS)}, got {self.servo!r}")
        if self.thesis_retrieval not in METHODS:
            raise InvalidInputError(f"thesis_retrieval must be one of {', '.join(METHODS)}, got {self.thesis_retrieval!r}")
        if self.thesis_servo.plane != "wall":
            raise InvalidInputError("the thesis's servo measures the goal by the image homography: thesis_servo.plane "
                                    "must be 'wall'")
        if self.weight not in ("length_m", "time_s"):
            raise InvalidInputError(f"weight must be 'length_m' or 'time_s', got {self.weight!r}")
        if not (self.period_s > 0 and self.max_time_s > 0 and self.pass_radius_m > 0 and self.approach_m > 0):
            raise InvalidInputError("periods, times and radii must be positive")
        if not self.time_per_m_s >= 0:
            raise InvalidInputError(f"time_per_m_s must be >= 0, got {self.time_per_m_s}")
        if not (self.detour_edges >= 0 and self.detour_radius_m > 0 and self.detour_clearance_m >= 0
                and self.detour_avoid_m >= 0):
            raise InvalidInputError("detour_edges, detour_clearance_m and detour_avoid_m must be >= 0 and "
                                    "detour_radius_m > 0")
        if not (self.lineup_attempts >= 0 and self.lineup_m > 0 and self.lineup_reached_m > 0
                and self.lineup_face_deg > 0 and self.lineup_lookahead_m >= 0
                and 0 <= self.lineup_margin_m <= self.corridor_margin_m):
            raise InvalidInputError("lineup_attempts and lineup_lookahead_m must be >= 0, lineup_m, "
                                    "lineup_reached_m and lineup_face_deg > 0, and lineup_margin_m within "
                                    "[0, corridor_margin_m]")


@dataclass(frozen=True)
class PoseFix:
    """A metric pose of the robot in the memory frame from one registration.

    ``pose_M`` (3,) base pose in ``M``; ``view_id`` the view registered
    against; ``registration`` its details; ``odom`` the odometry pose in
    ``F`` at the frame's capture.
    """

    pose_M: np.ndarray
    view_id: int
    registration: FloorRegistration
    odom: np.ndarray


@dataclass
class NavigationResult:
    """What a mission did. ``reached`` is the navigator's own belief (it
    never sees ground truth); experiments score the final pose separately."""

    reached: bool = False
    reason: str = ""
    goal_view: int = -1
    start_view: int = -1
    plan: list = field(default_factory=list)
    checkpoints: list = field(default_factory=list)
    #: positions (frame M) driven through: recorded routes and checkpoints, the goal last
    waypoints: list = field(default_factory=list)
    relocalizations: int = 0
    #: view pairs whose edge was found blocked on the way and left out of the plan, in order
    blocked_edges: list = field(default_factory=list)
    #: view pairs joined by a detour over the floor map when the graph had no way left (Navigator.floor_detours)
    detours: list = field(default_factory=list)
    corrections: int = 0
    rejected_corrections: int = 0
    #: frames that repeated an earlier image although the robot moved (a frozen camera), not registered
    stale_frames: int = 0
    #: global localization: registrations of views the place belief added to the retrieved candidates, and
    #: the fixes they gave
    belief_registrations: int = 0
    belief_fixes: int = 0
    avoidances: int = 0
    bumps: int = 0
    feedback_iterations: int = 0
    #: the distance the odometry counted (m): every motion, the detours around obstacles included
    path_length_m: float = 0.0
    time_s: float = 0.0
    wall_time_s: float = 0.0
    final_goal_in_base: list = field(default_factory=list)
    #: the views of the goal's place that fixed the final servo, in the order first used
    goal_anchors_used: list = field(default_factory=list)
    #: servo "essential": the final approach's frames measured by each route of EssentialGoal
    #: ("essential", "structure", "none")
    goal_measurements: dict = field(default_factory=dict)
    #: (t, x_M, y_M, theta_M, phase) along the way
    trace: list = field(default_factory=list)

    def to_dict(self) -> dict:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def _within(a: np.ndarray, b: np.ndarray, metres: float, degrees: float) -> bool:
    """Planar poses ``a`` and ``b`` (3,) differ by at most ``metres`` and ``degrees``."""
    d = relative(a, b)
    return math.hypot(d[0], d[1]) <= metres and abs(math.degrees(d[2])) <= degrees


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    """Distance from point ``p`` to the segment from ``a`` to ``b`` (all (2,), one frame)."""
    ab = b - a
    s = float(np.clip(np.dot(p - a, ab) / max(float(np.dot(ab, ab)), 1e-12), 0.0, 1.0))
    return float(np.linalg.norm(p - (a + s * ab)))


def _ground_in_base(forward_m: float, pan_rad: float) -> np.ndarray:
    """The camera's ground frame in the base frame: ``(forward_m, 0, pan)``."""
    return np.array([forward_m, 0.0, pan_rad])


class Navigator:
    """Runs missions for one robot over one memory (see the module docs)."""

    def __init__(self, robot: Robot, experience: VisualExperience, config: NavigationConfig | None = None,
                 progress=None, localizer: Localizer | None = None, on_fix=None, on_plan=None, on_frame=None):
        self.cfg = cfg = config or NavigationConfig()
        cfg.validate()
        self.robot, self.exp, self.say = robot, experience, progress
        #: called as ``on_fix(frame, pose_M)`` with every frame whose registration the navigator believed (the
        #: base pose it fixed, (3,) in M): where online learning looks at what the robot sees
        self.on_fix = on_fix
        #: called as ``on_plan(views, checkpoints)`` with every plan (view ids of its path and checkpoints), for live views
        self.on_plan = on_plan
        #: called as ``on_frame(frame, pose_M)`` with every frame the feed-forward takes (one per ``correct_every_s``)
        #: and the base pose estimated for it after its correction ((3,) in M): the views of a route as it is driven
        self.on_frame = on_frame
        #: reads the memory; the navigator never writes to it
        self.localizer = localizer if localizer is not None else Localizer(experience)
        m = robot.camera_mount
        K = robot.intrinsics
        if (K.width, K.height) != (experience.intrinsics.width, experience.intrinsics.height):
            raise InvalidInputError(f"the robot's camera is {K.width}x{K.height} but the memory's views are "
                                    f"{experience.intrinsics.width}x{experience.intrinsics.height}")
        self.mount = m
        self.body_radius_m = robot.spec.body_radius_m
        same_camera = (experience.camera_height_m is not None
                       and abs(experience.camera_height_m - m.height_m) < 1e-6
                       and abs(experience.camera_tilt_rad - m.tilt_rad) < 1e-6)
        # the memory's matcher when it is this camera: its views' top views are then shared with localize()
        self.matcher = (self.localizer.floor_matcher(cfg.birdseye) if same_camera else
                        FloorMatcher(BirdsEye(K.K, K.width, K.height, m.height_m, m.tilt_rad, cfg.birdseye)))
        self.T_M_F: np.ndarray | None = None  # memory frame from the robot's odometry frame
        self._last_odom = None
        self._counted_odom = None  # where res.path_length_m was last counted to
        self._turning = self._backing = False
        self._lining_up: str | None = None  # the end game's line-up: None, "point", "face" or "straight" (lineup_m)
        self._lineups = 0
        self.settled = False  # the end game gave up parking: turned to the goal heading where it is
        self._park_attempts = 0
        self._target_M: np.ndarray | None = None  # where the robot is heading (xy in M), for detours
        self._path_m = 0.0  # odometry path driven (m)
        self._fix_time, self._fix_path = 0.0, 0.0
        self._rejected_since_fix = 0
        self._plan_avoidances = 0  # detours on the current plan (max_avoidances)
        self._echoes = EchoMemory(cfg.echo_memory)
        self._blocked: set[frozenset] = set()  # view pairs whose edge plan() leaves out (blocked on the way)
        self._blocked_at: list[np.ndarray] = []  # where the obstacles that blocked them stood (xy, M)
        self._detours: list[dict] = []  # this mission's detour edges over the floor map (floor_detours)
        self._floor = None  # the memory's floor map and its free distances, read at the first detour
        self._good_frame: Frame | None = None  # the last frame that was not stale, and the last judged
        self._judged: tuple = (None, False)
        #: frames found stale (a frozen camera) and not registered
        self.stale_frames = 0
        #: where the robot may be among the views, from its frames and odometry (None: not kept)
        self.belief: PlaceBelief | None = None
        self.belief_registrations = self.belief_fixes = 0

    # ------------------------------------------------------------ estimates
    def pose_M(self, odom=None) -> np.ndarray:
        """Estimated base pose in the memory frame (needs a fix first)."""
        if self.T_M_F is None:
            raise LocalizationError("the robot has not localized in the memory yet")
        return compose(self.T_M_F, self.robot.odometry() if odom is None else odom)

    def _view_pose(self, vid: int) -> np.ndarray:
        return np.asarray(self.exp.info(vid)["odom_pose"], float)

    def registrable(self, vid: int) -> bool:
        """View ``vid`` was taken at this camera's tilt (its floor top view compares)."""
        return abs(self.exp.info(vid)["tilt_rad"] - self.mount.tilt_rad) < 1e-3

    def stale(self, frame: Frame) -> bool:
        """Whether ``frame`` repeats the last good frame's image bit for bit
        although the base or the head moved since (more than 2 mm, or 0.2
        degrees): a camera that stopped updating. A real sensor's noise never
        repeats an image, and the simulator's rendering changes with any such
        motion. A stale frame is not registered (it would fix the robot where
        it was). Each frame is judged once."""
        if frame is self._judged[0]:
            return self._judged[1]
        prev = self._good_frame
        stale = False
        if prev is not None and frame.image.shape == prev.image.shape:
            d = relative(np.asarray(prev.odom_pose, float), np.asarray(frame.odom_pose, float))
            moved = (math.hypot(d[0], d[1]) > 0.002 or abs(math.degrees(d[2])) > 0.2
                     or abs(math.degrees(frame.pan_rad - prev.pan_rad)) > 0.2)
            stale = moved and np.array_equal(frame.image, prev.image)
        if not stale:
            self._good_frame = frame
        self._judged = (frame, stale)
        self.stale_frames += int(stale)
        return stale

    def register(self, vid: int, frame: Frame) -> PoseFix | None:
        """Metric fix of the base from ``frame`` registered on view ``vid``'s
        floor, or None (also for a :meth:`stale` frame)."""
        if not self.registrable(vid) or self.stale(frame):
            return None
        reg = self.matcher.register(vid, lambda: self.exp.view(vid).image, frame.image)
        if not reg.ok:
            return None
        info = self.exp.info(vid)
        # view base in current base: T_b,cg(now) . reg . T_b,cg(view)^-1
        view_in_base = compose(compose(_ground_in_base(self.mount.forward_m, frame.pan_rad), reg.pose),
                               inverse(_ground_in_base(self.mount.forward_m, info["pan_rad"])))
        pose_M = compose(self._view_pose(vid), inverse(view_in_base))
        return PoseFix(pose_M, vid, reg, np.asarray(frame.odom_pose, float))

    def _anchor(self, fix: PoseFix, pan_rad: float | None = None) -> None:
        """Re-anchor the odometry frame on ``fix``; with ``pan_rad`` (the
        head's pan at its frame) the place belief is reset around it."""
        self.T_M_F = compose(fix.pose_M, inverse(fix.odom))
        if pan_rad is not None and self._place_belief() is not None:
            head = _ground_in_base(self.mount.forward_m, pan_rad)
            self.belief.fix(compose(fix.pose_M, head), compose(fix.odom, head))

    def _place_belief(self) -> PlaceBelief | None:
        """The belief over the memory's views as they are now (rebuilt, and
        so uniform, when views were added or removed); None when not kept."""
        if not self.cfg.belief.candidates:
            return None
        if self.belief is None or self.belief.view_ids != self.exp.view_ids:
            self.belief = PlaceBelief.of_memory(self.exp, self.cfg.belief)
        return self.belief

    def _believed_candidates(self, frame: Frame, loc) -> list[int]:
        """The frame's retrieved candidates (the first ``candidates``), then
        (folding the frame into the place belief) the views the belief holds
        most that retrieval did not list, registrable ones only; those only
        once a fix has informed the belief (a robot that lost its track, not
        one that just woke up)."""
        cands = [int(v) for v in loc.candidates[: self.cfg.candidates]]
        belief = self._place_belief()
        if belief is None:
            return cands
        head = _ground_in_base(self.mount.forward_m, frame.pan_rad)
        belief.observe(Ranking(np.asarray(loc.candidates), np.asarray(loc.similarities, float)),
                       compose(np.asarray(frame.odom_pose, float), head))
        if not belief.informed:
            return cands
        extra = [v for v in belief.candidates(self.cfg.belief.candidates + len(cands), exclude=cands)
                 if self.registrable(v)][: self.cfg.belief.candidates]
        return cands + extra

    def _agrees(self, fix: PoseFix) -> bool:
        """The fix is within the gate of the odometry prediction."""
        return _within(self.pose_M(fix.odom), fix.pose_M, self.cfg.gate_m, self.cfg.gate_deg)

    def localize(self) -> PoseFix:
        """Global localization: retrieval, then floor registration of the
        first candidates, at several head angles.

        Floors repeat (tiles, carpets, the sim's texture mosaics), so a floor
        registration alone can be a consistent but false match; on sim views
        about a fifth of the registrations against the retrieved candidates
        were such (off by over 10 cm, some with more than 100 inliers). Two
        checks that look beyond the floor confirm a fix:

        * *epipolar support*: the whole image's feature matches with the view
          (walls, furniture) that agree with the epipolar geometry the fix
          implies (:func:`~visnav.geometry.ground.camera_motion_from_ground_pose`,
          Sampson distance under ``epipolar_px``, in front of both cameras);
          8 or more kept 86 % of the true fixes and 32 % of the false ones
          (a false fix displaced along the viewing direction keeps its
          epipolar lines);
        * *agreement* of fixes from different head angles (different stretches
          of floor) within ``confirm_m`` and ``confirm_deg``.

        A fix counts when it has ``min_support`` or agrees with another head
        angle; the head stops looking around when one has both. The fix with
        most agreeing head angles, then most support, wins. When none counts
        and ``provisional`` is set, the fix with most floor inliers is used on
        trial: the tracking gate then confirms it as new stretches of floor
        come into view, or the robot finds itself lost and localizes again.
        Raises LocalizationError when nothing registers at all.
        """
        cfg = self.cfg
        tilt = self.mount.tilt_rad
        fixes: list[tuple[float, PoseFix, int]] = []  # (pan, fix, epipolar support)
        best = None
        for pan_deg in cfg.look_around_deg:
            self.robot.set_pan_tilt(math.radians(pan_deg), tilt)
            frame = self.robot.capture()
            loc = self.localizer.localize(frame.image, method=cfg.thesis_retrieval if cfg.servo != "visnav" else None)
            qf = None
            n_retrieved = min(cfg.candidates, len(loc.candidates))
            for k, vid in enumerate(self._believed_candidates(frame, loc)):
                believed = k >= n_retrieved
                self.belief_registrations += believed
                fix = self.register(int(vid), frame)
                if fix is not None:
                    self.belief_fixes += believed
                    qf = qf if qf is not None else self.localizer.query_features(frame.image)
                    fixes.append((pan_deg, fix, self.epipolar_support(fix, frame.image, qf)))
            best, sure = self._best_fix(fixes)
            if sure:
                break
        self.robot.set_pan_tilt(0.0, tilt)
        if best is None and fixes and cfg.provisional:
            # nothing confirmed: take the strongest fix on trial; tracking confirms it as the robot moves
            # (fixes on new stretches of floor agree with it) or refutes it (lost -> localize again)
            best = max((f for _, f, _ in fixes), key=lambda f: f.registration.inliers)
            self._say(f"no confirmed fix: trying view {best.view_id} ({best.registration.inliers} floor inliers)")
        if best is None:
            raise LocalizationError(f"no place in the memory is confirmed by the floor and the whole image "
                                    f"({len(fixes)} unconfirmed floor registrations)")
        self._anchor(best, math.radians(next(p for p, f, _ in fixes if f is best)))
        self._mark_fix()
        return best

    def epipolar_support(self, fix: PoseFix, image: np.ndarray, query_features=None) -> int:
        """How many of the whole image's matches with the fix's view agree
        with the camera motion the fix implies: Sampson distance under
        ``epipolar_px`` and, triangulated with the fix's metric motion, in
        front of both cameras at 0.1-20 m (a chance epipolar agreement
        usually triangulates behind a camera)."""
        pv, pq = self.localizer.matched_pixels(fix.view_id, image, query_features)
        return epipolar_support(pv, pq, self.exp.intrinsics.K, fix.registration.pose, self.mount.height_m,
                                self.mount.tilt_rad, self.cfg.epipolar_px)

    def _best_fix(self, fixes: list[tuple[float, PoseFix, int]]) -> tuple[PoseFix | None, bool]:
        """(best fix that counts or None, whether it is sure: support and agreement both)."""
        cfg = self.cfg
        best, best_key = None, None
        for _, f, sup in fixes:
            pans = {p for p, g, _ in fixes if _within(f.pose_M, g.pose_M, cfg.confirm_m, cfg.confirm_deg)}
            if sup < cfg.min_support and len(pans) < 2:
                continue
            key = (min(len(pans), 2), sup, f.registration.inliers)
            if best_key is None or key > best_key:
                best, best_key = f, key
        return best, best_key is not None and best_key[0] >= 2 and best_key[1] >= cfg.min_support

    # ------------------------------------------------------------ planning
    def plan(self, start_view: int, goal_view: int) -> tuple[list[int], list[int]]:
        """Dijkstra path of views and its checkpoints (one view per place,
        the goal view last), never along an edge found blocked in this
        mission, nor, while there is another way, along the edges
        :meth:`_cut` judges the same obstacles would block. When those cut
        the goal off, the graph gains this mission's detours over the floor
        map (:meth:`floor_detours`); with none, the plan may take the edges
        that pass an obstacle but were not found blocked themselves (the
        judgement is a guess of the obstacle's size; trying a way beats
        giving up, and ``max_replans`` bounds the tries). Raises
        NoPathError when even then nothing joins them."""
        g = self.graph
        try:
            views = view_path(g, start_view, goal_view, self.cfg.weight, self._cut(start_view, goal_view, g))
        except NoPathError:
            if not self._blocked:
                raise
            if self.floor_detours(start_view, goal_view):
                g = self.graph
                views = view_path(g, start_view, goal_view, self.cfg.weight, self._cut(start_view, goal_view, g))
            else:
                views = view_path(g, start_view, goal_view, self.cfg.weight, set(self._blocked))
        return views, plan_checkpoints(g, views)

    def _cut(self, start_view: int, goal_view: int, graph) -> set[frozenset]:
        """The view pairs a plan over ``graph`` (:attr:`graph`, built once
        per plan) leaves out: the edges found blocked, and
        every other edge between places whose segment (stored positions, M)
        passes within ``detour_avoid_m`` of an obstacle that blocked one (the
        same furniture would block it too), but for those at the start's
        place (the robot stands by the obstacle, and the way it found blocked
        is left out already) and at the goal's (an obstacle there is the end
        game's to judge)."""
        cut = set(self._blocked)
        if not self._blocked_at:
            return cut
        ends = {self.exp.info(start_view)["place"], self.exp.info(goal_view)["place"]}
        for u, v in graph.edges():
            pu, pv = self.exp.info(u)["place"], self.exp.info(v)["place"]
            if pu != pv and not ends & {pu, pv} and self._passes_obstacle(u, v):
                cut.add(frozenset((u, v)))
        return cut

    @property
    def graph(self):
        """The graph plans run on: the memory's, with this mission's detours
        (edges of kind ``"detour"``, no recorded route) where there are any;
        the memory itself never gains them."""
        if not self._detours:
            return self.exp.graph
        g = self.exp.graph.copy()
        g.graph.pop("routing", None)  # the memory's routing graph does not hold the detours
        for e in self._detours:
            if e["a"] in g and e["b"] in g and not self._passes_obstacle(e["a"], e["b"]):
                g.add_edge(e["a"], e["b"], **e)
        return g

    def _passes_obstacle(self, a: int, b: int) -> bool:
        """Whether the segment between views ``a`` and ``b`` (stored poses,
        M) passes within ``detour_avoid_m`` of an obstacle that blocked a way
        in this mission (a detour proposed before it was found is dropped)."""
        pa, pb = self._view_pose(a)[:2], self._view_pose(b)[:2]
        return any(_segment_distance(o, pa, pb) < self.cfg.detour_avoid_m for o in self._blocked_at)

    def floor_detours(self, start_view: int, goal_view: int) -> list[dict]:
        """Straight detours that join the part of the graph the robot can
        still reach (from ``start_view``, without the edges found blocked) to
        the part that leads to ``goal_view``, over floor the explorer saw
        free (the memory's :class:`~visnav.memory.experience.FloorMap`,
        checked between the views' odometry poses in its frame F): place
        pairs at most ``detour_radius_m`` apart whose segment keeps
        ``detour_clearance_m`` of free floor on either side and passes no
        nearer than ``detour_avoid_m`` to an obstacle that blocked a way
        (where the sonars stopped the robot, frame M), cheapest way first
        (the graph's length to the one end, the segment, the graph's length
        from the other to the goal), at most ``detour_edges``, one per pair of
        places. They are added to this mission's plans (:attr:`graph`) and
        returned; none without a floor map. The floor map is of the world
        as explored: a detour over floor that furniture took since is found
        blocked like any way, and left out."""
        cfg = self.cfg
        if cfg.detour_edges == 0:
            return []
        if self._floor is None:
            fmap = self.exp.floor_map()
            self._floor = (fmap, fmap.free_distance_m() if fmap is not None else None)
        fmap, free_m = self._floor
        if fmap is None:
            return []
        g = self.graph
        cut = self._cut(start_view, goal_view, g)
        G = nx.subgraph_view(g, filter_edge=lambda u, v, *k: frozenset((u, v)) not in cut)
        to_start = nx.single_source_dijkstra_path_length(G, start_view, weight="length_m")
        to_goal = nx.single_source_dijkstra_path_length(G, goal_view, weight="length_m")
        if start_view in to_goal:
            return []

        def places(dist: dict) -> list[int]:  # the view of each place nearest along the graph
            best: dict[int, int] = {}
            for v in dist:
                p = self.exp.info(v)["place"]
                if p not in best or dist[v] < dist[best[p]]:
                    best[p] = v
            return list(best.values())

        A, B = places(to_start), places(to_goal)
        PA = np.array([self._view_pose(v)[:2] for v in A])
        PB = np.array([self._view_pose(v)[:2] for v in B])
        D = np.linalg.norm(PA[:, None, :] - PB[None, :, :], axis=2)
        cost = np.array([to_start[v] for v in A])[:, None] + D + np.array([to_goal[v] for v in B])[None, :]
        cost[D > cfg.detour_radius_m] = np.inf
        added: list[dict] = []
        seen: set[frozenset] = set()
        for i, j in zip(*np.unravel_index(np.argsort(cost, axis=None), cost.shape)):
            if not np.isfinite(cost[i, j]) or len(added) >= cfg.detour_edges:
                break
            a, b = A[i], B[j]
            pair = frozenset((self.exp.info(a)["place"], self.exp.info(b)["place"]))
            if pair in seen or frozenset((a, b)) in self._blocked:
                continue
            if self._passes_obstacle(a, b):
                continue
            if not fmap.segment_clear(self.exp.odometry_pose(a)[:2], self.exp.odometry_pose(b)[:2],
                                      cfg.detour_clearance_m, free_m):
                continue
            seen.add(pair)
            length = float(D[i, j])
            added.append({"a": a, "b": b, "rel_pose": relative(self._view_pose(a), self._view_pose(b)),
                          "length_m": length, "time_s": length / self.robot.max_speed[0],
                          "kind": "detour", "info": {}})
        self._detours += added
        return added

    def plan_length_m(self, views: list[int]) -> float:
        """Length (m) of a plan of views: the least ``length_m`` of the graph's edges between each pair."""
        g = self.graph
        return float(sum(min(d["length_m"] for d in g.get_edge_data(u, v).values())
                         for u, v in zip(views[:-1], views[1:])))

    def waypoints(self, views: list[int], checkpoints: list[int]) -> list[tuple[np.ndarray, int | None]]:
        """The positions (frame ``M``) to drive through: each checkpoint's
        base position, preceded by the route the memory recorded on the edge
        that leads there (``info["via"]``, the path actually driven while
        exploring, so the robot goes around what it went around then). An
        edge with no recorded route (a shortcut, a detour) longer than
        ``approach_m`` gets points along its straight line, at most half of
        ``approach_m`` apart, so that the feed-forward drives it to within
        reach of its end (the feedback takes over only there).
        Each item is ``(xy (2,), view id or None)``; the goal view is last."""
        out: list[tuple[np.ndarray, int | None]] = []
        cps = set(checkpoints)
        g = self.graph
        for u, v in zip(views[:-1], views[1:]):
            if self.exp.info(u)["place"] != self.exp.info(v)["place"]:
                data = g.get_edge_data(u, v)
                e = min(data.values(), key=lambda d: d[self.cfg.weight])
                via = self._via_in_M(e)
                if via:
                    out += [(p, None) for p in (via if e["a"] == u else via[::-1])]
                else:
                    a, b = self._view_pose(u)[:2], self._view_pose(v)[:2]
                    n = int(math.ceil(float(np.linalg.norm(b - a)) / (0.5 * self.cfg.approach_m)))
                    if np.linalg.norm(b - a) > self.cfg.approach_m:
                        out += [(a + (b - a) * k / n, None) for k in range(1, n)]
            if v in cps:
                out.append((self._view_pose(v)[:2], v))
        if not out or out[-1][1] != views[-1]:
            out.append((self._view_pose(views[-1])[:2], views[-1]))
        return out

    def _via_in_M(self, edge: dict) -> list[np.ndarray]:
        """An edge's recorded route (``info["via"]``, xy points in the
        odometry's frame F as driven) in the frame of the stored poses (M):
        where loop closure corrected the poses of the edge's end views, each
        point moves with the correction of its ends, blended from ``a`` to
        ``b`` along the route (a leg is at most a few metres, over which the
        correction changes little)."""
        via = [np.asarray(p, float) for p in (edge.get("info") or {}).get("via", [])]
        if not via:
            return via
        fix = [compose(np.asarray(self.exp.info(v)["odom_pose"], float), inverse(self.exp.odometry_pose(v)))
               for v in (edge["a"], edge["b"])]
        if np.allclose(fix[0], 0.0) and np.allclose(fix[1], 0.0):
            return via
        out = []
        for k, p in enumerate(via):
            w = k / max(len(via) - 1, 1)
            d = fix[1] - fix[0]
            t = fix[0] + w * np.array([d[0], d[1], wrap_angle(d[2])])
            out.append(compose(t, np.array([p[0], p[1], 0.0]))[:2])
        return out

    def _view_facing(self, place_view: int, heading_M: float) -> int:
        """The view at ``place_view``'s place whose camera looks most nearly along ``heading_M``."""
        place = self.exp.info(place_view)["place"]
        best, best_d = place_view, math.inf
        for v in self.exp.view_ids:
            inf = self.exp.info(v)
            if inf["place"] != place or not self.registrable(v):
                continue
            d = abs(wrap_angle(inf["odom_pose"][2] + inf["pan_rad"] - heading_M))
            if d < best_d:
                best, best_d = v, d
        return best

    # ------------------------------------------------------------ motion
    def _drive(self, v: float, w: float, res: NavigationResult) -> bool:
        """One control period; False when a bump could not be got around."""
        rep = self.robot.drive(v, w, self.cfg.period_s, stop_on_bump=True)
        ok = True
        if rep.bumped:  # touched something the sonar missed (a table top, a chair seat): go around it
            res.bumps += 1
            ok = self._avoid(res, reverse_m=0.25)
        odom = self.robot.odometry()
        if self._last_odom is not None:  # since the last period, as the crow flies (a detour in between: its net)
            self._path_m += float(np.hypot(*(odom[:2] - self._last_odom[:2])))
        self._count(res, odom)
        self._last_odom = odom
        return ok

    def _count(self, res: NavigationResult, odom: np.ndarray) -> None:
        """Add to ``res.path_length_m`` the odometry's displacement since the last count."""
        if self._counted_odom is not None:
            res.path_length_m += float(np.hypot(*(odom[:2] - self._counted_odom[:2])))
        self._counted_odom = odom

    def sense(self) -> Echoes:
        """A sonar reading merged with the echoes remembered in the
        odometry frame (:class:`~visnav.control.avoid.EchoMemory`)."""
        return self._echoes.observe(self.robot.sonar(), self.robot.odometry(), self.robot.time())

    def clearance_ahead(self, reading, behind: bool = False, margin_m: float | None = None) -> float:
        """Free distance (m) ahead of the chassis along its path (behind it
        with ``behind``) by the sonar ring
        (:meth:`SonarReading.corridor_clearance` with ``body_radius_m`` and
        ``margin_m``, by default ``corridor_margin_m``). A robot with only a
        forward sonar gives its range ahead and no knowledge (infinity)
        behind."""
        margin = self.cfg.corridor_margin_m if margin_m is None else margin_m
        return reading.corridor_clearance(self.body_radius_m, margin, math.pi if behind else 0.0)

    def _drive_checked(self, v: float, distance_m: float, res: NavigationResult) -> float:
        """Drive straight ``distance_m`` at speed ``v`` (negative: backwards)
        with :func:`visnav.control.avoid.drive_checked`: it stops where the sonar ring
        finds less than ``reverse_stop_m`` (backwards) or ``sonar_stop_m``
        (forwards) free in the body's path, or on a bump. Returns the distance
        driven (m); ``res.path_length_m`` counts the odometry's (a straight
        line: its displacement)."""
        cfg = self.cfg
        self._count(res, self.robot.odometry())
        driven = drive_checked(self.robot, v, distance_m, stop_m=cfg.reverse_stop_m if v < 0 else cfg.sonar_stop_m,
                               body_radius_m=self.body_radius_m, margin_m=cfg.corridor_margin_m, period_s=cfg.period_s,
                               sense=self.sense)
        self._count(res, self.robot.odometry())
        return driven

    def _obstacle(self, res: NavigationResult, ahead_m: float = math.inf, detour=None,
                  margin_m: float | None = None) -> bool:
        """Sonar safety (Sect. 3.4): something in the way less than
        ``sonar_stop_m`` ahead (or nearer than the ``ahead_m`` still to go
        plus 0.1 m, so that a servo inches up to a goal beside furniture) in
        the corridor of ``margin_m`` beside the body (default
        ``corridor_margin_m``): wait for a moving obstacle, else go around
        it (``detour()``, when given and it returns True, stands in for the
        usual detour). Returns False when it had to give up."""
        cfg = self.cfg
        stop = min(cfg.sonar_stop_m, ahead_m + 0.1)
        if self.clearance_ahead(self.sense(), margin_m=margin_m) > stop:
            return True
        t0 = self.robot.time()
        while self.robot.time() - t0 < cfg.obstacle_wait_s:  # a person may walk on
            self.robot.drive(0.0, 0.0, 0.2)
            if self.clearance_ahead(self.sense(), margin_m=margin_m) > stop + 0.1:
                return True
        if detour is not None and detour():
            return True
        return self._avoid(res, reverse_m=0.2)

    def free_heading(self, reading, target_rad: float, need_m: float) -> float | None:
        """The heading (rad, base frame) nearest ``target_rad`` among
        ``detour_headings_deg`` whose straight corridor has ``need_m`` free
        by the sonar ring (turning in place is safe: the chassis is round),
        or None. A vector-field-histogram step (Borenstein & Koren 1991)
        over the sonars' echo points."""
        cfg = self.cfg
        return free_heading(reading, target_rad, need_m, [math.radians(d) for d in cfg.detour_headings_deg],
                            body_radius_m=self.body_radius_m, margin_m=cfg.corridor_margin_m)

    def _avoid(self, res: NavigationResult, reverse_m: float) -> bool:
        """Go around something in the way: back off ``reverse_m`` (as far as
        the rear sonars allow), then take the free heading nearest the
        direction of the current target (:meth:`free_heading`; if none, turn
        the body a quarter turn each way and look again) and drive
        ``avoid_drive_m`` along it; the steering then takes the robot on.
        False after ``max_avoidances`` detours on one way to the goal (a
        plan around a blocked edge has as many again; relocalizing does not
        renew them, so an obstacle at the goal ends the mission)."""
        cfg = self.cfg
        res.avoidances += 1
        self._plan_avoidances += 1
        if self._plan_avoidances > cfg.max_avoidances:
            return False
        self._drive_checked(-0.15, reverse_m, res)
        need = cfg.sonar_stop_m + cfg.avoid_drive_m
        target = 0.0
        if self._target_M is not None and self.T_M_F is not None:
            rel = relative(self.pose_M(), np.array([self._target_M[0], self._target_M[1], 0.0]))
            target = math.atan2(rel[1], rel[0])
        turned = 0.0
        for look in (0.0, math.pi / 2, -math.pi):  # body turns: ahead, then left, then right
            if look:
                self.robot.drive(0.0, math.copysign(0.8, look), abs(look) / 0.8)
                turned += look
            b = self.free_heading(self.sense(), float(wrap_angle(target - turned)), need)
            if b is not None:
                self.robot.drive(0.0, math.copysign(0.8, b), abs(b) / 0.8)
                self._drive_checked(0.2, cfg.avoid_drive_m, res)
                return True
        return True

    def _steer_through(self, target_M: np.ndarray) -> tuple[float, float, float]:
        """Feed-forward steering toward a checkpoint's position (no heading goal):
        returns (v, omega, distance)."""
        rel = relative(self.pose_M(), target_M)
        return (*self._steer_through_rel(rel), math.hypot(rel[0], rel[1]))

    def _steer_through_rel(self, rel: np.ndarray) -> tuple[float, float]:
        """(v, omega) heading for the point ``rel[:2]`` of the base frame:
        turn toward it, moving forward only when it is nearly ahead."""
        v, omega, _ = follow_command(math.atan2(rel[1], rel[0]), math.hypot(rel[0], rel[1]), self.cfg.follow,
                                     self.robot.max_speed)
        return v, omega

    def _correct(self, vid: int, res: NavigationResult, frame: Frame | None = None) -> PoseFix | None:
        """Register ``frame`` (default: a new capture) on view ``vid``; a fix
        that agrees with the prediction re-anchors the estimate. Returns it, or None."""
        frame = frame or self.robot.capture()
        fix = self.register(vid, frame)
        if fix is None:
            return None
        if self._agrees(fix):
            self._anchor(fix, frame.pan_rad)
            self._mark_fix()
            res.corrections += 1
            if self.on_fix is not None:
                self.on_fix(frame, fix.pose_M)
            return fix
        res.rejected_corrections += 1
        self._rejected_since_fix += 1
        return None

    # ------------------------------------------------------------ mission
    def navigate(self, goal_view: int) -> NavigationResult:
        """Drive to the pose where ``goal_view`` was taken; see the module docs."""
        cfg = self.cfg
        if goal_view not in self.exp.view_ids:
            raise InvalidInputError(f"no view {goal_view} in this memory")
        if not self.registrable(goal_view):
            raise InvalidInputError(f"goal view {goal_view} was taken at another tilt; it cannot be servoed to")
        res = NavigationResult(goal_view=goal_view)
        t_wall = time.perf_counter()
        t_start = self.robot.time()
        t_end = t_start + cfg.max_time_s
        t_plan = t_start  # when the plan being driven was made
        self._last_odom = self._counted_odom = self.robot.odometry()
        self._blocked = set()  # edges found blocked in this mission
        self._blocked_at, self._detours = [], []
        self._plan_avoidances = 0
        self._echoes.reset()
        try:
            while True:
                fix = self.localize()
                res.start_view = res.start_view if res.start_view >= 0 else fix.view_id
                self._say(f"localized at view {fix.view_id} ({fix.registration.inliers} floor inliers)")
                try:
                    detours = len(self._detours)
                    views, checkpoints = self.plan(self.nearest_view(fix.pose_M), goal_view)
                    for e in self._detours[detours:]:
                        res.detours.append([e["a"], e["b"]])
                        self._say(f"every way through the graph is blocked: a detour over the floor map "
                                  f"from view {e['a']} to view {e['b']} ({e['length_m']:.1f} m)")
                except NoPathError as exc:
                    if not self._blocked:
                        raise
                    res.reason = f"{UNREACHABLE}: every way found is blocked ({exc})"
                    break
                res.plan, res.checkpoints = views, checkpoints
                t_end = max(t_end, t_plan + cfg.time_per_m_s * self.plan_length_m(views))
                if self.on_plan is not None:
                    self.on_plan(views, checkpoints)
                outcome = self._run_plan(checkpoints, res, t_end)
                if outcome == "blocked on the way" and len(res.blocked_edges) < cfg.max_replans:
                    edge = self._edge_at_robot(views)
                    res.blocked_edges.append(list(edge))
                    self._blocked.add(frozenset(edge))
                    here = self.pose_M()  # the obstacle stands ahead, a stopping distance and the body away
                    ahead = cfg.sonar_stop_m + self.body_radius_m
                    self._blocked_at.append(here[:2] + ahead * np.array([math.cos(here[2]), math.sin(here[2])]))
                    t_plan = self.robot.time()  # another way: the time it needs from here (the detours took theirs)
                    self._plan_avoidances = 0  # another way: as many detours again
                    self._say(f"the way from view {edge[0]} to view {edge[1]} is blocked: planning around it")
                    continue
                if outcome != "lost":
                    res.reason = {"blocked on the way": f"{UNREACHABLE}: the way is still blocked after "
                                                        f"{len(res.blocked_edges)} other ways were tried",
                                  "blocked at the goal": f"{UNREACHABLE}: something stands at the goal's place "
                                                         f"and will not move"}.get(outcome, outcome)
                    break
                res.relocalizations += 1
                if res.relocalizations > cfg.max_relocalizations:
                    res.reason = "lost, and relocalization did not help"
                    break
                self._echoes.reset()  # a robot that was carried would remember echoes where they are not
                self._say("lost: relocalizing")
        except LocalizationError as exc:
            res.reason = str(exc)
        except NoPathError as exc:
            res.reason = str(exc)
            raise
        finally:
            res.stale_frames = self.stale_frames
            res.belief_registrations, res.belief_fixes = self.belief_registrations, self.belief_fixes
            res.time_s = self.robot.time() - t_start
            res.wall_time_s = time.perf_counter() - t_wall
            self.robot.drive(0.0, 0.0, cfg.period_s)
        res.reached = res.reason == "reached"
        return res

    def _mark_fix(self) -> None:
        self._fix_time, self._fix_path = self.robot.time(), self._path_m
        self._rejected_since_fix = 0

    def _lost(self) -> bool:
        """No fix accepted for ``lost_after_m`` of driving while registrations
        contradicted the prediction (the robot was carried off, or its fix
        was false), for ``lost_blind_m`` without any registration (a stretch
        with little floor in view: odometry drifts about 1 % of the way), or
        for ``lost_after_s``."""
        since = self._path_m - self._fix_path
        return ((since > self.cfg.lost_after_m and self._rejected_since_fix > 0)
                or since > self.cfg.lost_blind_m
                or self.robot.time() - self._fix_time > self.cfg.lost_after_s)

    def nearest_view(self, pose_M: np.ndarray, pan_rad: float = 0.0, exclude=None) -> int:
        """The stored view whose camera is nearest the camera of a base pose
        in ``M`` with the head at ``pan_rad`` (distance plus 0.5 m per radian
        of camera heading): where a plan starts, and the view most likely
        to register. ``exclude``: a view id, or several, to leave out."""
        cam = compose(pose_M, _ground_in_base(self.mount.forward_m, pan_rad))
        skip = () if exclude is None else tuple(np.atleast_1d(exclude).tolist())
        return self.localizer.nearest_view(cam, tilt_rad=self.mount.tilt_rad, exclude=skip,
                                           forward_m=self.mount.forward_m)

    def refix(self, frame: Frame, candidates: int = 3) -> PoseFix | None:
        """Re-fix the pose estimate on ``frame`` away from any plan: register
        it on the ``candidates`` stored views nearest its estimated camera,
        nearest first, and anchor on the first fix within the gate of the
        odometry prediction (``gate_m``, ``gate_deg``); None when none agrees
        (the estimate stays). ``on_fix`` is not called: the caller decides
        what the frame is for. LocalizationError without an estimate."""
        pose = self.pose_M(np.asarray(frame.odom_pose, float))
        tried: list[int] = []
        for _ in range(candidates):
            v = self.nearest_view(pose, frame.pan_rad, exclude=tried)
            if v is None:
                break
            tried.append(v)
            fix = self.register(v, frame)
            if fix is not None and self._agrees(fix):
                self._anchor(fix, frame.pan_rad)
                self._mark_fix()
                return fix
        return None

    def drive_straight(self, distance_m: float, speed_m_s: float) -> float:
        """Drive straight ``distance_m`` at ``speed_m_s`` (negative: backwards)
        with the sonar checks of :meth:`_drive_checked`, outside a mission;
        returns the distance driven (m)."""
        return self._drive_checked(speed_m_s, distance_m, NavigationResult(goal_view=-1))

    def _say(self, msg: str) -> None:
        if self.say is not None:
            self.say(msg)

    def _trace(self, res: NavigationResult, phase: str) -> None:
        p = self.pose_M()
        res.trace.append([self.robot.time(), float(p[0]), float(p[1]), float(p[2]), phase])

    def _edge_at_robot(self, views: list[int]) -> tuple[int, int]:
        """The edge of the view path ``views`` that the robot is on: the pair
        of consecutive views of different places whose stored positions
        (frame M) make the segment nearest the robot's estimated position."""
        here = self.pose_M()[:2]
        best, best_d = (views[0], views[1]), math.inf
        for u, v in zip(views[:-1], views[1:]):
            if self.exp.info(u)["place"] == self.exp.info(v)["place"]:
                continue
            d = _segment_distance(here, self._view_pose(u)[:2], self._view_pose(v)[:2])
            if d < best_d:
                best, best_d = (u, v), d
        return best

    def _run_plan(self, checkpoints: list[int], res: NavigationResult, t_end: float) -> str:
        cfg = self.cfg
        goal = checkpoints[-1]
        goal_M = self._view_pose(goal)
        last_corr = self.robot.time()
        self._mark_fix()
        # ---- feed forward through the intermediate places and the recorded routes between them
        wps = self.waypoints(res.plan, checkpoints)
        res.waypoints = [p.tolist() for p, _ in wps]
        i = 0
        while i < len(wps) - 1:
            if self.robot.time() > t_end:
                return "time limit"
            here = self.pose_M()
            straight = math.hypot(*relative(here, goal_M)[:2])
            if straight < cfg.approach_m:
                ahead = [here[:2]] + [p for p, _ in wps[i:]]
                along = sum(math.hypot(*(b - a)) for a, b in zip(ahead, ahead[1:]))
                if along < 1.3 * straight + 0.2:
                    break  # the goal is in reach with no detour left: feedback on it from here
            # a waypoint a little further along that is nearer than the current one: take it (smooths corners)
            d_i = math.hypot(*(wps[i][0] - here[:2]))
            later = [j for j in range(i + 1, min(i + 3, len(wps) - 1)) if math.hypot(*(wps[j][0] - here[:2])) < d_i]
            if later:
                i = max(later)
            target, view = wps[i]
            self._target_M = target
            v, w, dist = self._steer_through(np.array([target[0], target[1], 0.0]))
            if dist < (cfg.pass_radius_m if view is not None else cfg.via_radius_m):
                i += 1
                continue
            if self.robot.time() - last_corr >= cfg.correct_every_s:
                last_corr = self.robot.time()
                frame = self.robot.capture()
                fixed = False
                if view is not None:
                    fixed = self._correct(self._view_facing(view, here[2]), res, frame) is not None
                if not fixed:
                    self._correct(self.nearest_view(self.pose_M(frame.odom_pose), frame.pan_rad), res, frame)
                if self.on_frame is not None:
                    self.on_frame(frame, self.pose_M(frame.odom_pose))
                if self._lost():
                    return "lost"
            if v > 0 and not self._obstacle(res):
                return "blocked on the way"
            if not self._drive(v, w, res):
                return "blocked on the way"
            self._trace(res, "feed-forward")
        # ---- to within reach of the goal, then feedback on it
        if cfg.servo != "visnav":
            return self._feedback_thesis(goal, goal_M, res, t_end)
        return self._feedback(goal, goal_M, res, t_end)

    def goal_anchors(self, goal: int) -> list[int]:
        """The views the final servo can register on: the goal view first,
        then the other views taken at the goal's place from the same base
        pose (within 1 cm and 0.5 degrees: other head angles), nearest the
        goal's camera heading first."""
        info = self.exp.info(goal)
        place, heading = info["place"], info["pan_rad"]
        others = [v for v in self.exp.view_ids
                  if v != goal and self.exp.info(v)["place"] == place and self.registrable(v)
                  and _within(self._view_pose(v), self._view_pose(goal), 0.01, 0.5)]
        others.sort(key=lambda v: abs(float(wrap_angle(self.exp.info(v)["pan_rad"] - heading))))
        return [goal] + others

    def _feedback(self, goal: int, goal_M: np.ndarray, res: NavigationResult, t_end: float) -> str:
        """Servo on the goal pose. The camera looks along an *anchor* view's
        heading and registers on it every period: the goal view, or, when it
        has not registered for ``anchor_patience_s`` (its floor changed: moved
        furniture, a person standing on it), the next view of the goal's
        place (:meth:`goal_anchors`), which fixes the same base pose."""
        cfg = self.cfg
        tilt = self.mount.tilt_rad
        anchors = self.goal_anchors(goal)
        self._target_M = goal_M[:2]
        k, anchor_since = 0, self.robot.time()
        steer = UnicycleServo(cfg.gains, *self.robot.max_speed, aligned_rad=math.radians(cfg.aligned_deg))
        self._turning = self._backing = self.settled = False
        self._lining_up, self._lineups = None, 0
        self._park_attempts = 0
        last_other = last_anchor_fix = -math.inf
        while True:
            if self.robot.time() > t_end:
                return "time limit"
            anchor = anchors[k]
            frame = self.robot.capture()
            fresh = self._correct(anchor, res, frame) is not None
            if fresh:
                anchor_since = last_anchor_fix = self.robot.time()
                if anchor not in res.goal_anchors_used:
                    res.goal_anchors_used.append(anchor)
            elif self.robot.time() - anchor_since >= cfg.anchor_patience_s and len(anchors) > 1:
                k, anchor_since = (k + 1) % len(anchors), self.robot.time()
            if not fresh and self.robot.time() - last_other >= cfg.correct_every_s:
                # nothing at the goal registers (yet): the stored view nearest the camera keeps the estimate
                last_other = self.robot.time()
                near = self.nearest_view(self.pose_M(frame.odom_pose), frame.pan_rad, exclude=anchor)
                if near is not None:
                    self._correct(near, res, frame)
            if self._lost():
                return "lost"
            res.feedback_iterations += 1
            g = relative(self.pose_M(frame.odom_pose), goal_M)  # goal in the base frame
            res.final_goal_in_base = g.tolist()
            e, th = math.hypot(g[0], g[1]), float(wrap_angle(g[2]))
            # the estimate is confirmed by a fix on a view of the goal's place now or a moment ago (a fix on
            # another view is not enough: a false one, on a floor that repeats, passes the gate)
            confirmed = fresh or self.robot.time() - last_anchor_fix <= cfg.confirm_within_s
            if confirmed and e < cfg.stop_translation_m and abs(math.degrees(th)) < cfg.stop_rotation_deg:
                return "reached"
            v, w = self._feedback_command(g, steer)
            if steer.done or (self.settled and abs(math.degrees(th)) < cfg.aligned_deg):
                if confirmed:
                    return "reached"
                v, w = 0.0, 0.0  # wait for a registration to confirm
            # keep the camera looking along the anchor's heading: the same floor stays in view
            pan = th + float(self.exp.info(anchors[k])["pan_rad"])
            self.robot.set_pan_tilt(self._pan_toward(pan, frame.pan_rad), tilt, wait=False)
            lineups = self._lineups
            if v > 0 and not self._obstacle(res, ahead_m=self._still_to_go(g), detour=self._line_up,
                                            margin_m=self._approach_margin()):
                return "blocked at the goal"
            if self._lineups > lineups:
                continue  # a line-up began: a new command, toward the line
            if not self._drive(v, w, res):
                return "blocked at the goal"
            self._trace(res, "feedback")

    def _lineup_point(self, g: np.ndarray) -> np.ndarray:
        """The point (2,) ``lineup_m`` behind the goal on its line of
        heading, in the base frame (m), for the goal pose ``g`` (3,) in the
        base frame (m, rad)."""
        return g[:2] - self.cfg.lineup_m * np.array([math.cos(g[2]), math.sin(g[2])])

    def _still_to_go(self, g: np.ndarray) -> float:
        """How far (m) the final approach still has to drive to where it is
        heading: the line-up point while lining up to it, else the goal
        (``g`` (3,), the goal pose in the base frame, m and rad)."""
        p = self._lineup_point(g) if self._lining_up == "point" else g[:2]
        return math.hypot(p[0], p[1])

    def _approach_margin(self) -> float:
        """The margin (m) beside the body of the final approach's sonar
        check: ``lineup_margin_m`` on a line-up's straight leg (slow, the
        heading held on the line, the floor its view saw free), else
        ``corridor_margin_m``."""
        return self.cfg.lineup_margin_m if self._lining_up == "straight" else self.cfg.corridor_margin_m

    def _line_up(self) -> bool:
        """Something stays in the way of the final approach: whether to line
        up (``lineup_*``) instead of the usual detour. Yes while attempts are
        left, but not on the way to the line (that way is not free either:
        the line-up is dropped). A robot that came at a goal in a tight spot
        from the side meets the furniture beside it; the goal's own line of
        heading is floor its view saw free."""
        cfg = self.cfg
        if self._lining_up == "point":
            self._lining_up = None
            return False
        if self._lineups >= cfg.lineup_attempts:
            return False
        self._lineups += 1
        self._lining_up = "point"
        self._say("something in the way near the goal: lining up behind it on its line of heading")
        return True

    def _feedback_thesis(self, goal: int, goal_M: np.ndarray, res: NavigationResult, t_end: float) -> str:
        """The thesis's final approach (``servo="thesis"``): every period the
        goal pose in the base frame comes from the image homography between
        the frame and the goal view (the memory's stored features of the goal
        view, :meth:`Localizer.matched_pixels`), decomposed
        (:class:`HomographyGoal`: the planar-motion solution nearest the
        prediction; the floor at the camera height, or a wall whose distance
        the fix at the start of the approach scales), and drives the polar
        law of ``thesis_servo.gains`` with the head along the goal view's
        heading. The rest is the navigator's own, as in :meth:`_feedback`: a
        measurement outside ``gate_m``/``gate_deg`` of the odometry's
        prediction is not believed, the odometry carries the estimate between
        believed measurements, the robot is lost by :meth:`_lost` (the
        mission relocalizes), and the sonar and bump safety. It stops on a
        believed measurement whose matched features move less than 1 px from
        the goal view's, or that is within ``thesis_servo``'s stop tolerances.
        With ``servo="essential"`` the measurement is :class:`EssentialGoal`'s
        (the essential matrix, then PnP on the goal scene's triangulated
        structure) and all the rest is the same."""
        cfg, sc = self.cfg, self.cfg.thesis_servo
        info = self.exp.info(goal)
        goal_pan, goal_tilt = float(info["pan_rad"]), float(info["tilt_rad"])
        matches = lambda image: self.localizer.matched_pixels(goal, image)  # noqa: E731
        if cfg.servo == "essential":
            meter = EssentialGoal(self.robot, sc, goal_pan, goal_tilt, matches)
            res.goal_measurements = meter.models  # counted as the approach goes
        else:
            meter = HomographyGoal(self.robot, self.exp.view(goal).image, sc, goal_pan, goal_tilt, matches=matches)
        steer = UnicycleServo(sc.gains, *self.robot.max_speed)
        self._target_M = goal_M[:2]
        g = relative(self.pose_M(), goal_M)  # from the fix until the first homography
        how = "essential matrix" if cfg.servo == "essential" else "image homography"
        self._say(f"servoing on view {goal} by its {how} from {math.hypot(g[0], g[1]):.2f} m, "
                  f"{math.degrees(g[2]):.0f} deg (the goal view's head at {math.degrees(goal_pan):.0f} deg)")
        self.robot.set_pan_tilt(self._pan_toward(g[2] + goal_pan, 0.0), goal_tilt)
        self._mark_fix()
        odo_prev = self.robot.odometry()
        for _ in range(sc.max_iterations):
            if self.robot.time() > t_end:
                return "time limit"
            frame = self.robot.capture()
            g = compose(inverse(relative(odo_prev, np.asarray(frame.odom_pose, float))), g)  # odometry predicts
            odo_prev = np.asarray(frame.odom_pose, float)
            m = None if self.stale(frame) else meter.measure(frame, goal_hint=g)
            if m is not None and not _within(m[0], g, cfg.gate_m, cfg.gate_deg):
                res.rejected_corrections += 1  # far from where odometry puts the goal: not believed
                self._rejected_since_fix += 1
                m = None
            if m is not None:
                g, disp = m
                res.corrections += 1
                self._mark_fix()
            if self._lost():
                return "lost"
            res.feedback_iterations += 1
            res.final_goal_in_base = g.tolist()
            e, th = math.hypot(g[0], g[1]), float(wrap_angle(g[2]))
            if m is not None and (disp < 1.0 or (e < sc.stop_translation_m and abs(math.degrees(th)) < sc.stop_rotation_deg)):
                return "reached"
            v, w = steer(g)
            if steer.done:
                if m is not None:
                    return "reached"
                v, w = 0.0, 0.0  # wait for a believed measurement to confirm
            self.robot.set_pan_tilt(self._pan_toward(th + goal_pan, frame.pan_rad), goal_tilt, wait=False)
            if v > 0 and not self._obstacle(res, ahead_m=e):
                return "blocked at the goal"
            if not self._drive(v, w, res):
                return "blocked at the goal"
            self._trace(res, "feedback")
        return f"the {cfg.servo} servo did not converge in {sc.max_iterations} periods"

    def _feedback_command(self, g: np.ndarray, steer: UnicycleServo) -> tuple[float, float]:
        """(v, omega) toward the goal pose ``g`` (3,) in the base frame.

        Beyond ``approach_m``: as in feed-forward. A goal heading more than
        ``point_first_deg`` away is reached in two moves (drive to the goal's
        position, then turn in place): the polar law would swing a wide loop
        for it. Otherwise the Aicardi et al. law of :class:`UnicycleServo`.

        The end game (*parking*): a robot beside its goal (within
        ``park_radius_m`` of it and ``park_depth_m`` of its depth along the
        goal heading, but more than ``park_lateral_m`` off the goal's line of
        heading) cannot get there by turning and creeping (turning
        toward a goal 4 cm to the side undoes the heading, turning back undoes
        the approach, and the two repeat). It backs straight off along the
        goal heading to ``park_backoff_m`` behind the goal and approaches
        again, up to ``park_attempts`` times; after that it settles: it turns
        to the goal heading and stops where it is (:attr:`settled`).
        """
        cfg = self.cfg
        e, th = math.hypot(g[0], g[1]), float(wrap_angle(g[2]))
        v_max, w_max = self.robot.max_speed
        k_turn = cfg.gains.k_turn
        c, s_ = math.cos(g[2]), math.sin(g[2])
        if self._lining_up == "point":  # to the point lineup_m behind the goal on its line
            p = self._lineup_point(g)
            if math.hypot(p[0], p[1]) > cfg.lineup_reached_m:  # turn in place toward it (a round chassis), go
                bearing = math.atan2(p[1], p[0])
                w = float(np.clip(k_turn * bearing, -w_max, w_max))
                return (0.0 if abs(bearing) > math.radians(cfg.turn_done_deg) else cfg.park_speed_m_s), w
            self._lining_up = "face"
        if self._lining_up == "face":  # turn in place to face the goal
            bearing = math.atan2(g[1], g[0])
            if abs(bearing) > math.radians(cfg.lineup_face_deg):
                return 0.0, float(np.clip(k_turn * bearing, -w_max, w_max))
            self._lining_up = "straight"
        # goal position in the goal's own frame: how far the robot is behind it and beside its line
        behind, beside = c * g[0] + s_ * g[1], -s_ * g[0] + c * g[1]
        if self._lining_up == "straight":  # along the line, to the goal's depth; then turn to its heading there
            if behind > cfg.park_depth_m:
                aim = g[:2] - max(behind - cfg.lineup_lookahead_m, 0.0) * np.array([c, s_])
                bearing = math.atan2(aim[1], aim[0])
                return cfg.park_speed_m_s * max(0.0, math.cos(bearing)), float(np.clip(k_turn * bearing, -w_max,
                                                                                       w_max))
            self._lining_up, self.settled = None, True
        if e > cfg.approach_m:
            return self._steer_through_rel(g)
        if self._backing:
            room = self.clearance_ahead(self.sense(), behind=True) > cfg.reverse_stop_m
            if behind < cfg.park_backoff_m and e < 2 * cfg.park_backoff_m and room:
                return -cfg.park_speed_m_s, float(np.clip(k_turn * th, -w_max, w_max))
            self._backing = False
            steer.aligning = False
        if self.settled:
            return 0.0, float(np.clip(k_turn * th, -w_max, w_max))
        if (e < cfg.park_radius_m and abs(behind) < cfg.park_depth_m and abs(beside) > cfg.park_lateral_m
                and not steer.aligning and abs(th) < math.radians(cfg.turn_done_deg)):
            self._turning = False
            room = self.clearance_ahead(self.sense(), behind=True) > cfg.reverse_stop_m + 0.1
            if self._park_attempts < cfg.park_attempts and room:
                self._park_attempts += 1
                self._backing = True
                return -cfg.park_speed_m_s, float(np.clip(k_turn * th, -w_max, w_max))
            self.settled = True
            return 0.0, float(np.clip(k_turn * th, -w_max, w_max))
        if self._turning:  # latched until the heading is nearly right (no chattering at the radius)
            if abs(th) > math.radians(cfg.turn_done_deg) and e < 4 * cfg.point_first_radius_m:
                return 0.0, float(np.clip(k_turn * th, -w_max, w_max))
            self._turning = False
        elif abs(th) > math.radians(cfg.point_first_deg) and not steer.aligning:
            if e > cfg.point_first_radius_m:
                v, w = self._steer_through_rel(g)
                return min(v, cfg.gains.gamma * e), w
            self._turning = True
            return 0.0, float(np.clip(k_turn * th, -w_max, w_max))
        return steer(g)

    def _pan_toward(self, direction_rad: float, current_pan: float) -> float:
        """The head angle within its limits that points the camera along
        ``direction_rad`` (base frame), nearest the current pan."""
        lo, hi = self.mount.pan_limits_rad
        options = [direction_rad + k * 2 * math.pi for k in (-1, 0, 1)]
        inside = [p for p in options if lo + 0.02 <= p <= hi - 0.02]
        if not inside:
            return float(np.clip(direction_rad, lo + 0.02, hi - 0.02))
        return float(min(inside, key=lambda p: abs(p - current_pan)))


def navigate(robot: Robot, experience: VisualExperience, goal_view: int, config: NavigationConfig | None = None,
             progress=None) -> NavigationResult:
    """One mission: :meth:`Navigator.navigate` with a fresh navigator."""
    return Navigator(robot, experience, config, progress).navigate(goal_view)
