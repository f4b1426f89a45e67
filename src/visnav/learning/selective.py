"""Selective learning (Sect. 5.5, 2.2.5): the memory learns the frames it gets wrong.

While the robot works, each frame it sees with a known pose (from its last
fix and odometry) is localized, and the answer is compared with what the
robot knows:

1. *Known*: the retrieved view is the stored view nearest the frame's camera
   (within ``place_tolerance_m`` and ``heading_tolerance_deg``) with a
   similarity of at least ``min_similarity``. Nothing is learnt: the memory
   already answers right here (the thesis's "otherwise, it is rejected").
2. Otherwise the frame is a candidate. It is learnt only when it registers
   on the floor of the stored view nearest its pose with at least
   ``min_floor_inliers`` (:meth:`~visnav.localization.Localizer.floor_pose`):
   that measures its pose in the memory frame and proves it shows this
   place. A frame that does not register (a covered camera, a blurred or
   foreign image) is never learnt, so a pass of wrong frames cannot replace
   good views.
3. Learning: within ``replace_within_m`` and ``replace_within_deg`` of that
   view the frame *replaces* it (its appearance no longer matches: the
   place changed; id, pose and edges stay); farther away it is *added* as a
   new view of that view's place, joined to it by an edge with the
   registered relative pose. Adding stops at the view budget
   (``budget`` x the views held when learning began); then only replacing.
   The incremental appearance model (``ikpca``,
   :class:`~visnav.appearance.ikpca.IncrementalKernelPCA`) takes the frame's
   landmarks (eq. 5.25 for one chunk). The view, its edge and the model are
   stored in one transaction; the localizer follows (its ``hybrid`` index
   appends a new view without a rebuild).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from visnav.appearance.landmarks import extract_landmarks
from visnav.errors import InvalidInputError, LocalizationError
from visnav.geometry.pose import compose, inverse, relative
from visnav.localization import Localizer
from visnav.memory.experience import VisualExperience
from visnav.robot import Frame

__all__ = ["LearningConfig", "Decision", "SelectiveLearner"]


@dataclass(frozen=True)
class LearningConfig:
    """When a frame is learnt, and how the memory may grow (see the module docs)."""

    #: the localization method whose answers are checked (and so improved)
    method: str = "hybrid"
    min_similarity: float = 0.3
    place_tolerance_m: float = 0.5
    heading_tolerance_deg: float = 30.0
    min_floor_inliers: int = 60
    replace_within_m: float = 0.15
    replace_within_deg: float = 10.0
    #: most views, as a multiple of the views the memory held when learning began
    budget: float = 1.5
    #: least robot time (s) between two learnt frames
    min_interval_s: float = 2.0
    #: incremental appearance models updated with each learnt frame
    models: tuple[str, ...] = ("ikpca",)

    def validate(self) -> None:
        from visnav.memory.experience import METHODS  # noqa: PLC0415

        if self.method not in METHODS:
            raise InvalidInputError(f"unknown localization method {self.method!r}; choose one of {', '.join(METHODS)}")
        if self.budget < 1.0 or self.min_floor_inliers < 1 or self.min_interval_s < 0:
            raise InvalidInputError("budget must be >= 1, min_floor_inliers >= 1 and min_interval_s >= 0")
        if any(m != "ikpca" for m in self.models):
            raise InvalidInputError(f"only the incremental model 'ikpca' learns; got {self.models}")


@dataclass
class Decision:
    """What :meth:`SelectiveLearner.observe` did with one frame.

    ``action``: ``"known"``, ``"learnt-added"``, ``"learnt-replaced"``,
    ``"unverified"`` (not registered on the floor), ``"budget"`` (a new view
    was due but the memory is full), ``"wait"`` (too soon after the last);
    ``retrieved`` / ``expected`` the view retrieved and the view nearest the
    known pose; ``view_id`` the view added or replaced.
    """

    action: str
    retrieved: int | None = None
    expected: int | None = None
    similarity: float = 0.0
    floor_inliers: int = 0
    view_id: int | None = None
    info: dict = field(default_factory=dict)

    @property
    def learnt(self) -> bool:
        return self.action.startswith("learnt")


class SelectiveLearner:
    """Learns a robot's frames into its memory (module docs).

    ``memory`` must be open for writing; ``localizer`` reads the same memory
    (a new one is made if None). ``forward_m`` is the robot's pan-axis offset
    (the camera mount's; default the memory's).
    """

    def __init__(self, memory: VisualExperience, localizer: Localizer | None = None,
                 config: LearningConfig | None = None, *, forward_m: float | None = None):
        self.cfg = config or LearningConfig()
        self.cfg.validate()
        if memory.db.read_only:
            raise InvalidInputError("a memory opened read-only cannot learn; open it for writing")
        if memory.camera_height_m is None:
            raise InvalidInputError("this memory does not know its camera's height and tilt: frames cannot be "
                                    "registered on its floor")
        self.memory = memory
        self.localizer = localizer if localizer is not None else Localizer(memory)
        self.forward_m = memory.camera_forward_m if forward_m is None else float(forward_m)
        self.max_views = int(math.floor(self.cfg.budget * len(memory)))
        self._last_learnt_s = -math.inf
        self.counts: dict[str, int] = {}

    def _camera(self, pose_M: np.ndarray, pan_rad: float) -> np.ndarray:
        return compose(np.asarray(pose_M, float), np.array([self.forward_m, 0.0, float(pan_rad)]))

    def observe(self, frame: Frame, pose_M: np.ndarray) -> Decision:
        """Check one frame whose base pose in ``M`` the robot knows
        (``pose_M`` (3,), from its last fix and odometry) and learn it when
        the memory gets it wrong (module docs)."""
        pose_M = np.asarray(pose_M, float).reshape(3)
        if not np.isfinite(pose_M).all():
            raise InvalidInputError(f"the frame's pose must be finite, got {pose_M}")
        d = self._decide(frame, pose_M)
        self.counts[d.action] = self.counts.get(d.action, 0) + 1
        if d.learnt:
            self._last_learnt_s = frame.timestamp_s
        return d

    def _decide(self, frame: Frame, pose_M: np.ndarray) -> Decision:
        cfg = self.cfg
        if frame.timestamp_s - self._last_learnt_s < cfg.min_interval_s:
            return Decision("wait")
        cam = self._camera(pose_M, frame.pan_rad)
        expected = self.localizer.nearest_view(cam, tilt_rad=frame.tilt_rad, forward_m=self.forward_m)
        if expected is None:
            return Decision("unverified")
        try:
            loc = self.localizer.localize(frame.image, cfg.method)
        except LocalizationError:
            loc = None
        retrieved = None if loc is None else int(loc.view_id)
        sim = 0.0 if loc is None else float(loc.similarity)
        if retrieved is not None and sim >= cfg.min_similarity and self._near(retrieved, cam):
            return Decision("known", retrieved, expected, sim)
        rel, inliers = self.localizer.floor_pose(expected, frame.image)
        if rel is None or inliers < cfg.min_floor_inliers:
            return Decision("unverified", retrieved, expected, sim, inliers)
        # the frame's camera in M, measured: the expected view's camera composed with the registration
        cam_M = compose(self.memory.camera_ground_pose(expected), inverse(rel))
        base_M = compose(cam_M, inverse(np.array([self.forward_m, 0.0, float(frame.pan_rad)])))
        off = relative(self.memory.camera_ground_pose(expected), cam_M)
        if math.hypot(off[0], off[1]) <= cfg.replace_within_m and abs(math.degrees(off[2])) <= cfg.replace_within_deg:
            return self._learn(frame, expected, None, retrieved, sim, inliers)
        if len(self.memory) >= self.max_views:
            return Decision("budget", retrieved, expected, sim, inliers)
        return self._learn(frame, expected, base_M, retrieved, sim, inliers)

    def _near(self, vid: int, cam: np.ndarray) -> bool:
        d = relative(self.memory.camera_ground_pose(vid), cam)
        return math.hypot(d[0], d[1]) <= self.cfg.place_tolerance_m and \
            abs(math.degrees(d[2])) <= self.cfg.heading_tolerance_deg

    def _learn(self, frame: Frame, expected: int, base_M, retrieved, sim: float, inliers: int) -> Decision:
        """Replace ``expected`` by the frame (``base_M`` None) or add the frame
        at ``base_M`` joined to it; update the incremental models; one
        transaction."""
        mem = self.memory
        models = {name: self.localizer.model(name) for name in self.cfg.models}
        lm = extract_landmarks(frame.image, mem.config.landmarks).vectors
        info = mem.info(expected)
        with mem.db.transaction():
            if base_M is None:
                mem.replace_view(expected, frame.image, pan_rad=frame.pan_rad, tilt_rad=frame.tilt_rad,
                                 timestamp_s=frame.timestamp_s)
                vid, action = expected, "learnt-replaced"
            else:
                vid = mem.add_view(frame.image, base_M, pan_rad=frame.pan_rad, tilt_rad=frame.tilt_rad,
                                   timestamp_s=frame.timestamp_s, place=info["place"], facing=info["facing"])
                mem.add_edge(expected, vid, relative(np.asarray(info["odom_pose"], float), base_M), kind="learnt")
                action = "learnt-added"
            for name, model in models.items():
                if len(lm):
                    model.partial_fit(lm)
                mem.set_model(name, model)
        return Decision(action, retrieved, expected, sim, inliers, vid, {"landmarks": len(lm)})
