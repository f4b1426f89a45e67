"""Kernel principal component analysis (Sect. 2.3.1, Schoelkopf, Smola &
Mueller 1998), written here so that Ch. 5's incremental update can work on
its state.

With the Gaussian kernel ``k(x, y) = exp(-||x - y||^2 / (2 sigma^2))`` (the
standard form of the thesis's kernel, READING-NOTES) and the Gram matrix
``K`` of the N training vectors, the kernel is centred in feature space
(eq. 2.3's zero-mean assumption):

.. math:: \\tilde K = K - 1_N K - K 1_N + 1_N K 1_N

The eigenvectors ``alpha_k`` of ``\\tilde K`` with eigenvalues ``lambda_k``
(eqs. 2.4-2.6) are scaled to ``||alpha_k|| = 1 / sqrt(lambda_k)`` so that the
feature-space components have unit norm, and a vector projects as
(eq. 2.7 with the training-mean centring)

.. math:: y_k(x) = \\sum_i \\alpha_{k,i} \\tilde k(x_i, x).

The estimator follows scikit-learn's contract (``fit`` returns self, learned
state ends in ``_``) and agrees with ``sklearn.decomposition.KernelPCA``
(``kernel="rbf"``, ``gamma = 1 / (2 sigma^2)``) up to the sign of each
component.
"""

from __future__ import annotations

import numpy as np

from visnav.errors import InvalidInputError

__all__ = ["KernelPCA", "gaussian_kernel", "median_sigma"]


def gaussian_kernel(A: np.ndarray, B: np.ndarray, sigma: float) -> np.ndarray:
    """``exp(-||a - b||^2 / (2 sigma^2))`` for all rows, shape (len(A), len(B))."""
    d2 = (A * A).sum(1)[:, None] + (B * B).sum(1)[None, :] - 2.0 * A @ B.T
    return np.exp(-np.maximum(d2, 0.0) / (2.0 * sigma * sigma))


def median_sigma(X: np.ndarray) -> float:
    """The kernel width of the median rule: the median distance between
    two rows of ``X`` (N, D) (1.0 when they all coincide)."""
    d2 = (X * X).sum(1)[:, None] + (X * X).sum(1)[None, :] - 2 * X @ X.T
    iu = np.triu_indices(len(X), 1)
    return float(np.sqrt(np.median(np.maximum(d2[iu], 0.0)))) or 1.0


class KernelPCA:
    """Gaussian-kernel PCA.

    Parameters
    ----------
    n_components : int
        Number of eigenvalues kept (the thesis found 9-11 best).
    sigma : float or None
        Kernel width; None uses the median pairwise distance of the training set.
    """

    def __init__(self, n_components: int = 10, sigma: float | None = None):
        self.n_components = n_components
        self.sigma = sigma

    def _check_X(self, X) -> np.ndarray:
        A = np.asarray(X, dtype=np.float64)
        if A.ndim != 2 or not np.isfinite(A).all():
            raise InvalidInputError(f"expected a finite (n_samples, n_features) array, got shape {A.shape}")
        return A

    def fit(self, X) -> "KernelPCA":
        """Learn the components from ``X`` (N, D); returns self."""
        X = self._check_X(X)
        N = len(X)
        if N < 2:
            raise InvalidInputError("kernel PCA needs at least 2 samples")
        if not (1 <= self.n_components <= N):
            raise InvalidInputError(f"n_components must be in [1, {N}], got {self.n_components}")
        self.sigma_ = median_sigma(X) if self.sigma is None else float(self.sigma)
        K = gaussian_kernel(X, X, self.sigma_)
        self.K_fit_rows_ = K.mean(axis=0)
        self.K_fit_all_ = float(self.K_fit_rows_.mean())
        Kc = K - self.K_fit_rows_[None, :] - self.K_fit_rows_[:, None] + self.K_fit_all_
        lam, V = np.linalg.eigh(Kc)
        order = np.argsort(lam)[::-1][: self.n_components]
        lam, V = lam[order], V[:, order]
        keep = lam > 1e-12 * max(lam[0], 1e-300)
        if not keep.all():
            raise InvalidInputError(f"only {int(keep.sum())} components have non-zero variance; lower n_components")
        self.eigenvalues_ = lam
        self.eigenvectors_ = V
        self.alphas_ = V / np.sqrt(lam)[None, :]
        self.X_fit_ = X
        return self

    def _check_fitted(self) -> None:
        if not hasattr(self, "alphas_"):
            raise InvalidInputError("this KernelPCA is not fitted yet; call fit first")

    def transform(self, X) -> np.ndarray:
        """Project ``X`` (M, D) onto the components, shape (M, n_components)."""
        self._check_fitted()
        X = self._check_X(X)
        if X.shape[1] != self.X_fit_.shape[1]:
            raise InvalidInputError(f"expected {self.X_fit_.shape[1]} features, got {X.shape[1]}")
        Kx = gaussian_kernel(X, self.X_fit_, self.sigma_)
        Kxc = Kx - Kx.mean(axis=1, keepdims=True) - self.K_fit_rows_[None, :] + self.K_fit_all_
        return Kxc @ self.alphas_

    def fit_transform(self, X) -> np.ndarray:
        return self.fit(X).transform(X)
