"""``visnav bench learning``: the cost of learning one view against a refit.

Landmarks (:func:`visnav.appearance.landmarks.extract_landmarks`, 20 per
view) come from views rendered at random free poses of the sim worlds of
``visnav bench memory``. For each size N (default 500, 1 000, 2 000, 5 000
and 10 000 landmarks):

* ``update_ms``: one view's update (:meth:`IncrementalKernelPCA.partial_fit`
  with its 20 landmarks) of a model that holds N landmarks, median over
  ``updates`` views;
* ``refit_s``: a batch refit on the N + 20 landmarks, by visnav's
  :class:`~visnav.appearance.kpca.KernelPCA` (dense eigendecomposition) and
  by scikit-learn's ``KernelPCA`` with its randomized eigensolver (the
  fastest batch method at hand), median of ``refits`` runs;
* ``ratio``: update over the faster refit;
* bytes: the model's state (stored landmarks, coefficients, the kernel
  products it keeps) and the Gram matrix a refit builds.

``growth_exponent`` is the slope of log(update) against log(N): 1 is linear.
The figure ``ikpca_vs_kpca.png`` (Fig. 5.5) sets the first three components
of an incremental model (started on 25 views and updated view by view)
beside the batch model's, on the same 2 000 landmarks.
"""

from __future__ import annotations

import math
import time

import numpy as np

from visnav.appearance.ikpca import IncrementalKernelPCA
from visnav.appearance.kpca import KernelPCA, median_sigma
from visnav.appearance.landmarks import extract_landmarks
from visnav.errors import InvalidInputError
from visnav.experiments.bench_memory import WORLDS, _sample_poses
from visnav.experiments.common import Progress, versions, write_json
from visnav.sim.oracle import Oracle
from visnav.sim.world import SimWorld

__all__ = ["bench_learning", "render_landmarks"]

PER_VIEW = 20


def render_landmarks(n: int, seed: int = 0, say=None) -> np.ndarray:
    """At least ``n`` landmark vectors (rows, 225 = 15 x 15) from views at
    random free poses of the :data:`~visnav.experiments.bench_memory.WORLDS`."""
    rng = np.random.default_rng(seed)
    out, total = [], 0
    per_world = math.ceil(n / PER_VIEW / len(WORLDS) * 1.2) + 1
    for layout, wseed in WORLDS:
        with SimWorld(layout, wseed) as world:
            for pose in _sample_poses(Oracle(world), per_world, rng):
                world.place_robot(pose)
                lm = extract_landmarks(world.render("head")).vectors
                out.append(lm)
                total += len(lm)
        if say:
            say(f"{total} landmarks rendered ({layout} seed {wseed})")
        if total >= n:
            break
    X = np.vstack(out)
    if len(X) < n:
        raise InvalidInputError(f"only {len(X)} landmarks could be rendered, {n} asked")
    return X[rng.permutation(len(X))[:n]]


