"""Appearance models by name, and their state as plain arrays for the store.

``kpca`` is visnav's :class:`~visnav.appearance.kpca.KernelPCA` (the
thesis's model), ``ikpca`` its incremental form
(:class:`~visnav.appearance.ikpca.IncrementalKernelPCA`, Sect. 5.4.1), ``pca``
scikit-learn's linear PCA (the thesis's baseline). The state is what ``transform`` needs -- and, for KPCA, what the
incremental update of Ch. 5 needs (training vectors, kernel row means,
eigenpairs) -- as JSON parameters plus NumPy arrays, never a pickle.
"""

from __future__ import annotations

import numpy as np
from sklearn.decomposition import PCA

from visnav.appearance.ikpca import IncrementalKernelPCA
from visnav.appearance.kpca import KernelPCA
from visnav.errors import InvalidInputError, StoreError

__all__ = ["MODEL_NAMES", "make_model", "model_state", "model_from_state"]

MODEL_NAMES = ("kpca", "ikpca", "pca")
#: the arrays of an incremental model's state, by attribute
_IKPCA_ARRAYS = {"basis": "basis_", "coef": "coef_", "mean_coef": "mean_coef_", "K_coef": "_KA", "K_mean": "_Kc",
                 "explained_variance": "explained_variance_"}


def make_model(name: str, n_components: int = 10, sigma: float | None = None):
    """A fresh, unfitted model."""
    if name == "kpca":
        return KernelPCA(n_components, sigma=sigma)
    if name == "ikpca":
        return IncrementalKernelPCA(n_components, sigma=sigma)
    if name == "pca":
        return PCA(n_components, random_state=0)
    raise InvalidInputError(f"unknown appearance model {name!r}; choose one of {', '.join(MODEL_NAMES)}")


def model_state(model) -> tuple[dict, dict[str, np.ndarray]]:
    """``(params, arrays)`` of a fitted model."""
    if isinstance(model, KernelPCA):
        model._check_fitted()
        return ({"kind": "kpca", "n_components": model.n_components, "sigma": model.sigma_,
                 "K_fit_all": model.K_fit_all_},
                {"X_fit": model.X_fit_, "K_fit_rows": model.K_fit_rows_, "eigenvalues": model.eigenvalues_,
                 "eigenvectors": model.eigenvectors_})
    if isinstance(model, IncrementalKernelPCA):
        model._check_fitted()
        return ({"kind": "ikpca", "n_components": model.n_components, "sigma": model.sigma_, "theta": model.theta,
                 "dependence_tol": model.dependence_tol, "total_variance": model.total_variance_,
                 "n_samples_seen": model.n_samples_seen_, "mean_norm2": model._cKc},
                {key: getattr(model, attr) for key, attr in _IKPCA_ARRAYS.items()})
    if isinstance(model, PCA):
        if not hasattr(model, "components_"):
            raise InvalidInputError("this PCA is not fitted yet; call fit first")
        return ({"kind": "pca", "n_components": int(model.n_components_)},
                {"components": model.components_, "mean": model.mean_, "explained_variance": model.explained_variance_})
    raise InvalidInputError(f"cannot store a model of type {type(model).__name__}")


def model_from_state(params: dict, arrays: dict[str, np.ndarray]):
    """Inverse of :func:`model_state`; raises StoreError for a malformed state."""
    try:
        if params["kind"] == "kpca":
            m = KernelPCA(int(params["n_components"]), sigma=float(params["sigma"]))
            m.sigma_ = float(params["sigma"])
            m.K_fit_all_ = float(params["K_fit_all"])
            m.X_fit_ = arrays["X_fit"]
            m.K_fit_rows_ = arrays["K_fit_rows"]
            m.eigenvalues_ = arrays["eigenvalues"]
            m.eigenvectors_ = arrays["eigenvectors"]
            m.alphas_ = m.eigenvectors_ / np.sqrt(m.eigenvalues_)[None, :]
            return m
        if params["kind"] == "ikpca":
            n = params["n_components"]
            m = IncrementalKernelPCA(None if n is None else int(n), sigma=float(params["sigma"]),
                                     theta=float(params["theta"]), dependence_tol=float(params["dependence_tol"]))
            m.sigma_ = float(params["sigma"])
            m.total_variance_ = float(params["total_variance"])
            m.n_samples_seen_ = int(params["n_samples_seen"])
            m._cKc = float(params["mean_norm2"])
            for key, attr in _IKPCA_ARRAYS.items():
                setattr(m, attr, np.asarray(arrays[key], np.float64))
            m_, d_ = m.coef_.shape
            shapes = {"basis_": (m_,), "mean_coef_": (m_,), "_KA": (m_, d_), "_Kc": (m_,), "explained_variance_": (d_,)}
            if any(getattr(m, a).shape[: len(s)] != s for a, s in shapes.items()) or m.n_samples_seen_ < 2:
                raise ValueError("the arrays' shapes do not agree")
            return m
        if params["kind"] == "pca":
            m = PCA(int(params["n_components"]), random_state=0)
            m.components_ = arrays["components"]
            m.mean_ = arrays["mean"]
            m.explained_variance_ = arrays["explained_variance"]
            m.n_components_ = int(params["n_components"])
            m.n_features_in_ = int(m.components_.shape[1])
            m.whiten = False
            return m
    except (KeyError, TypeError, ValueError) as exc:
        raise StoreError(f"stored appearance model is incomplete: {exc}") from exc
    raise StoreError(f"stored appearance model has unknown kind {params.get('kind')!r}")
