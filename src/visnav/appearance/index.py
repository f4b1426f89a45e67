"""Nearest-neighbour search over unit descriptors by inner product.

:class:`ExactIndex` multiplies the query with every stored row (NumPy/BLAS);
:class:`HNSWIndex` wraps FAISS's hierarchical navigable small-world graph
(Malkov & Yashunin 2018, ``faiss.IndexHNSWFlat``) for large memories, where
a query visits a few thousand rows instead of all of them. Both return the
``k`` most similar rows, best first, and grow by ``add``.
"""

from __future__ import annotations

import numpy as np

from visnav.errors import InvalidInputError

__all__ = ["ExactIndex", "HNSWIndex", "make_index", "INDEX_KINDS"]

INDEX_KINDS = ("exact", "hnsw", "auto")
#: ``make_index("auto")`` switches to HNSW at this many stored rows.
HNSW_ABOVE = 2000


def _as_rows(x: np.ndarray, dim: int | None) -> np.ndarray:
    a = np.ascontiguousarray(np.asarray(x, dtype=np.float32))
    if a.ndim == 1:
        a = a[None, :]
    if a.ndim != 2 or (dim is not None and a.shape[1] != dim):
        raise InvalidInputError(f"descriptors must have shape (N, {dim}), got {a.shape}")
    return a


class ExactIndex:
    """Brute-force inner-product search."""

    kind = "exact"

    def __init__(self, dim: int):
        self.dim = dim
        self._rows = np.zeros((0, dim), np.float32)

    def __len__(self) -> int:
        return len(self._rows)

    def add(self, x: np.ndarray) -> None:
        self._rows = np.vstack([self._rows, _as_rows(x, self.dim)])

    def search(self, q: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
        """``(similarities, indices)``, each (len(q), min(k, N)), best first."""
        if len(self._rows) == 0:
            raise InvalidInputError("the index is empty")
        Q = _as_rows(q, self.dim)
        k = min(k, len(self._rows))
        S = Q @ self._rows.T
        idx = np.argpartition(-S, k - 1, axis=1)[:, :k]
        sims = np.take_along_axis(S, idx, axis=1)
        order = np.argsort(-sims, axis=1, kind="stable")
        return np.take_along_axis(sims, order, axis=1), np.take_along_axis(idx, order, axis=1)

    def similarities(self, q: np.ndarray) -> np.ndarray:
        """Similarity of one query to every row, shape (N,)."""
        return (_as_rows(q, self.dim) @ self._rows.T)[0]

    def vectors(self, ids) -> np.ndarray:
        """The stored rows ``ids``, shape (len(ids), dim)."""
        return self._rows[np.asarray(ids, np.int64)]


class HNSWIndex:
    """FAISS HNSW over inner product. ``m`` links per node; ``ef_search``
    candidates kept while searching (recall against speed)."""

    kind = "hnsw"

    def __init__(self, dim: int, m: int = 32, ef_construction: int = 80, ef_search: int = 96):
        import faiss  # noqa: PLC0415 - heavy import, only for large memories

        self.dim = dim
        self._index = faiss.IndexHNSWFlat(dim, m, faiss.METRIC_INNER_PRODUCT)
        self._index.hnsw.efConstruction = ef_construction
        self._index.hnsw.efSearch = ef_search

    def __len__(self) -> int:
        return int(self._index.ntotal)

    def add(self, x: np.ndarray) -> None:
        self._index.add(_as_rows(x, self.dim))

    def search(self, q: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
        if len(self) == 0:
            raise InvalidInputError("the index is empty")
        k = min(k, len(self))
        sims, idx = self._index.search(_as_rows(q, self.dim), k)
        return sims, idx.astype(np.int64)

    def vectors(self, ids) -> np.ndarray:
        """The stored rows ``ids`` (HNSW keeps them flat), shape (len(ids), dim)."""
        ids = np.asarray(ids, np.int64)
        if len(ids) == 0:
            return np.zeros((0, self.dim), np.float32)
        return np.stack([self._index.reconstruct(int(i)) for i in ids])


def make_index(kind: str, dim: int, n_expected: int = 0):
    """``"exact"``, ``"hnsw"`` or ``"auto"`` (HNSW above :data:`HNSW_ABOVE` rows)."""
    if kind not in INDEX_KINDS:
        raise InvalidInputError(f"unknown index {kind!r}; choose one of {', '.join(INDEX_KINDS)}")
    if kind == "hnsw" or (kind == "auto" and n_expected > HNSW_ABOVE):
        return HNSWIndex(dim)
    return ExactIndex(dim)