def _median_time(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return float(np.median(times))


def _size(X: np.ndarray, N: int, n_components: int, updates: int, refits: int, say) -> dict:
    from sklearn.decomposition import KernelPCA as SkKernelPCA  # noqa: PLC0415

    base, extra = X[:N], X[N:N + PER_VIEW * updates]
    sigma = median_sigma(base[:2000])
    model = IncrementalKernelPCA(n_components=n_components, sigma=sigma).fit(base[: min(N, 500)])
    for k in range(min(N, 500), N, PER_VIEW):  # grow the model to N the way a robot would: view by view
        model.partial_fit(base[k:k + PER_VIEW])
    state_bytes = sum(a.nbytes for a in (model.basis_, model.coef_, model.mean_coef_, model._KA, model._Kc))
    upd = []
    for k in range(updates):
        chunk = extra[k * PER_VIEW:(k + 1) * PER_VIEW]
        t = time.perf_counter()
        model.partial_fit(chunk)
        upd.append(time.perf_counter() - t)
    full = np.vstack([base, extra[:PER_VIEW]])
    ours = _median_time(lambda: KernelPCA(n_components, sigma=sigma).fit(full), refits)
    sk = _median_time(lambda: SkKernelPCA(n_components, kernel="rbf", gamma=1 / (2 * sigma**2),
                                          eigen_solver="randomized", random_state=0).fit(full), refits)
    row = {"landmarks": N, "update_ms_median": 1000 * float(np.median(upd)), "refit_s_visnav": ours,
           "refit_s_sklearn_randomized": sk, "ratio": float(np.median(upd)) / min(ours, sk),
           "model_state_bytes": int(state_bytes), "refit_gram_bytes": int(8 * len(full) ** 2)}
    say(f"N {N}: update {row['update_ms_median']:.1f} ms, refit {ours:.2f} s (visnav) / {sk:.2f} s (sklearn "
        f"randomized), ratio {row['ratio']:.4f}")
    return row


def _figure(X: np.ndarray, n_components: int, path) -> dict:
    """Fig. 5.5: the first three components of an incremental model against
    the batch model's on the same landmarks; returns their agreement."""
    from visnav.experiments.figures import plt  # noqa: PLC0415

    sigma = median_sigma(X)
    batch = KernelPCA(n_components, sigma=sigma).fit(X)
    start = min(500, max(len(X) // 4, n_components + 1))
    inc = IncrementalKernelPCA(n_components=n_components, sigma=sigma).fit(X[:start])
    for k in range(start, len(X), PER_VIEW):
        inc.partial_fit(X[k:k + PER_VIEW])
    Pb, Pi = batch.transform(X), inc.transform(X)
    fig, axes = plt.subplots(1, 4, figsize=(15, 3.8))
    corr = []
    for c, ax in enumerate(axes[:3]):
        sign = np.sign(np.sum(Pb[:, c] * Pi[:, c])) or 1.0
        corr.append(float(np.corrcoef(Pb[:, c], sign * Pi[:, c])[0, 1]))
        ax.plot(Pb[:, c], sign * Pi[:, c], ".", ms=2, alpha=0.5)
        lim = np.abs(Pb[:, c]).max()
        ax.plot([-lim, lim], [-lim, lim], "k-", lw=0.6)
        ax.set_title(f"component {c + 1}: correlation {corr[-1]:.4f}")
        ax.set_xlabel("batch KPCA")
        ax.set_ylabel("incremental KPCA")
    k = np.arange(1, n_components + 1)
    axes[3].semilogy(k, batch.eigenvalues_ / len(X), "o-", label="batch KPCA")
    axes[3].semilogy(k, inc.explained_variance_, "x--", label="incremental KPCA")
    axes[3].set_xlabel("component")
    axes[3].set_title("eigenvalues (covariance)")
    axes[3].legend()
    fig.suptitle(f"{len(X)} landmarks: incremental model started on {start} and updated by {PER_VIEW} at a time")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    rel = (batch.eigenvalues_ / len(X) - inc.explained_variance_) / (batch.eigenvalues_ / len(X))
    return {"landmarks": len(X), "started_on": start, "component_correlation": corr, "eigenvalue_shortfall_relative": rel.tolist()}


def bench_learning(json_path, out_dir=None, *, sizes=(500, 1000, 2000, 5000, 10000), n_components: int = 10,
                   updates: int = 10, refits: int = 1, progress: bool = True) -> dict:
    """Run the benchmark (module docs); writes the JSON and, with ``out_dir``, the figure."""
    t0 = time.perf_counter()
    say = Progress("bench learning", progress)
    need = max(sizes) + PER_VIEW * updates
    X = render_landmarks(need, say=say)
    rows = [_size(X, int(N), n_components, updates, refits, say) for N in sorted(sizes)]
    Ns = np.array([r["landmarks"] for r in rows], float)
    ups = np.array([r["update_ms_median"] for r in rows])
    growth = float(np.polyfit(np.log(Ns), np.log(ups), 1)[0]) if len(rows) > 1 else None
    at_2000 = next((r["ratio"] for r in rows if r["landmarks"] == 2000), None)
    result = {"sizes": rows, "n_components": n_components, "landmarks_per_view": PER_VIEW,
              "growth_exponent": growth, "ratio_at_2000": at_2000,
              "targets": {"ratio_at_2000_max": 0.05, "growth_exponent_max": 1.0},
              "wall_time_s": time.perf_counter() - t0, "versions": versions()}
    if out_dir is not None:
        from pathlib import Path  # noqa: PLC0415

        result["fig_5_5"] = _figure(X[:2000], n_components, Path(out_dir) / "ikpca_vs_kpca.png")
    if json_path is not None:
        write_json(json_path, result)
    return result
