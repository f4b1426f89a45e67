"""Qualitative localization (Sect. 4.2): which stored view is the query most like?

Each stored view contributes its landmark features (an appearance model such
as :class:`~visnav.appearance.kpca.KernelPCA` applied to its patches). Each
landmark of the query votes for the views of its ``k`` nearest stored
landmarks, weighted by the similarity ``s = exp(-eps ||F_i - F_j||)``, which
is one minus the thesis's distance ``d = 1 - exp(-eps ||F_i - F_j||)``
(eq. 4.1). The view with the largest weighted sum wins; the sum divided by
the number of query landmarks is the similarity degree in [0, 1] (1: every
query landmark found an identical stored one in that view).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from sklearn.neighbors import NearestNeighbors

from visnav.appearance.landmarks import LandmarkConfig, Landmarks, extract_landmarks
from visnav.errors import InvalidInputError, LocalizationError

__all__ = ["Ranking", "LandmarkVoting"]


@dataclass(frozen=True)
class Ranking:
    """Candidate view indices, best first, with their similarity degrees."""

    views: np.ndarray
    similarity: np.ndarray

    @property
    def best(self) -> int:
        return int(self.views[0])


class LandmarkVoting:
    """Retrieval by landmark voting over an appearance model.

    Parameters
    ----------
    model : estimator with ``fit`` / ``transform``
        Maps landmark vectors (N, size*size) to features (N, d), e.g.
        ``KernelPCA(10)`` or ``sklearn.decomposition.PCA(10)``.
    k : int
        Stored landmarks each query landmark votes for.
    landmarks : LandmarkConfig
    """

    def __init__(self, model, k: int = 5, landmarks: LandmarkConfig | None = None, max_fit_samples: int = 2000,
                 seed: int = 0):
        self.model = model
        self.k = k
        self.landmarks = landmarks or LandmarkConfig()
        self.max_fit_samples = max_fit_samples
        self.seed = seed

    def fit(self, images: list[np.ndarray]) -> "LandmarkVoting":
        """Build the memory from the stored views' images."""
        if not images:
            raise LocalizationError("the memory is empty: no views to localize against")
        lms = [extract_landmarks(im, self.landmarks) for im in images]
        vecs = [lm.vectors for lm in lms]
        owner = np.concatenate([np.full(len(v), i) for i, v in enumerate(vecs)])
        V = np.vstack(vecs)
        if len(V) < 2:
            raise LocalizationError("the stored views have no landmarks (no texture)")
        rng = np.random.default_rng(self.seed)
        sample = V if len(V) <= self.max_fit_samples else V[rng.choice(len(V), self.max_fit_samples, replace=False)]
        self.model.fit(sample)
        F = self.model.transform(V)
        self.features_ = F
        self.owner_ = owner
        self.n_views_ = len(images)
        self.nn_ = NearestNeighbors(n_neighbors=min(self.k, len(F))).fit(F)
        d, _ = self.nn_.kneighbors(F[: min(len(F), 500)], n_neighbors=min(2, len(F)))
        med = float(np.median(d[:, -1])) or 1.0
        self.eps_ = math.log(2.0) / med  # similarity 0.5 at the typical nearest-neighbour distance
        return self

    def rank(self, image: np.ndarray, landmarks: Landmarks | None = None) -> Ranking:
        """All stored views ranked for one query image."""
        if not hasattr(self, "features_"):
            raise InvalidInputError("the retrieval index is not built; call fit first")
        lm = landmarks if landmarks is not None else extract_landmarks(image, self.landmarks)
        scores = np.zeros(self.n_views_)
        if len(lm) == 0:
            return Ranking(np.arange(self.n_views_), scores)
        F = self.model.transform(lm.vectors)
        d, idx = self.nn_.kneighbors(F)
        sim = np.exp(-self.eps_ * d)
        for row_s, row_i in zip(sim, idx):
            # a landmark votes once per view (its best match there)
            seen = {}
            for s, i in zip(row_s, row_i):
                v = int(self.owner_[i])
                seen[v] = max(seen.get(v, 0.0), float(s))
            for v, s in seen.items():
                scores[v] += s
        scores /= len(lm)
        order = np.argsort(-scores, kind="stable")
        return Ranking(order, scores[order])
