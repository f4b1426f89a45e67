"""Incremental kernel PCA against the batch KernelPCA (itself checked against scikit-learn)."""

import numpy as np
import pytest

from visnav.appearance.ikpca import IncrementalKernelPCA
from visnav.appearance.kpca import KernelPCA, gaussian_kernel
from visnav.errors import InvalidInputError

SIGMA = 2.0


def _data(n=80, dim=6, seed=0):
    return np.random.default_rng(seed).normal(size=(n, dim))


def _learn(X, start=20, chunk=6, **kw):
    model = IncrementalKernelPCA(sigma=SIGMA, **kw).fit(X[:start])
    for k in range(start, len(X), chunk):
        model.partial_fit(X[k:k + chunk])
    return model


def _principal_angles(batch: KernelPCA, X, inc: IncrementalKernelPCA, k: int) -> np.ndarray:
    """Angles (rad) between the first k axes of both, in feature space:
    the sines are the singular values of the part of one basis off the other."""
    cross = batch.alphas_[:, :k].T @ gaussian_kernel(X, inc.basis_, SIGMA) @ inc.coef_[:, :k]  # V_b^T V_i
    sin2 = np.linalg.eigvalsh(np.eye(k) - cross.T @ cross)
    return np.arcsin(np.sqrt(np.clip(sin2, 0.0, 1.0)))


def _centred_trace(X) -> float:
    K = gaussian_kernel(X, X, SIGMA)
    return float(np.trace(K) - K.mean(axis=0).sum() * 2 + K.mean() * len(X))


def test_with_no_truncation_the_update_is_the_batch_kernel_pca():
    X = _data()
    inc = _learn(X, n_components=None, theta=1.0)
    k = 40  # the axes with clear variance (the rest of the 79 fall to 1e-10 of the first)
    batch = KernelPCA(n_components=k, sigma=SIGMA).fit(X)
    assert inc.n_samples_seen_ == 80
    assert inc.eigenvalues_[:k] == pytest.approx(batch.eigenvalues_, rel=1e-6)
    assert _principal_angles(batch, X, inc, k).max() < 1e-6
    P_inc, P_batch = inc.transform(X[:, :])[:, :k], batch.transform(X)
    signs = np.sign(np.sum(P_inc * P_batch, axis=0))
    assert np.abs(P_inc * signs - P_batch).max() < 1e-6 * np.abs(P_batch).max()
    assert inc.total_variance_ == pytest.approx(_centred_trace(X) / 80, rel=1e-9)


def test_a_chunk_update_equals_the_same_samples_one_by_one():
    X = _data(50)
    whole = _learn(X, start=20, chunk=10, n_components=None)
    single = _learn(X, start=20, chunk=1, n_components=None)
    assert whole.eigenvalues_[:20] == pytest.approx(single.eigenvalues_[:20], rel=1e-8)
    assert whole.total_variance_ == pytest.approx(single.total_variance_, rel=1e-12)


def test_truncation_keeps_every_eigenvalue_below_the_batch_one_within_the_unexplained_variance():
    """With 5 axes kept, the model's covariance stays below the true one:
    every eigenvalue is at most the batch one, short of it by at most the
    unexplained variance that the model tracks; the trace is exact."""
    X = _data(120, dim=8, seed=1)
    inc = _learn(X, n_components=5)
    batch = KernelPCA(n_components=5, sigma=SIGMA).fit(X)
    lam_inc, lam_batch = inc.explained_variance_, batch.eigenvalues_ / 120
    assert inc.coef_.shape[1] == 5
    assert np.all(lam_inc <= lam_batch * (1 + 1e-9))
    assert np.all(lam_batch - lam_inc <= inc.unexplained_variance_)
    assert inc.total_variance_ == pytest.approx(_centred_trace(X) / 120, rel=1e-9)
    assert (lam_batch - lam_inc)[0] / lam_batch[0] < 0.05  # the leading axis: 2.6 % short on this data


def test_the_accumulation_ratio_adds_axes_only_when_it_falls_to_theta():
    X = _data(100, seed=2)
    inc = IncrementalKernelPCA(n_components=None, sigma=SIGMA, theta=0.6).fit(X[:20])
    d0 = inc.coef_.shape[1]
    ratio = inc.explained_variance_.sum() / inc.total_variance_
    assert ratio >= 0.6 and inc.explained_variance_[:-1].sum() / inc.total_variance_ < 0.6
    dims = []
    for k in range(20, 100, 5):
        inc.partial_fit(X[k:k + 5])
        dims.append(inc.coef_.shape[1])
        assert inc.explained_variance_.sum() / inc.total_variance_ >= 0.6 - 1e-12
    assert dims == sorted(dims) and dims[-1] > d0  # axes are augmented, never dropped


def test_a_sample_already_in_the_span_is_not_stored():
    X = _data(30, seed=3)
    inc = IncrementalKernelPCA(n_components=None, sigma=SIGMA).fit(X)
    inc.partial_fit(X[[4, 7]])  # the same points again: their residue off the eigenspace is zero
    assert len(inc.basis_) == 30 and inc.n_samples_seen_ == 32
    batch = KernelPCA(n_components=20, sigma=SIGMA).fit(np.vstack([X, X[[4, 7]]]))
    assert inc.eigenvalues_[:20] == pytest.approx(batch.eigenvalues_, rel=1e-6)


def test_bad_input_is_refused_and_changes_nothing():
    X = _data(30)
    inc = IncrementalKernelPCA(n_components=5, sigma=SIGMA).fit(X)
    before = (inc.coef_.copy(), inc.basis_.copy(), inc.n_samples_seen_)
    for bad in (np.ones((3, 4)), np.full((2, 6), np.nan), np.array([["a"] * 6]), np.zeros((0, 6)), np.ones(6)):
        with pytest.raises(InvalidInputError):
            inc.partial_fit(bad)
    assert np.array_equal(inc.coef_, before[0]) and np.array_equal(inc.basis_, before[1])
    assert inc.n_samples_seen_ == before[2]
    with pytest.raises(InvalidInputError, match="not fitted"):
        IncrementalKernelPCA().transform(X)
    with pytest.raises(InvalidInputError, match="theta"):
        IncrementalKernelPCA(theta=1.5).fit(X)
    with pytest.raises(InvalidInputError, match="at least 2"):
        IncrementalKernelPCA().fit(X[:1])


def test_the_state_goes_to_arrays_and_back_and_learning_goes_on_the_same():
    from visnav.appearance.models import make_model, model_from_state, model_state
    from visnav.errors import StoreError

    X = _data(60, seed=4)
    a = make_model("ikpca", 6, sigma=SIGMA).fit(X[:30])
    params, arrays = model_state(a)
    b = model_from_state(params, {k: v.copy() for k, v in arrays.items()})
    a.partial_fit(X[30:45])
    b.partial_fit(X[30:45])
    assert np.allclose(a.transform(X), b.transform(X), atol=1e-12) and b.n_samples_seen_ == 45
    broken = dict(arrays, coef=arrays["coef"][:-1])
    with pytest.raises(StoreError, match="incomplete"):
        model_from_state(params, broken)
