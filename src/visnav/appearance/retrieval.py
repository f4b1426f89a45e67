"""Qualitative localization (Sect. 4.2): which stored view is the query most like?

Three retrievers share one contract (``fit(images)``, ``add(images)`` where
supported, ``rank(image) -> Ranking``):

* :class:`LandmarkVoting` -- the thesis's method, below.
* :class:`FeatureMatchRetrieval` -- the thesis's SIFT comparison: count ratio-
  test feature matches against every stored view.
* :class:`HybridRetrieval` -- visnav's default: a dense-SIFT whole-image
  descriptor (:mod:`~visnav.appearance.global_descriptor`, searched through
  an exact or HNSW index) and visual words
  (:mod:`~visnav.appearance.vocabulary`) shortlist views, then feature
  matches re-rank the shortlist (optionally verified by a robust
  homography).

:class:`SequenceFilter` adds the consistency of a robot's ordered queries.

Landmark voting:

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
from collections import deque
from dataclasses import dataclass

import cv2
import numpy as np
from sklearn.neighbors import NearestNeighbors

from visnav.appearance.global_descriptor import GlobalDescriptorConfig, global_descriptor, global_descriptors
from visnav.appearance.index import make_index
from visnav.appearance.landmarks import LandmarkConfig, Landmarks, extract_landmarks
from visnav.appearance.vocabulary import BagOfWords, Vocabulary, VocabularyConfig
from visnav.errors import DegenerateGeometryError, InvalidInputError, LocalizationError
from visnav.geometry.estimation import estimate_homography
from visnav.vision.features import FeatureConfig, Features, detect, match, to_grey

__all__ = ["Ranking", "LandmarkVoting", "FeatureMatchRetrieval", "HybridConfig", "HybridRetrieval",
           "DescriptorMeanShift", "DescriptorStandardiser", "SequenceFilter", "OdometryPlaceFilter", "local_features",
           "verified_inliers"]


@dataclass(frozen=True)
class Ranking:
    """Candidate view indices, best first, with their similarity degrees."""

    views: np.ndarray
    similarity: np.ndarray
    #: feature matches (or verified inliers) per candidate, where the method counts them
    matches: np.ndarray | None = None
    #: the score the candidates are ordered by (None: the similarity)
    score: np.ndarray | None = None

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
        """Build the memory from the stored views' images (fits the model)."""
        if not images:
            raise LocalizationError("the memory is empty: no views to localize against")
        return self.fit_vectors([extract_landmarks(im, self.landmarks).vectors for im in images])

    def fit_vectors(self, vectors: list[np.ndarray], *, fit_model: bool = True) -> "LandmarkVoting":
        """Build the memory from each view's landmark vectors (n_i, size*size).

        With ``fit_model=False`` the model is used as it is (already fitted,
        e.g. loaded from a store or updated incrementally).
        """
        if not vectors:
            raise LocalizationError("the memory is empty: no views to localize against")
        owner = np.concatenate([np.full(len(v), i) for i, v in enumerate(vectors)])
        V = np.vstack(vectors)
        if len(V) < 2:
            raise LocalizationError("the stored views have no landmarks (no texture)")
        if fit_model:
            rng = np.random.default_rng(self.seed)
            sample = V if len(V) <= self.max_fit_samples else V[rng.choice(len(V), self.max_fit_samples, replace=False)]
            self.model.fit(sample)
        F = self.model.transform(V)
        self.features_ = F
        self.owner_ = owner
        self.n_views_ = len(vectors)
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


# ---------------------------------------------------------------- local features
def local_features(image: np.ndarray, cfg: FeatureConfig, min_width: int) -> Features:
    """Features of ``image`` upscaled (bicubic) to at least ``min_width`` pixels.

    Small images leave ORB's 31-pixel patches little room: on 160 x 120
    corridor images, 1000 ORB features at 640 px found the right place for
    64 % of queries against 50 % at 320 px. Keypoints are returned in the
    upscaled image's pixels.
    """
    grey = to_grey(image)
    if grey.shape[1] < min_width:
        f = min_width / grey.shape[1]
        grey = cv2.resize(grey, (min_width, round(grey.shape[0] * f)), interpolation=cv2.INTER_CUBIC)
    return detect(grey, cfg)


