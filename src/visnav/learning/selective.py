r"""Selective learning (Sect. 5.5, 2.2.5): the memory learns the frames it gets wrong.

While the robot works, each frame it sees with a known pose (from its last
fix and odometry) is localized, and the answer is compared with what the
robot knows:

1. *Known*: the retrieved view is the stored view nearest the frame's camera
   (within ``place_tolerance_m`` and ``heading_tolerance_deg``) with a
   similarity of at least ``min_similarity``. Nothing is learnt: the memory
   already answers right here (the thesis's "otherwise, it is rejected").
2. Otherwise the frame is a candidate. It is learnt only when it registers
   on the floor of the stored view nearest its pose (or first of the view
   the robot's own fix registered it on, where the caller gives it) with at least
   ``min_floor_inliers`` (:meth:`~visnav.localization.Localizer.floor_pose`):
   that measures its pose in the memory frame and proves it shows this
   place. A frame that does not register (a covered camera, a blurred or
   foreign image) is never learnt, so a pass of wrong frames cannot replace
   good views.
3. Learning: within ``replace_within_m`` and ``replace_within_deg`` of that
   view the frame *replaces* it (its appearance no longer matches: the
   place changed; id, pose and edges stay); farther away it is *added* as a
   new view of that view's place, joined to it by an edge with the
   registered relative pose. Beyond the view budget (``budget`` x the views
   exploration stored) the views of least utility (below) are evicted by
   :meth:`SelectiveLearner.settle`, which the robot calls when it is not on
   a mission (no view of a plan being driven may vanish); until then the
   memory may run over the budget by ``overflow`` of it, and beyond that a
   new view is refused. With ``evict`` off, new views stop at the budget.
   The incremental appearance model (``ikpca``,
   :class:`~visnav.appearance.ikpca.IncrementalKernelPCA`) takes the frame's
   landmarks (eq. 5.25 for one chunk). The view, its edge and the model are
   stored in one transaction; the localizer follows (its ``hybrid`` index
   appends a new view without a rebuild).

Utility (beyond the thesis). The learner counts, per view, how often
retrieval answered it (``retrieved``), how often that answer was right
(``confirmed``: a "known" frame) and how often it was wrong where the frame
then registered on the floor of the view nearest its pose (``failed``: the
robot really was elsewhere; an unverified frame counts for nothing, so a
covered camera or a foreign world cannot wear good views out). The counts
are written to the store's ``view_stats`` with each learnt frame and on
:meth:`SelectiveLearner.flush`. A view's utility is

.. math:: u = \frac{c + 1}{c + f + 2}\,\bigl(1 - \max_j s_j\bigr)

(``c`` confirmed, ``f`` failed), the Laplace-smoothed rate at which its
retrievals were right, times its
uniqueness, ``s_j`` being the cosine similarity of its whole-image
descriptor to that of each other view within ``neighbourhood_m`` (a view
that its neighbours duplicate is worth little). Eviction takes the view of
least utility that is neither the view the frame registered on nor the last
view of its place, and keeps the paths through it
(:meth:`~visnav.memory.experience.VisualExperience.remove_view`).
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
    #: most views, as a multiple of the views exploration stored (the memory's "explored" views)
    budget: float = 1.5
    #: beyond the budget, evict the views of least utility at :meth:`SelectiveLearner.settle` (False: refuse new views)
    evict: bool = True
    #: how far (a fraction of the budget, at least one view) new views may run over it until the next settle
    overflow: float = 0.1
    #: views within this distance (m) of a view are its neighbours in its uniqueness (module docs)
    neighbourhood_m: float = 1.0
    #: least robot time (s) between two learnt frames whose cameras lie within the place and heading tolerance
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
    was due but the memory is full and ``evict`` is off), ``"wait"`` (too
    soon after the last learnt frame, and near it); ``retrieved`` / ``expected`` the view retrieved and
    the view nearest the known pose; ``view_id`` the view added or replaced.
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
        self.max_views = int(math.floor(self.cfg.budget * memory.explored_views()))
        self._last_learnt_s = -math.inf
        self._last_learnt_cam: np.ndarray | None = None  # the camera ground pose (M) of the last frame learnt
        self.counts: dict[str, int] = {}
        #: view statistics counted since the last write to the store ({view id: {counter: increment}})
        self._pending: dict[int, dict] = {}
        #: the views evicted so far, in order
        self.evicted: list[int] = []
        self._added_since_settle: set[int] = set()

    def _camera(self, pose_M: np.ndarray, pan_rad: float) -> np.ndarray:
        return compose(np.asarray(pose_M, float), np.array([self.forward_m, 0.0, float(pan_rad)]))

    def observe(self, frame: Frame, pose_M: np.ndarray, registered_on: int | None = None) -> Decision:
        """Check one frame whose base pose in ``M`` the robot knows
        (``pose_M`` (3,), from its last fix and odometry) and learn it when
        the memory gets it wrong (module docs). ``registered_on``: a view the
        robot has just registered this frame on (its fix); its floor is
        tried first, then that of the view nearest the pose."""
        pose_M = np.asarray(pose_M, float).reshape(3)
        if not np.isfinite(pose_M).all():
            raise InvalidInputError(f"the frame's pose must be finite, got {pose_M}")
        if registered_on is not None and registered_on not in self.memory:
            raise InvalidInputError(f"no view {registered_on} in this memory")
        d = self._decide(frame, pose_M, registered_on)
        self.counts[d.action] = self.counts.get(d.action, 0) + 1
        if d.learnt:
            self._last_learnt_s = frame.timestamp_s
            self._last_learnt_cam = self._camera(pose_M, frame.pan_rad)
        return d

    def _count(self, vid: int | None, right: bool, t: float) -> None:
        """One retrieval of view ``vid`` at robot time ``t`` (s), right or wrong."""
        if vid is None or vid not in self.memory:  # nothing retrieved, or a view evicted since
            return
        c = self._pending.setdefault(int(vid), {"retrieved": 0, "confirmed": 0, "failed": 0, "last_used": 0.0})
        c["retrieved"] += 1
        c["confirmed" if right else "failed"] += 1
        c["last_used"] = max(c["last_used"], float(t))

    def flush(self) -> None:
        """Write the view statistics counted since the last write (one transaction)."""
        pending = {v: c for v, c in self._pending.items() if v in self.memory}
        if pending:
            self.memory.db.update_view_stats(pending)
        self._pending = {}

    def utilities(self, view_ids=None) -> dict[int, float]:
        """``{view id: utility}`` (module docs) of ``view_ids`` (default all),
        from the stored counts and those not yet written."""
        mem = self.memory
        ids = mem.view_ids
        want = ids if view_ids is None else list(view_ids)
        stats = mem.view_stats()
        D = mem.descriptors(ids).astype(np.float64)
        D /= np.maximum(np.linalg.norm(D, axis=1, keepdims=True), 1e-12)
        P = np.array([mem.info(v)["odom_pose"][:2] for v in ids], float)
        row = {v: i for i, v in enumerate(ids)}
        out = {}
        for v in want:
            i = row[v]
            st, pend = stats[v], self._pending.get(v, {})
            c, f = (st[k] + pend.get(k, 0) for k in ("confirmed", "failed"))
            near = np.flatnonzero(np.linalg.norm(P - P[i], axis=1) <= self.cfg.neighbourhood_m)
            near = near[near != i]
            unique = 1.0 - (float(np.max(D[near] @ D[i])) if len(near) else 0.0)
            out[v] = (c + 1.0) / (c + f + 2.0) * max(unique, 0.0)
        return out

    def settle(self) -> list[int]:
        """Write the pending counts, then evict views of least utility until
        the memory is within its budget (module docs), never the last view
        of a place nor a view added since the last settle (it has had no
        chance to be retrieved yet); one transaction. Call it when the robot
        is not on a mission. Returns the views evicted."""
        mem, gone = self.memory, []
        with mem.db.transaction():
            self.flush()
            while self.cfg.evict and len(mem) > self.max_views:
                per_place: dict[int, int] = {}
                for v in mem.view_ids:
                    per_place[mem.info(v)["place"]] = per_place.get(mem.info(v)["place"], 0) + 1
                cands = [v for v in mem.view_ids
                         if per_place[mem.info(v)["place"]] > 1 and v not in self._added_since_settle]
                if not cands:
                    break
                u = self.utilities(cands)
                worst = min(cands, key=lambda v: (u[v], v))
                mem.remove_view(worst)
                gone.append(int(worst))
        self.evicted += gone
        self._added_since_settle = set()
        return gone

    def _decide(self, frame: Frame, pose_M: np.ndarray, registered_on: int | None = None) -> Decision:
        cfg = self.cfg
        cam = self._camera(pose_M, frame.pan_rad)
        if frame.timestamp_s - self._last_learnt_s < cfg.min_interval_s and self._last_learnt_cam is not None and \
                self._within(self._last_learnt_cam, cam):
            return Decision("wait")
        expected = self.localizer.nearest_view(cam, tilt_rad=frame.tilt_rad, forward_m=self.forward_m)
        if expected is None:
            return Decision("unverified")
        try:
            loc = self.localizer.localize(frame.image, cfg.method)
        except LocalizationError:
            loc = None
        retrieved = None if loc is None else int(loc.view_id)
        sim = 0.0 if loc is None else float(loc.similarity)
        t = frame.timestamp_s
        if retrieved is not None and sim >= cfg.min_similarity and self._near(retrieved, cam):
            self._count(retrieved, True, t)
            return Decision("known", retrieved, expected, sim)
        rel, inliers = None, 0
        for vid in dict.fromkeys([v for v in (registered_on, expected) if v is not None]):
            rel, inliers = self.localizer.floor_pose(vid, frame.image)
            if rel is not None and inliers >= cfg.min_floor_inliers:
                expected = vid
                break
        if rel is None or inliers < cfg.min_floor_inliers:
            return Decision("unverified", retrieved, expected, sim, inliers)
        # verified: the robot is at the expected view, so the retrieval was wrong (or right but unsure)
        self._count(retrieved, retrieved is not None and self._near(retrieved, cam), t)
        # the frame's camera in M, measured: the expected view's camera composed with the registration
        cam_M = compose(self.memory.camera_ground_pose(expected), inverse(rel))
        base_M = compose(cam_M, inverse(np.array([self.forward_m, 0.0, float(frame.pan_rad)])))
        off = relative(self.memory.camera_ground_pose(expected), cam_M)
        if math.hypot(off[0], off[1]) <= cfg.replace_within_m and abs(math.degrees(off[2])) <= cfg.replace_within_deg:
            return self._learn(frame, expected, None, retrieved, sim, inliers)
        room = self.max_views + (max(1, int(cfg.overflow * self.max_views)) if cfg.evict else 0)
        if len(self.memory) >= room:
            return Decision("budget", retrieved, expected, sim, inliers)
        return self._learn(frame, expected, base_M, retrieved, sim, inliers)

    def _near(self, vid: int, cam: np.ndarray) -> bool:
        return self._within(self.memory.camera_ground_pose(vid), cam)

    def _within(self, a: np.ndarray, b: np.ndarray) -> bool:
        """Two camera ground poses (3,) within the place and heading tolerance."""
        d = relative(a, b)
        return math.hypot(d[0], d[1]) <= self.cfg.place_tolerance_m and \
            abs(math.degrees(d[2])) <= self.cfg.heading_tolerance_deg

    def _learn(self, frame: Frame, expected: int, base_M, retrieved, sim: float, inliers: int) -> Decision:
        """Replace ``expected`` by the frame (``base_M`` None) or add the frame
        at ``base_M`` joined to it; update the incremental models and write
        the pending view statistics; one transaction."""
        mem = self.memory
        models = {name: self.localizer.model(name) for name in self.cfg.models}
        lm = extract_landmarks(frame.image, mem.config.landmarks).vectors
        info = mem.info(expected)
        extra = {"landmarks": len(lm)}
        with mem.db.transaction():
            self.flush()
            if base_M is None:
                mem.replace_view(expected, frame.image, pan_rad=frame.pan_rad, tilt_rad=frame.tilt_rad,
                                 timestamp_s=frame.timestamp_s)
                vid, action = expected, "learnt-replaced"
            else:
                vid = mem.add_view(frame.image, base_M, pan_rad=frame.pan_rad, tilt_rad=frame.tilt_rad,
                                   timestamp_s=frame.timestamp_s, place=info["place"], facing=info["facing"])
                mem.add_edge(expected, vid, relative(np.asarray(info["odom_pose"], float), base_M), kind="learnt")
                mem.db.update_view_stats({}, origin={vid: "learnt"})
                self._added_since_settle.add(vid)
                action = "learnt-added"
            for name, model in models.items():
                if len(lm):
                    model.partial_fit(lm)
                mem.set_model(name, model)
        return Decision(action, retrieved, expected, sim, inliers, vid, extra)
