"""Visual words: a bag-of-words cue for the coarse stage of retrieval.

A view's local features (ORB, SIFT, AKAZE; :mod:`visnav.vision.features`)
are quantised to the nearest of ``k`` *words* learned by k-means on the
memory's own descriptors; the view becomes its word histogram, weighted by
term frequency and inverse document frequency and L2 normalised, and two
views are as similar as the cosine of their histograms (Sivic & Zisserman,
"Video Google", ICCV 2003).

The cue does not care where in the image a feature lies, which the dense
grid descriptor (:mod:`~visnav.appearance.global_descriptor`) does: a view
of a chair or a cabinet from close up, 0.3 m to one side, shifts the
whole layout by a third of the image but keeps most of its words.

Binary descriptors (ORB, AKAZE: ``cv2.NORM_HAMMING``) get binary words, the
bitwise majority of each k-means cluster of the unpacked bits ("k-majority",
as DBoW2: Galvez-Lopez & Tardos, IEEE T-RO 2012), and are assigned by
Hamming distance; float descriptors (SIFT) get the k-means centres and the
L2 distance. k-means is scikit-learn's ``MiniBatchKMeans``; assignment is
OpenCV's ``cv2.batchDistance``.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy import sparse

from visnav.errors import InvalidInputError, StoreError

__all__ = ["VocabularyConfig", "Vocabulary", "BagOfWords"]


@dataclass(frozen=True)
class VocabularyConfig:
    """``words``: vocabulary size (1024: on an explored memory of 178
    views, lab-cluttered seed 2, the words alone put the nearest view among
    their first 50 for 0.80-0.88 of the queries with 256 words, for
    0.90-0.97 with 1024); smaller memories get fewer words, at
    least ``descriptors_per_word`` descriptors for each. ``sample``: at most
    this many descriptors train the k-means (seeded by ``seed``)."""

    words: int = 1024
    descriptors_per_word: int = 10
    sample: int = 20000
    seed: int = 0
    #: passes of mini-batch k-means over the sample
    passes: int = 20

    def validate(self) -> None:
        if self.words < 2:
            raise InvalidInputError(f"a vocabulary needs at least 2 words, got {self.words}")
        if self.descriptors_per_word < 1 or self.sample < 2 or self.passes < 1:
            raise InvalidInputError("descriptors_per_word and passes must be >= 1, sample >= 2")


def _unpack(d: np.ndarray) -> np.ndarray:
    return np.unpackbits(np.asarray(d, np.uint8), axis=1).astype(np.float32)


class Vocabulary:
    """``k`` words of one descriptor type.

    Parameters
    ----------
    words : (k, D) array
        uint8 packed bits (binary descriptors, ``norm=cv2.NORM_HAMMING``) or
        float32 centres (``norm=cv2.NORM_L2``).
    norm : int
        The OpenCV norm the descriptors are compared with.
    """

    def __init__(self, words: np.ndarray, norm: int):
        w = np.ascontiguousarray(words)
        if w.ndim != 2 or len(w) < 1:
            raise InvalidInputError(f"words must be a (k, D) array, got shape {w.shape}")
        if norm == cv2.NORM_HAMMING and w.dtype != np.uint8:
            raise InvalidInputError(f"binary words must be uint8, got {w.dtype}")
        self.words = w if norm == cv2.NORM_HAMMING else w.astype(np.float32)
        self.norm = int(norm)

    def __len__(self) -> int:
        return len(self.words)

    @classmethod
    def fit(cls, descriptor_sets, norm: int, config: VocabularyConfig | None = None) -> "Vocabulary":
        """Learn the words from the descriptors of several views.

        ``descriptor_sets``: list of (n_i, D) arrays (uint8 for binary
        descriptors); raises InvalidInputError when there are fewer than two.
        """
        from sklearn.cluster import MiniBatchKMeans, kmeans_plusplus  # noqa: PLC0415

        cfg = config or VocabularyConfig()
        cfg.validate()
        sets = [np.asarray(d) for d in descriptor_sets if len(d)]
        if not sets:
            raise InvalidInputError("no descriptors to learn visual words from")
        X = np.vstack(sets)
        if len(X) < 2:
            raise InvalidInputError(f"need at least 2 descriptors to learn visual words, got {len(X)}")
        rng = np.random.default_rng(cfg.seed)
        if len(X) > cfg.sample:
            X = X[rng.choice(len(X), cfg.sample, replace=False)]
        binary = norm == cv2.NORM_HAMMING
        Xf = _unpack(X) if binary else X.astype(np.float32)
        k = int(max(2, min(cfg.words, len(Xf) // cfg.descriptors_per_word)))
        # k-means++ seeding (one trial per centre) on a subsample of 2 k (at least 1000): the full seeding of 1024 centres
        # took 20 s here, this 2 s; the passes then refine all centres on the whole sample
        seed_rows = Xf[rng.choice(len(Xf), min(len(Xf), max(2 * k, 1000)), replace=False)]
        init, _ = kmeans_plusplus(seed_rows, k, random_state=cfg.seed, n_local_trials=1)
        km = MiniBatchKMeans(k, init=init, n_init=1, max_iter=cfg.passes, batch_size=2048,
                             random_state=cfg.seed).fit(Xf)
        C = km.cluster_centers_
        return cls(np.packbits(C > 0.5, axis=1) if binary else C.astype(np.float32), norm)

    def assign(self, descriptors: np.ndarray) -> np.ndarray:
        """Word index of each descriptor, shape (n,) int64 (empty for no descriptors)."""
        d = np.asarray(descriptors)
        if len(d) == 0:
            return np.zeros(0, np.int64)
        dtype = cv2.CV_32S if self.norm == cv2.NORM_HAMMING else cv2.CV_32F
        if self.norm != cv2.NORM_HAMMING:
            d = d.astype(np.float32)
        if d.shape[1] != self.words.shape[1]:
            raise InvalidInputError(f"descriptors have {d.shape[1]} columns, the words {self.words.shape[1]}")
        _, idx = cv2.batchDistance(d, self.words, dtype, normType=self.norm, K=1)
        return idx[:, 0].astype(np.int64)

    def counts(self, descriptors: np.ndarray) -> np.ndarray:
        """Word histogram of one view, shape (k,) float64."""
        return np.bincount(self.assign(descriptors), minlength=len(self)).astype(np.float64)

    def state(self) -> tuple[dict, dict[str, np.ndarray]]:
        """``(params, arrays)`` for the store (no pickle)."""
        return {"kind": "vocabulary", "norm": self.norm}, {"words": self.words}

    @classmethod
    def from_state(cls, params: dict, arrays: dict[str, np.ndarray]) -> "Vocabulary":
        try:
            if params["kind"] != "vocabulary":
                raise StoreError(f"stored model is a {params['kind']!r}, not a vocabulary")
            return cls(arrays["words"], int(params["norm"]))
        except (KeyError, TypeError, ValueError, InvalidInputError) as exc:
            raise StoreError(f"stored vocabulary is incomplete: {exc}") from exc


class BagOfWords:
    """tf-idf word histograms of a growing set of views, and cosine search.

    The idf ``log(N / n_w)`` (``n_w``: views with word ``w``) follows the
    views present, so it is recomputed lazily after :meth:`add`. Histograms
    are kept sparse (a view has at most as many words as features).
    """

    def __init__(self, vocabulary: Vocabulary):
        self.vocabulary = vocabulary
        self._counts: list[sparse.csr_matrix] = []
        self._matrix = None
        self._idf = None

    def __len__(self) -> int:
        return len(self._counts)

    def add(self, descriptor_sets) -> None:
        """Append views, each given by its descriptors (n_i, D)."""
        for d in descriptor_sets:
            self._counts.append(sparse.csr_matrix(self.vocabulary.counts(d)[None, :]))
        self._matrix = None

    def _build(self) -> None:
        C = sparse.vstack(self._counts).tocsr()
        df = np.asarray((C > 0).sum(axis=0)).ravel()
        self._idf = np.where(df > 0, np.log(C.shape[0] / np.maximum(df, 1)), 0.0)
        W = C.multiply(self._idf[None, :]).tocsr()
        norms = np.sqrt(np.asarray(W.multiply(W).sum(axis=1)).ravel())
        self._matrix = sparse.diags(1.0 / np.maximum(norms, 1e-12)) @ W

    def similarities(self, descriptors: np.ndarray) -> np.ndarray:
        """Cosine similarity in [0, 1] of one query's histogram to every view, shape (N,)."""
        if not self._counts:
            raise InvalidInputError("the bag of words holds no views")
        if self._matrix is None:
            self._build()
        h = self.vocabulary.counts(descriptors) * self._idf
        n = float(np.linalg.norm(h))
        if n == 0.0:
            return np.zeros(len(self))
        return np.asarray(self._matrix @ (h / n)).ravel()