def verified_inliers(fq: Features, fr: Features, pairs: np.ndarray, threshold_px: float = 6.0) -> int:
    """Inliers of a robust homography (MAGSAC++) fitted to the matches ``pairs``;
    0 when no homography is consistent with them."""
    if len(pairs) < 8:
        return 0
    try:
        fit = estimate_homography(fr.xy[pairs[:, 1]].astype(np.float64), fq.xy[pairs[:, 0]].astype(np.float64),
                                  threshold_px=threshold_px, max_iters=500, refine=False)
    except DegenerateGeometryError:
        return 0
    return fit.n_inliers


def _check_images(images) -> None:
    if len(images) == 0:
        raise LocalizationError("the memory is empty: no views to localize against")


class FeatureMatchRetrieval:
    """Rank every stored view by its number of ratio-test feature matches with
    the query (the thesis compared its KPCA with SIFT matching this way)."""

    def __init__(self, features: FeatureConfig | None = None, min_width: int = 640):
        self.features = features or FeatureConfig(max_features=1000)
        self.min_width = min_width

    def fit(self, images) -> "FeatureMatchRetrieval":
        _check_images(images)
        self.features_ = [local_features(im, self.features, self.min_width) for im in images]
        return self

    def add(self, images) -> None:
        self.features_.extend(local_features(im, self.features, self.min_width) for im in images)

    @classmethod
    def from_features(cls, features: list[Features], config: FeatureConfig, min_width: int) -> "FeatureMatchRetrieval":
        """Rebuild from stored features (no images needed)."""
        if not features:
            raise LocalizationError("the memory is empty: no views to localize against")
        r = cls(config, min_width)
        r.features_ = list(features)
        return r

    def rank(self, image: np.ndarray) -> Ranking:
        if not hasattr(self, "features_"):
            raise InvalidInputError("the retrieval index is not built; call fit first")
        fq = local_features(image, self.features, self.min_width)
        counts = np.array([len(match(fq, f, self.features)) for f in self.features_], float)
        order = np.argsort(-counts, kind="stable")
        sim = counts[order] / max(len(fq), 1)
        return Ranking(order, sim, counts[order], counts[order])


