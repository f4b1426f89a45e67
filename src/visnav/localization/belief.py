"""Where a moving robot may be among the memory's views: a belief over places
kept from its stream of frames and its odometry.

A robot that drives knows its pose from its last floor fix and odometry; it
loses it when the floor stops registering (a stretch with no floor in view, a
blinded camera) or when it is carried off. A single frame then retrieves its
place with no regard to where the robot just was. :class:`PlaceBelief` keeps
that regard: a discrete Bayes filter over the stored views
(:class:`~visnav.appearance.retrieval.OdometryPlaceFilter`, the odometry's
camera motion as its motion model, the frames' retrieval scores as its
likelihood) that an accepted fix resets to the views around the fixed
camera. The navigator registers the views it believes most besides those the
frame retrieves (:meth:`visnav.navigation.Navigator.localize`), so a robot
that lost its track looks first where its odometry says it went, and the
filter's jump probability leaves room for a kidnap.

Frames: ``M`` the memory's frame, ``F`` the robot's odometry frame; a camera
pose is the planar pose (x, y, psi) of its ground frame (m, rad), as
:meth:`~visnav.memory.VisualExperience.camera_ground_pose` gives it for a view.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from visnav.appearance.retrieval import OdometryPlaceFilter, Ranking
from visnav.errors import InvalidInputError
from visnav.geometry.pose import relative

__all__ = ["PlaceBeliefConfig", "PlaceBelief"]


@dataclass(frozen=True)
class PlaceBeliefConfig:
    """Settings of :class:`PlaceBelief`: the motion model's spread
    (``sigma_m`` + ``sigma_per_m`` x the step's length, m) and ``jump``
    probability of :class:`~visnav.appearance.retrieval.OdometryPlaceFilter`
    (its defaults); ``fix_sigma_m``: the spread of the belief over the views
    around a fixed camera (m, in the views' distance ``|dp| + 0.5 m/rad
    |dpsi|``; a fix is good to centimetres, the views are spaced about half a
    metre); ``candidates``: how many of the views believed most the
    navigator registers besides the retrieved ones (0: the belief is not
    kept)."""

    sigma_m: float = 0.5
    sigma_per_m: float = 0.1
    jump: float = 0.05
    fix_sigma_m: float = 0.3
    candidates: int = 3

    def validate(self) -> None:
        if not (self.sigma_m > 0 and self.sigma_per_m >= 0 and self.fix_sigma_m > 0):
            raise InvalidInputError("sigma_m and fix_sigma_m must be > 0 and sigma_per_m >= 0")
        if not 0.0 < self.jump <= 1.0:
            raise InvalidInputError(f"jump must be in (0, 1], got {self.jump}")
        if self.candidates < 0:
            raise InvalidInputError(f"candidates must be >= 0, got {self.candidates}")


class PlaceBelief:
    """The belief over ``view_ids`` whose cameras are at ``camera_poses``
    ((N, 3) in ``M``); see the module docs."""

    def __init__(self, view_ids, camera_poses: np.ndarray, config: PlaceBeliefConfig | None = None):
        self.cfg = config or PlaceBeliefConfig()
        self.cfg.validate()
        self.view_ids = [int(v) for v in view_ids]
        P = np.asarray(camera_poses, float)
        if P.shape != (len(self.view_ids), 3):
            raise InvalidInputError(f"camera_poses must be ({len(self.view_ids)}, 3), got {P.shape}")
        self.filter = OdometryPlaceFilter(P, sigma_m=self.cfg.sigma_m, sigma_per_m=self.cfg.sigma_per_m,
                                          jump=self.cfg.jump)
        self._row = {v: i for i, v in enumerate(self.view_ids)}
        self._last_F: np.ndarray | None = None
        #: a fix has set the belief since the last reset (before one, it holds only what frames retrieved)
        self.informed = False

    @classmethod
    def of_memory(cls, memory, config: PlaceBeliefConfig | None = None) -> "PlaceBelief":
        """Over every view of a :class:`~visnav.memory.VisualExperience`."""
        ids = memory.view_ids
        return cls(ids, np.array([memory.camera_ground_pose(v) for v in ids]).reshape(len(ids), 3), config)

    @property
    def belief(self) -> np.ndarray:
        """(N,) probabilities over ``view_ids``."""
        return self.filter.belief

    def reset(self) -> None:
        """Know nothing (uniform), and no last camera."""
        self.filter.reset()
        self._last_F = None
        self.informed = False

    def _motion(self, camera_F: np.ndarray):
        c = np.asarray(camera_F, float).reshape(3)
        if not np.isfinite(c).all():
            raise InvalidInputError(f"the camera pose must be finite, got {c}")
        motion = None if self._last_F is None else relative(self._last_F, c)
        self._last_F = c
        return motion

    def observe(self, ranking: Ranking, camera_F: np.ndarray) -> np.ndarray:
        """Fold in one frame: its ranking (``views`` are view ids; scores as
        :meth:`OdometryPlaceFilter.update` takes them) and its camera pose in
        ``F`` at capture; the belief first moves by the camera's motion
        since the previous frame or fix. Returns the belief (N,)."""
        rows = [self._row.get(int(v), -1) for v in ranking.views]
        keep = np.array([r >= 0 for r in rows], bool)
        s = ranking.score if ranking.score is not None else ranking.similarity
        r = Ranking(np.array([r for r in rows if r >= 0], np.int64), np.asarray(ranking.similarity, float)[keep],
                    None, np.asarray(s, float)[keep])
        return self.filter.update(r, self._motion(camera_F))

    def fix(self, camera_M: np.ndarray, camera_F: np.ndarray) -> np.ndarray:
        """An accepted floor fix: the camera is at ``camera_M`` (in ``M``),
        ``camera_F`` (in ``F``) at that moment. The belief becomes
        ``exp(-d^2 / (2 fix_sigma^2))`` over the views' distance ``d`` to it,
        with the jump probability spread over all. Returns the belief (N,)."""
        d = self.filter.distances(camera_M)
        b = np.exp(-0.5 * (d / self.cfg.fix_sigma_m) ** 2)
        n = len(b)
        b = (1 - self.cfg.jump) * b / b.sum() + self.cfg.jump / n if b.sum() > 0 else np.full(n, 1.0 / n)
        self.filter.belief = b
        self._last_F = np.asarray(camera_F, float).reshape(3)
        self.informed = True
        return b

    def candidates(self, k: int, exclude=()) -> list[int]:
        """The ``k`` view ids believed most, best first, leaving out ``exclude``."""
        order = np.argsort(-self.filter.belief, kind="stable")
        skip = {int(v) for v in exclude}
        out = []
        for i in order:
            v = self.view_ids[int(i)]
            if v not in skip:
                out.append(v)
                if len(out) == k:
                    break
        return out
