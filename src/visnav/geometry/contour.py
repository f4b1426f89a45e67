"""The homography between two views of a planar closed curve, from the
curves alone: no point of one is known to correspond to a point of the
other (thesis App. A Sect. III-A).

The thesis uses the contour method it cites (an ordered set of contour
pixels, iterative, robust to outliers). A space-time curve is more than a
contour: it is ordered by time, and one period of a tracked point sampled
at a constant frame rate puts sample ``k`` of both views on the same
physical point up to one unknown phase. What is implemented:

1. **The phase by search.** Both curves are resampled to ``n`` samples
   over their period (by time, a periodic cubic spline); cyclic
   shifts on a grid over the period are tried with a linear fit
   (normalised DLT, Hartley and Zisserman 2004, Alg. 4.2), and the best is
   refined to a fraction of a sample (bounded scalar minimisation of the
   symmetric transfer error).
2. **A robust fit at that phase.** The DLT is reweighted with Huber
   weights of the transfer errors until it stops changing (iteratively
   reweighted least squares), so that outlying samples (a tracking
   glitch) do not pull it.

Time matters for curves that are conics: a homography maps a conic onto a
conic in a three-parameter family of ways, so the shape alone cannot fix it;
the (uneven) timing along the curve does.

Array shapes: curves are ``(N, 2)`` pixel coordinates over one period;
``H`` is ``(3, 3)`` and maps the reference curve onto the current one,
``x_cur ~ H x_ref``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from visnav.errors import DegenerateGeometryError, InvalidInputError

__all__ = ["ContourHomography", "homography_from_curves", "weighted_dlt", "resample_periodic"]


@dataclass(frozen=True)
class ContourHomography:
    """``H`` (3, 3) with ``x_cur ~ H x_ref`` (pixels, ``H[2, 2] = 1``);
    ``shift`` the phase of the current curve against the reference (in
    samples of ``n``, fractional); ``rms_px`` the RMS transfer error of the
    samples at that phase; ``n`` the samples compared; ``iterations`` of
    the reweighting."""

    H: np.ndarray
    shift: float
    rms_px: float
    n: int
    iterations: int


def _curve(c, name: str) -> np.ndarray:
    a = np.asarray(c, float)
    if a.ndim != 2 or a.shape[1] != 2 or len(a) < 8:
        raise InvalidInputError(f"{name} must be an (N, 2) curve with N >= 8, got shape {a.shape}")
    if not np.isfinite(a).all():
        raise InvalidInputError(f"{name} has non-finite points")
    return a


def _periodic(curve: np.ndarray):
    """A function ``(n, shift) -> (n, 2)`` resampling the periodic curve
    (N, 2): a periodic cubic spline through its samples."""
    from scipy.interpolate import CubicSpline  # noqa: PLC0415

    c = np.asarray(curve, float)
    m = len(c)
    spline = CubicSpline(np.arange(m + 1), np.vstack([c, c[:1]]), bc_type="periodic", axis=0)
    return lambda n, shift=0.0: spline(((np.arange(n) + shift) * m / n) % m)


def resample_periodic(curve: np.ndarray, n: int, shift: float = 0.0) -> np.ndarray:
    """``n`` samples (n, 2) of the periodic curve (N, 2), one period of
    equally spaced samples, taken at equal steps of the period starting
    ``shift`` samples of ``n`` after its first: a periodic cubic spline
    through the samples (:class:`scipy.interpolate.CubicSpline`), so that a
    fractional shift does not cut the curve's corners."""
    return _periodic(curve)(n, shift)


def _normaliser(p: np.ndarray) -> np.ndarray:
    m = p.mean(axis=0)
    d = np.sqrt(((p - m) ** 2).sum(axis=1)).mean()
    if d <= 1e-12:
        raise DegenerateGeometryError("the points coincide")
    s = np.sqrt(2.0) / d
    return np.array([[s, 0.0, -s * m[0]], [0.0, s, -s * m[1]], [0.0, 0.0, 1.0]])