@dataclass(frozen=True)
class HybridConfig:
    """Settings of :class:`HybridRetrieval`.

    ``shortlist`` views go on to the local re-ranking (50: on the
    development world 20 lost views seen from a turned heading, while the
    corridor set gave 0.811 with 20 and with 50, 0.748 with all 111). They
    are the best by the coarse score: the dense-grid similarity, plus, with
    ``bag_of_words``, the visual-word similarity
    (:mod:`~visnav.appearance.vocabulary`), each standardised over the
    candidates of both. The final score mixes the coarse score and the
    match count (or, with ``verify``, the homography inliers), each
    standardised over the shortlist, with weight ``local_weight`` on the
    local part (0.5: neither cue is trusted more than the other).

    Why the words: the grid descriptor keeps the layout, which a view from
    close up loses after a small sideways step. On a memory built by
    exploration (178 views, lab-cluttered seed 2) the grid alone put the
    nearest view among its first 50 for 0.74-0.83 of the queries, the sum
    with the words for 0.88-0.94.
    """

    shortlist: int = 50
    local_weight: float = 0.5
    features: FeatureConfig = FeatureConfig(max_features=1000)
    min_width: int = 640
    descriptor: GlobalDescriptorConfig = GlobalDescriptorConfig()
    index: str = "auto"
    verify: bool = False
    bag_of_words: bool = True
    vocabulary: VocabularyConfig = VocabularyConfig()
    #: re-rank only on local evidence (0: re-rank every query). A query's own evidence is strong when one of
    #: the ``verify_top`` shortlisted views with most matches has at least this many homography inliers with
    #: it; a stream's, when at least ``evidence_min_share`` of its last ``evidence_window`` queries had strong
    #: evidence of their own. With neither, the whole-image descriptor's order stands. On images whose local
    #: features carry no information about the place (64 x 32 px railway frames, summer against winter:
    #: matches, inliers and visual words all at chance) re-ranking threw away most of what the descriptor had
    #: right; there, wrong places reached at most 19 inliers, while 46 % of the corridor set's queries passed
    #: 25 (so a quarter of a window tells the two apart with room to spare; 0.1-0.4 gave the same on both)
    rerank_min_inliers: int = 25
    #: how many of the shortlisted views (those with most matches) are verified by a homography for the gate
    verify_top: int = 5
    #: queries over which the share with strong local evidence is kept (0: each query on its own evidence)
    evidence_window: int = 20
    #: the share of the window with strong evidence above which every query of the stream is re-ranked
    evidence_min_share: float = 0.25
    #: the stream's mean descriptor is moved onto the memory's (:class:`DescriptorMeanShift`); the stream's
    #: mean starts as this many frames at the memory's mean (0: no shift). Measured: the descriptor alone on
    #: corridor_vpr 0.658 -> 0.739 and on nordland_dev 0.234 -> 0.312 with 20 (10-50 within 0.01 / 0.02)
    domain_prior_frames: int = 20
    #: order the first stage by per-dimension standardised descriptors (:class:`DescriptorStandardiser`):
    #: the memory's by its own mean and spread, the query by the stream's running mean and spread (started as
    #: ``domain_prior_frames`` frames at the memory's), each spread floored at ``domain_spread_floor`` times
    #: the memory's mean spread. The index then holds the standardised rows (the descriptors come back from
    #: them and each row's norm); the similarity reported stays the cosine of the mean-shifted query.
    #: Measured (recall@1, corridor_vpr / nordland_dev): the first stage 0.739 / 0.312 -> 0.865 / 0.296, the
    #: sequence matcher over it 0.937 / 0.840 -> 0.946 / 0.916 (floor 0.5; 1.0 gives 0.865 / 0.306 and the
    #: hybrid 0.856 on the corridor). Off by default until the simulated worlds' localization is measured with it
    domain_spread: bool = False
    domain_spread_floor: float = 0.5

    def validate(self) -> None:
        if self.rerank_min_inliers < 0:
            raise InvalidInputError(f"rerank_min_inliers must be >= 0, got {self.rerank_min_inliers}")
        if self.verify_top < 1 or self.evidence_window < 0:
            raise InvalidInputError(f"verify_top must be >= 1 and evidence_window >= 0, got {self.verify_top} "
                                    f"and {self.evidence_window}")
        if self.domain_prior_frames < 0:
            raise InvalidInputError(f"domain_prior_frames must be >= 0, got {self.domain_prior_frames}")
        if not (math.isfinite(self.domain_spread_floor) and self.domain_spread_floor > 0):
            raise InvalidInputError(f"domain_spread_floor must be > 0, got {self.domain_spread_floor}")
        if not 0.0 <= self.evidence_min_share <= 1.0:
            raise InvalidInputError(f"evidence_min_share must be in [0, 1], got {self.evidence_min_share}")
        if self.shortlist < 1:
            raise InvalidInputError(f"shortlist must be >= 1, got {self.shortlist}")
        if not 0.0 <= self.local_weight <= 1.0:
            raise InvalidInputError(f"local_weight must be in [0, 1], got {self.local_weight}")
        self.vocabulary.validate()


class DescriptorMeanShift:
    """First-moment domain adaptation of whole-image descriptors for a stream
    of queries: each query descriptor ``g`` (D,) becomes
    ``unit(g - mean_q + mean_M)``, where ``mean_M`` is the mean descriptor of
    the memory's views and ``mean_q`` the running mean of the stream's
    descriptors so far (this one included), started as ``prior_frames``
    frames at ``mean_M`` so that the first queries are left nearly as they
    are.

    Under a change of season or lighting every descriptor of the stream
    moves the same way (snow brightens every ground, a dim room flattens
    every gradient); that common move is what the dot product with the
    memory's views then mistakes for a change of place. Subtracting each
    domain's own mean is the per-domain feature standardisation of
    Schubert, Neubert and Protzel ("Unsupervised learning methods for visual
    place recognition in discretely and continuously changing
    environments", ICRA 2020), here online (causal) and on the query side
    only, so that the memory's vectors and their index stay as stored.
    The running mean assumes the stream's frames are spread over the
    memory's places; a stream that dwells at one place pulls it there.
    """

    def __init__(self, memory_mean: np.ndarray, prior_frames: int):
        self.mean_M = np.asarray(memory_mean, np.float64).copy()
        self.prior = int(prior_frames)
        self._n_views = 0
        self.reset()

    @classmethod
    def of(cls, descriptors: np.ndarray, prior_frames: int) -> "DescriptorMeanShift":
        """From the memory's descriptors (N, D)."""
        D = np.asarray(descriptors)  # summed in float64 without a float64 copy (20 000 views: 1.4 GB)
        shift = cls(D.mean(axis=0, dtype=np.float64) if len(D) else np.zeros(D.shape[1]), prior_frames)
        shift._n_views = len(D)
        return shift

    def reset(self) -> None:
        """Forget the stream (new conditions, a new camera)."""
        self._sum = self.prior * self.mean_M
        self._n = self.prior

    def add_views(self, descriptors: np.ndarray) -> None:
        """The memory gained views (M, D): its mean follows."""
        D = np.asarray(descriptors)
        total = self.mean_M * self._n_views + D.sum(axis=0, dtype=np.float64)
        self._n_views += len(D)
        self.mean_M = total / max(self._n_views, 1)

    def __call__(self, g: np.ndarray) -> np.ndarray:
        """Fold the query descriptor ``g`` (D,) into the stream's mean and
        return it shifted (D,), float32, unit L2 norm."""
        g = np.asarray(g, np.float64)
        self._sum = self._sum + g
        self._n += 1
        v = g - self._sum / self._n + self.mean_M
        n = float(np.linalg.norm(v))
        return (v / n if n > 0 else v).astype(np.float32)