def weighted_dlt(ref: np.ndarray, cur: np.ndarray, w: np.ndarray | None = None) -> np.ndarray:
    """The homography ``cur ~ H ref`` (3, 3, ``H[2, 2] = 1``) by the
    normalised DLT over point pairs (N, 2) with weights ``w`` (N,) (default
    1): the least-squares algebraic fit of Hartley and Zisserman's Alg. 4.2
    with each pair's two rows scaled by its weight."""
    ref, cur = np.asarray(ref, float), np.asarray(cur, float)
    w = np.ones(len(ref)) if w is None else np.asarray(w, float)
    if len(ref) < 4 or (w > 0).sum() < 4:
        raise DegenerateGeometryError("a homography needs 4 or more weighted pairs")
    Tr, Tc = _normaliser(ref), _normaliser(cur)
    a = np.c_[ref, np.ones(len(ref))] @ Tr.T
    b = np.c_[cur, np.ones(len(cur))] @ Tc.T
    z = np.zeros((len(a), 3))
    r1 = np.hstack([z, -b[:, 2:3] * a, b[:, 1:2] * a])
    r2 = np.hstack([b[:, 2:3] * a, z, -b[:, 0:1] * a])
    A = np.vstack([r1 * w[:, None], r2 * w[:, None]])
    _, sv, Vt = np.linalg.svd(A, full_matrices=False)
    if sv[-2] <= 1e-10 * sv[0]:
        raise DegenerateGeometryError("the points are degenerate (collinear): no unique homography")
    H = np.linalg.inv(Tc) @ Vt[-1].reshape(3, 3) @ Tr
    if abs(H[2, 2]) < 1e-12:
        raise DegenerateGeometryError("the homography maps the origin to infinity")
    return H / H[2, 2]


def _map(H: np.ndarray, p: np.ndarray) -> np.ndarray:
    q = np.c_[p, np.ones(len(p))] @ H.T
    with np.errstate(divide="ignore", invalid="ignore"):
        return q[:, :2] / q[:, 2:3]


def _transfer(H: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Symmetric transfer error (N,) px of the pairs ``b ~ H a``."""
    return np.linalg.norm(_map(H, a) - b, axis=1) + np.linalg.norm(_map(np.linalg.inv(H), b) - a, axis=1)


def homography_from_curves(ref, cur, *, samples: int | None = None, huber_px: float = 2.0,
                           iterations: int = 10, coarse: int = 40) -> ContourHomography:
    """The homography mapping the space-time curve ``ref`` (N, 2 px, one
    period in time order) onto ``cur`` (M, 2 px, one period of the same
    point in another view, starting at an unknown phase), with no point
    correspondences (see the module docs). ``samples``: how many samples
    are compared (default ``max(N, M)``); ``huber_px``: the Huber threshold
    of the reweighting; ``coarse``: phases tried before the fine search
    (every ``n // coarse`` samples: finer than a lobe of any curve a
    tracked point draws, then refined around the best).

    Raises InvalidInputError for malformed curves, DegenerateGeometryError
    when they are too degenerate (a line, a point) to fix a homography.
    """
    from scipy.optimize import minimize_scalar  # noqa: PLC0415

    ref, cur = _curve(ref, "ref"), _curve(cur, "cur")
    if huber_px <= 0 or iterations < 0:
        raise InvalidInputError("huber_px must be > 0 and iterations >= 0")
    n = int(samples or max(len(ref), len(cur)))
    if n < 8:
        raise InvalidInputError(f"samples must be >= 8, got {n}")
    a = resample_periodic(ref, n)
    along = _periodic(cur)

    def cost(s: float) -> float:
        b = along(n, s)
        try:
            e = _transfer(weighted_dlt(a, b), a, b)
        except (DegenerateGeometryError, np.linalg.LinAlgError):
            return math.inf
        v = float((e ** 2).mean())
        return v if math.isfinite(v) else math.inf

    step = max(1, n // coarse)
    grid = np.arange(0, n, step, dtype=float)
    costs = np.array([cost(s) for s in grid])
    if not np.isfinite(costs).any():
        raise DegenerateGeometryError("no phase of the curves gives a homography")
    s0 = float(grid[int(np.argmin(costs))])
    best = minimize_scalar(cost, bounds=(s0 - step, s0 + step), method="bounded", options={"xatol": 1e-3})
    shift = float(best.x) if best.fun <= costs.min() else s0
    b = along(n, shift)
    H = weighted_dlt(a, b)
    it = 0
    for it in range(1, iterations + 1):
        e = _transfer(H, a, b) / 2.0
        w = np.where(e <= huber_px, 1.0, huber_px / np.maximum(e, 1e-12))
        H_new = weighted_dlt(a, b, np.sqrt(w))
        change = float(np.abs(_map(H_new, a) - _map(H, a)).max())
        H = H_new
        if change < 1e-4:
            break
    rms = float(np.sqrt(((np.linalg.norm(_map(H, a) - b, axis=1)) ** 2).mean()))
    return ContourHomography(H, shift % n, rms, n, it)