class DescriptorStandardiser:
    """Second-moment domain adaptation of whole-image descriptors: the
    per-domain feature standardisation of Schubert, Neubert and Protzel
    (ICRA 2020) with both moments, the query side online.

    A memory descriptor ``r`` (D,) becomes ``unit((r - mean_M) / (sd_M + f))``
    and a query ``g`` becomes ``unit((g - mean_q) / (sd_q + f))``, where
    ``mean_M``, ``sd_M`` are the per-dimension mean and spread of the
    memory's views when it was built, ``mean_q``, ``sd_q`` those of the
    query stream so far (this query included), started as ``prior_frames``
    frames with the memory's moments, and the floor ``f`` is
    ``floor`` times the mean of ``sd_M`` (a dimension that hardly varies is
    not blown up into noise). Dividing by the spread weighs each grid
    cell's gradient bins by how much they vary across places rather than
    by their size, and the stream's own spread undoes a change of contrast
    common to its frames. Views added later are standardised with the
    moments of the build (so that stored rows never change); a memory
    rebuilt from all its views has the moments of all of them. The stream
    assumption is :class:`DescriptorMeanShift`'s.
    """

    def __init__(self, mean: np.ndarray, sd: np.ndarray, prior_frames: int, floor: float):
        self.mean_M = np.asarray(mean, np.float64).copy()
        self.sd_M = np.asarray(sd, np.float64).copy()
        self.floor_ = float(floor) * float(self.sd_M.mean()) if len(self.sd_M) else 0.0
        self.prior = int(prior_frames)
        self.reset()

    @classmethod
    def of(cls, descriptors: np.ndarray, prior_frames: int, floor: float) -> "DescriptorStandardiser":
        """From the memory's descriptors (N, D), N >= 1."""
        D = np.asarray(descriptors)
        mean = D.mean(axis=0, dtype=np.float64)
        sq = np.einsum("ij,ij->j", D, D, dtype=np.float64) / len(D)
        return cls(mean, np.sqrt(np.maximum(sq - mean**2, 0.0)), prior_frames, floor)

    def reset(self) -> None:
        """Forget the stream."""
        self._sum = self.prior * self.mean_M
        self._sq = self.prior * (self.sd_M**2 + self.mean_M**2)
        self._n = self.prior

    def memory(self, descriptors: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Memory rows (N, D) standardised with the build's moments: float32
        rows of unit L2 norm, and each row's norm before it was normalised
        (N,), from which :meth:`original` gives the rows back."""
        Z = (np.asarray(descriptors, np.float64) - self.mean_M) / (self.sd_M + self.floor_)
        n = np.linalg.norm(Z, axis=1)
        return (Z / np.where(n > 0, n, 1.0)[:, None]).astype(np.float32), n

    def original(self, rows: np.ndarray, norms: np.ndarray) -> np.ndarray:
        """The descriptors (N, D) float32 that :meth:`memory` turned into ``rows`` (N, D) with ``norms`` (N,)."""
        return (np.asarray(rows, np.float64) * np.asarray(norms, np.float64)[:, None] * (self.sd_M + self.floor_)
                + self.mean_M).astype(np.float32)

    def __call__(self, g: np.ndarray) -> np.ndarray:
        """Fold the query descriptor ``g`` (D,) into the stream's moments and
        return it standardised by them (D,), float32, unit L2 norm."""
        g = np.asarray(g, np.float64)
        self._sum = self._sum + g
        self._sq = self._sq + g * g
        self._n += 1
        mean = self._sum / self._n
        sd = np.sqrt(np.maximum(self._sq / self._n - mean**2, 0.0))
        z = (g - mean) / (sd + self.floor_)
        n = float(np.linalg.norm(z))
        return (z / n if n > 0 else z).astype(np.float32)


def _standardise(x: np.ndarray) -> np.ndarray:
    sd = float(x.std())
    return (x - x.mean()) / sd if sd > 1e-12 else np.zeros_like(x)


class HybridRetrieval:
    """Coarse-to-fine retrieval: whole-image cues, then local re-ranking.

    ``similarity`` in the ranking is the grid descriptor similarity (the
    cosine, about [0, 1]; with ``domain_prior_frames``, of the query's
    descriptor moved onto the memory's mean, :class:`DescriptorMeanShift`);
    ``matches`` the match counts (or inliers) of the shortlist.
    The order is by the mixed score, so the similarity need not decrease.
    The vocabulary of the visual words (``vocabulary_``) is learned from the
    views' own features when none is given.
    """

    def __init__(self, config: HybridConfig | None = None):
        self.config = config or HybridConfig()
        self.config.validate()
        self.reset_evidence()

    def reset_evidence(self) -> None:
        """Forget the stream (a new stream, e.g. after a change of camera or
        of conditions the caller knows of): its local evidence (the next
        query starts with none, which does not count against re-ranking it)
        and its mean descriptor."""
        self._strong: deque[bool] = deque(maxlen=max(self.config.evidence_window, 1))
        for stream in (getattr(self, "shift_", None), getattr(self, "standardiser_", None)):
            if stream is not None:
                stream.reset()

    @property
    def evidence_share(self) -> float | None:
        """Share of the last ``evidence_window`` queries whose own local evidence
        was strong (None before the first query, or with a window of 0)."""
        if not self.config.evidence_window or not self._strong:
            return None
        return float(np.mean(self._strong))

    def _evidence(self, fq: Features, idx, counts, inliers, pairs_of) -> bool:
        """Whether to re-rank this query by its local matches (the gate of
        ``HybridConfig.rerank_min_inliers``): its own evidence is strong, or
        the stream's has been (a share of at least ``evidence_min_share`` of the
        window; a stream with no queries yet counts as strong). Records this
        query's own evidence in the window."""
        cfg = self.config
        need = cfg.rerank_min_inliers
        strong = False
        for n in np.argsort(-counts, kind="stable")[: cfg.verify_top]:
            if counts[n] < need:  # inliers are a subset of the matches
                break
            if not inliers[n]:
                inliers[n] = verified_inliers(fq, self.features_[idx[n]], pairs_of[n])
            if inliers[n] >= need:
                strong = True
                break
        share = self.evidence_share
        if cfg.evidence_window:
            self._strong.append(strong)
        return strong or (cfg.evidence_window > 0 and (share is None or share >= cfg.evidence_min_share))

    def fit(self, images) -> "HybridRetrieval":
        _check_images(images)
        cfg = self.config
        D = global_descriptors(images, cfg.descriptor)
        feats = [local_features(im, cfg.features, cfg.min_width) for im in images]
        return self._build(D, feats, None, None)

    def _build(self, descriptors, features, vocabulary, index) -> "HybridRetrieval":
        cfg = self.config
        self.shift_ = DescriptorMeanShift.of(descriptors, cfg.domain_prior_frames) if cfg.domain_prior_frames else None
        self.standardiser_, self.norms_, rows = None, None, descriptors
        if cfg.domain_spread:  # the index holds the standardised rows; the descriptors come back from them
            self.standardiser_ = DescriptorStandardiser.of(descriptors, cfg.domain_prior_frames, cfg.domain_spread_floor)
            rows, self.norms_ = self.standardiser_.memory(descriptors)
        if index is None:
            index = make_index(cfg.index, descriptors.shape[1], len(descriptors))
            index.add(rows)
        self.index_ = index
        self.features_: list[Features] = list(features)
        self.words_ = None
        if cfg.bag_of_words and (vocabulary is not None or sum(len(f) for f in self.features_) >= 2):
            if vocabulary is None:
                norm = next((f.norm for f in self.features_ if len(f)), cv2.NORM_HAMMING)
                vocabulary = Vocabulary.fit([f.descriptors for f in self.features_], norm, cfg.vocabulary)
            self.vocabulary_ = vocabulary
            self.words_ = BagOfWords(vocabulary)
            self.words_.add([f.descriptors for f in self.features_])
        return self

    def add(self, images, descriptors: np.ndarray | None = None, features: list[Features] | None = None) -> None:
        """Append views (their precomputed descriptors/features may be given);
        the vocabulary stays as it is."""
        cfg = self.config
        D = descriptors if descriptors is not None else global_descriptors(images, cfg.descriptor)
        new = features if features is not None else [local_features(im, cfg.features, cfg.min_width) for im in images]
        if self.standardiser_ is not None:
            rows, norms = self.standardiser_.memory(D)
            self.index_.add(rows)
            self.norms_ = np.r_[self.norms_, norms]
        else:
            self.index_.add(D)
        if self.shift_ is not None:
            self.shift_.add_views(D)
        self.features_.extend(new)
        if self.words_ is not None:
            self.words_.add([f.descriptors for f in new])

    def descriptors(self, ids) -> np.ndarray:
        """The whole-image descriptors (len(ids), dim) float32 of the views ``ids`` (indices in the order added)."""
        rows = self.index_.vectors(ids)
        if self.standardiser_ is None:
            return rows
        return self.standardiser_.original(rows, self.norms_[np.asarray(ids, np.int64)])

    @classmethod
    def from_parts(cls, config: HybridConfig, descriptors: np.ndarray, features: list[Features], *,
                   vocabulary: Vocabulary | None = None, index=None) -> "HybridRetrieval":
        """Rebuild from stored descriptors (N, dim) and features (no images
        needed); ``vocabulary`` (learned from the features when None) and a
        built ``index`` over ``descriptors`` may be given (not with
        ``domain_spread``, whose index holds the standardised rows)."""
        if len(descriptors) == 0:
            raise LocalizationError("the memory is empty: no views to localize against")
        if index is not None and config.domain_spread:
            raise InvalidInputError("domain_spread builds its own index of standardised rows; pass no index")
        return cls(config)._build(np.asarray(descriptors), features, vocabulary, index)

    def rank(self, image: np.ndarray, *, query_features: Features | None = None) -> Ranking:
        if not hasattr(self, "index_"):
            raise InvalidInputError("the retrieval index is not built; call fit first")
        cfg = self.config
        raw = global_descriptor(image, cfg.descriptor)
        g = self.shift_(raw) if self.shift_ is not None else raw
        # the first stage's order: by the standardised descriptors where they are kept, the cosine reported
        z = self.standardiser_(raw) if self.standardiser_ is not None else g
        first, idx = self.index_.search(z, cfg.shortlist)
        keep = idx[0] >= 0
        first, idx = first[0][keep], idx[0][keep]
        sims = self.descriptors(idx) @ g if self.standardiser_ is not None else first
        grid_order = (idx.astype(np.int64), sims.astype(float), first.astype(float))
        fq = query_features if query_features is not None else local_features(image, cfg.features, cfg.min_width)
        coarse = first
        if self.words_ is not None:
            w_all = self.words_.similarities(fq.descriptors)
            k = min(cfg.shortlist, len(w_all))
            by_words = np.argpartition(-w_all, k - 1)[:k]
            extra = np.setdiff1d(by_words, idx)
            if len(extra):  # the grid similarity of the views only the words found
                idx = np.r_[idx, extra]
                sims = np.r_[sims, self.descriptors(extra) @ g]
                first = np.r_[first, self.index_.vectors(extra) @ z] if self.standardiser_ is not None else sims
            coarse = _standardise(first) + _standardise(w_all[idx])
            top = np.argsort(-coarse, kind="stable")[: cfg.shortlist]
            idx, sims, coarse = idx[top], sims[top], coarse[top]
        counts = np.zeros(len(idx))
        inliers = np.zeros(len(idx))
        pairs_of = []
        for n, j in enumerate(idx):
            pairs = match(fq, self.features_[j], cfg.features)
            pairs_of.append(pairs)
            if cfg.verify:
                inliers[n] = verified_inliers(fq, self.features_[j], pairs)
            counts[n] = inliers[n] if cfg.verify else len(pairs)
        if cfg.rerank_min_inliers and not self._evidence(fq, idx, counts, inliers, pairs_of):
            # no local evidence, here or lately: the descriptor's own order, its similarity as the score
            views, gs, order_by = grid_order
            return Ranking(views, gs, np.zeros(len(views)), order_by)
        score = (1 - cfg.local_weight) * _standardise(coarse) + cfg.local_weight * _standardise(counts)
        order = np.argsort(-score, kind="stable")
        return Ranking(idx[order].astype(np.int64), sims[order].astype(float), counts[order], score[order])


class SequenceFilter:
    """Consistency over an ordered stream of queries: a discrete Bayes filter
    (hidden Markov model) over the stored views.

    The belief moves along ``adjacency`` (views the robot can reach from a
    view between two queries, e.g. graph neighbours, itself included) and,
    with probability ``jump``, anywhere (a kidnap, or a query set that is not
    a sequence). The likelihood of a view is ``exp(z / temperature)`` where
    ``z`` is its standardised retrieval score; views a ranking does not list
    get the lowest listed score.

    Parameters
    ----------
    adjacency : (N, N) array of 0/1
    """

    def __init__(self, adjacency: np.ndarray, jump: float = 0.1, temperature: float = 1.0):
        A = np.asarray(adjacency, float)
        if A.ndim != 2 or A.shape[0] != A.shape[1] or len(A) == 0:
            raise InvalidInputError(f"adjacency must be a square (N, N) matrix, got {A.shape}")
        if not 0.0 < jump <= 1.0:
            raise InvalidInputError(f"jump must be in (0, 1], got {jump}")
        A = A + np.eye(len(A))
        self.T = (A > 0) / (A > 0).sum(axis=1, keepdims=True)
        self.jump = jump
        self.temperature = temperature
        self.reset()

    def reset(self) -> None:
        """Forget the past (after a kidnap, or for a new sequence)."""
        n = len(self.T)
        self.belief = np.full(n, 1.0 / n)

    def update(self, ranking: Ranking, score: np.ndarray | None = None) -> np.ndarray:
        """Fold one query's ranking in; returns the posterior over views (N,).

        ``score`` (same order as ``ranking.views``) defaults to the ranking's
        own score, else its similarities.
        """
        n = len(self.T)
        s = np.asarray(score if score is not None else
                       (ranking.score if ranking.score is not None else ranking.similarity), float)
        z = _standardise(s)
        full = np.full(n, z.min() if len(z) else 0.0)
        full[ranking.views] = z
        lik = np.exp((full - full.max()) / self.temperature)
        prior = (1 - self.jump) * (self.belief @ self.T) + self.jump / n
        post = prior * lik
        self.belief = post / post.sum()
        return self.belief


class OdometryPlaceFilter:
    """A robot's stream of queries with its odometry: a discrete Bayes filter
    (hidden Markov model, the forward algorithm) over the stored views whose
    motion model is the odometry.

    The state is the stored view nearest the robot's camera, by the distance
    ``d = ||p - q|| + heading_weight * |wrap(psi_p - psi_q)|`` between planar
    camera poses (m; the rule by which localization is scored). Between two
    queries the camera moved by ``motion`` (x, y, psi) in its own ground frame
    at the first query (odometry composed with the head's pan). From view
    ``i`` at pose ``p_i`` the camera is predicted at ``q_i = p_i (+) motion``
    and the belief flows to view ``j`` with weight
    ``exp(-d(p_j, q_i)^2 / (2 s^2))``, ``s = sigma_m + sigma_per_m * |motion|``
    (the views' own spacing and pose error, and odometry's drift), over the
    views within ``3 s`` of ``q_i`` (a k-d tree, so a step costs about the
    number of views times their neighbours); with probability ``jump`` (and
    wherever no view lies within reach) it goes anywhere. The likelihood of a
    view is ``exp(z / temperature)``, ``z`` its standardised retrieval score,
    as in :class:`SequenceFilter` (Thrun, Burgard and Fox, *Probabilistic
    Robotics*, 2005, Sect. 4.1: the discrete Bayes filter).

    Parameters
    ----------
    view_poses : (N, 3) array
        The stored views' planar camera poses in the memory frame (m, rad).
    """

    def __init__(self, view_poses: np.ndarray, *, sigma_m: float = 0.5, sigma_per_m: float = 0.1,
                 heading_weight_m_per_rad: float = 0.5, jump: float = 0.05, temperature: float = 1.0):
        from scipy.spatial import cKDTree  # noqa: PLC0415

        P = np.asarray(view_poses, float)
        if P.ndim != 2 or P.shape[1] != 3 or len(P) == 0 or not np.isfinite(P).all():
            raise InvalidInputError(f"view_poses must be a finite (N, 3) array of planar poses, got {P.shape}")
        if not sigma_m > 0 or sigma_per_m < 0 or heading_weight_m_per_rad < 0:
            raise InvalidInputError("sigma_m must be > 0, sigma_per_m and heading_weight_m_per_rad >= 0")
        if not 0.0 < jump <= 1.0:
            raise InvalidInputError(f"jump must be in (0, 1], got {jump}")
        self.P = P
        self.tree = cKDTree(P[:, :2])
        self.sigma_m, self.sigma_per_m = float(sigma_m), float(sigma_per_m)
        self.w = float(heading_weight_m_per_rad)
        self.jump, self.temperature = float(jump), float(temperature)
        self.reset()

    def reset(self) -> None:
        """Forget the past (after a kidnap, or for a new stream)."""
        n = len(self.P)
        self.belief = np.full(n, 1.0 / n)

    def distances(self, camera_pose) -> np.ndarray:
        """(N,) distance ``d`` (m, the class docs' rule) of every stored view's
        camera to ``camera_pose`` (x, y, psi) in the memory frame."""
        q = np.asarray(camera_pose, float).reshape(3)
        P = self.P
        dpsi = np.abs((P[:, 2] - q[2] + math.pi) % (2 * math.pi) - math.pi)
        return np.hypot(P[:, 0] - q[0], P[:, 1] - q[1]) + self.w * dpsi

    def predict(self, motion) -> np.ndarray:
        """The belief (N,) moved by the camera's ``motion`` (x, y, psi) in its
        ground frame at the previous query (m, rad)."""
        n = len(self.P)
        u = np.asarray(motion, float)
        if u.shape != (3,) or not np.isfinite(u).all():
            raise InvalidInputError(f"motion must be a finite planar pose (x, y, psi), got {u}")
        P = self.P
        c, s = np.cos(P[:, 2]), np.sin(P[:, 2])
        Q = np.column_stack([P[:, 0] + c * u[0] - s * u[1], P[:, 1] + s * u[0] + c * u[1], P[:, 2] + u[2]])
        sig = self.sigma_m + self.sigma_per_m * math.hypot(u[0], u[1])
        near = self.tree.query_ball_point(Q[:, :2], 3.0 * sig)
        i = np.repeat(np.arange(n), [len(x) for x in near])
        j = np.fromiter((k for x in near for k in x), dtype=np.int64, count=len(i))
        dpsi = np.abs((P[j, 2] - Q[i, 2] + math.pi) % (2 * math.pi) - math.pi)
        d = np.hypot(P[j, 0] - Q[i, 0], P[j, 1] - Q[i, 1]) + self.w * dpsi
        wt = np.exp(-0.5 * (d / sig) ** 2)
        total = np.bincount(i, weights=wt, minlength=n)
        ok = total[i] > 0
        moved = np.bincount(j[ok], weights=self.belief[i[ok]] * wt[ok] / total[i[ok]], minlength=n)
        lost = float(self.belief[total == 0].sum())  # no view within reach: anywhere
        return (1 - self.jump) * moved + (self.jump * (1 - lost) + lost) / n

    def update(self, ranking: Ranking, motion=None, score: np.ndarray | None = None) -> np.ndarray:
        """Fold one query in: move the belief by ``motion`` (None: the first
        query, or no odometry: the belief stays), weigh it by the ranking's
        likelihood; returns the posterior over views (N,). ``score`` as in
        :meth:`SequenceFilter.update`."""
        n = len(self.P)
        prior = self.belief if motion is None else self.predict(motion)
        s = np.asarray(score if score is not None else
                       (ranking.score if ranking.score is not None else ranking.similarity), float)
        z = _standardise(s)
        full = np.full(n, z.min() if len(z) else 0.0)
        full[ranking.views] = z
        post = prior * np.exp((full - full.max()) / self.temperature)
        self.belief = post / post.sum()
        return self.belief
