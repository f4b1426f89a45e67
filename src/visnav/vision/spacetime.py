"""Space-time curves of a non-rigid object (thesis App. A Sect. II).

A point on an object that moves periodically traces a closed curve; seen
by a camera at a constant frame rate, its image positions over one period
are an ordered image curve, the projection of the space-time curve. Such
curves are invariant to the object's deformation over time and need no
frame-to-frame correspondence between two views: a curve of one view is
identified with a curve of the other by its period (and, among curves of
equal period, by its shape).

* :func:`period_samples` -- the period of a tracked point from the
  self-difference of its image track;
* :class:`SpaceTimeCurve` -- one point's curve over one period;
* :func:`curves_from_tracks` -- the curves of several tracked points;
* :func:`identify_curves` -- which curve of the current view is which
  curve of the desired view (an assignment on period and shape;
  :func:`scipy.optimize.linear_sum_assignment`).

Tracks are ``(T, 2)`` pixel positions sampled every ``dt`` seconds (for a
rendered object, the output of pyramidal KLT,
:func:`cv2.calcOpticalFlowPyrLK`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from visnav.errors import InvalidInputError

__all__ = ["SpaceTimeCurve", "period_samples", "curves_from_tracks", "identify_curves", "shape_signature"]


@dataclass(frozen=True)
class SpaceTimeCurve:
    """One period of a tracked point: ``points`` (P, 2) px in time order,
    ``period_s`` its period, ``index`` which track it came from."""

    points: np.ndarray
    period_s: float
    index: int


def period_samples(track: np.ndarray, min_samples: int = 4) -> float:
    """The period (in samples, fractional) of a periodic track (T, 2)
    covering at least 1.5 periods: the lag of least mean squared difference
    between the track and itself shifted, ``d(tau) = mean |x(t + tau) -
    x(t)|^2``, normalised by its running mean (the cumulative mean
    normalised difference of de Cheveigne and Kawahara's YIN, 2002), its
    first dip under 0.1 (else its least value), refined by a parabola
    through the three samples around it. Raises InvalidInputError when the
    track shows no period."""
    x = np.asarray(track, float)
    if x.ndim != 2 or x.shape[1] != 2 or len(x) < 3 * min_samples or not np.isfinite(x).all():
        raise InvalidInputError(f"a track must be (T, 2) finite px with T >= {3 * min_samples}, got {x.shape}")
    n = len(x)
    top = 3 * n // 4
    if float(((x - x.mean(axis=0)) ** 2).sum()) <= 1e-12:
        raise InvalidInputError("the track does not move: no period")
    d = np.array([((x[tau:] - x[:-tau]) ** 2).sum(axis=1).mean() for tau in range(1, top + 1)])
    d = np.r_[0.0, d]
    cmnd = np.ones_like(d)
    cmnd[1:] = d[1:] * np.arange(1, len(d)) / np.maximum(np.cumsum(d[1:]), 1e-12)
    cand = np.flatnonzero(cmnd[min_samples:] < 0.1)
    if len(cand):
        k = int(cand[0] + min_samples)
        while k + 1 < len(cmnd) and cmnd[k + 1] < cmnd[k]:
            k += 1  # down to the bottom of that dip
    else:
        k = int(np.argmin(cmnd[min_samples:]) + min_samples)
        if cmnd[k] > 0.3:
            raise InvalidInputError("the track shows no clear period")
    if 1 <= k < len(cmnd) - 1:
        y0, y1, y2 = cmnd[k - 1], cmnd[k], cmnd[k + 1]
        den = y0 - 2 * y1 + y2
        return float(k + (0.5 * (y0 - y2) / den if den > 1e-12 else 0.0))
    return float(k)


def curves_from_tracks(tracks: list[np.ndarray], dt: float) -> list[SpaceTimeCurve]:
    """The space-time curve of each periodic track: its last period (the
    samples resampled to span exactly one period, so that sample ``k`` of
    two views lies at the same phase up to one shift) and its period (s).
    Tracks with no clear period are left out."""
    if dt <= 0:
        raise InvalidInputError(f"dt must be > 0, got {dt}")
    out = []
    for i, tr in enumerate(tracks):
        try:
            p = period_samples(tr)
        except InvalidInputError:
            continue
        tr = np.asarray(tr, float)
        m = max(int(round(p)), 4)  # the last period, resampled to m samples spanning exactly p sample times
        k = (len(tr) - 1 - p) + np.arange(m) * p / m
        k0 = np.clip(np.floor(k).astype(int), 0, len(tr) - 2)
        f = (k - k0)[:, None]
        out.append(SpaceTimeCurve((1 - f) * tr[k0] + f * tr[k0 + 1], p * dt, i))
    return out


def shape_signature(points: np.ndarray) -> np.ndarray:
    """A shape descriptor of a closed curve that a change of view changes
    little: the sorted eigenvalue ratio of its second moments and the
    normalised radial spread, (2,)."""
    p = np.asarray(points, float)
    c = p - p.mean(axis=0)
    ev = np.sort(np.linalg.eigvalsh(c.T @ c / len(c)))
    r = np.linalg.norm(c, axis=1)
    return np.array([ev[0] / max(ev[1], 1e-12), r.std() / max(r.mean(), 1e-12)])


def identify_curves(desired: list[SpaceTimeCurve], current: list[SpaceTimeCurve], *,
                    period_tol: float = 0.1, shape_weight: float = 0.5) -> list[tuple[int, int]]:
    """Pairs ``(i, j)``: desired curve ``i`` is current curve ``j``.

    The cost of a pair is ``|log(T_i / T_j)| / log(1 + period_tol)`` plus
    ``shape_weight`` times the distance of their shape signatures; the
    assignment of least total cost (Hungarian method) is kept, without
    pairs whose periods differ by more than ``period_tol`` (relative).
    """
    if not desired or not current:
        return []
    C = np.zeros((len(desired), len(current)))
    for i, a in enumerate(desired):
        for j, b in enumerate(current):
            C[i, j] = (abs(math.log(a.period_s / b.period_s)) / math.log(1.0 + period_tol)
                       + shape_weight * float(np.linalg.norm(shape_signature(a.points) - shape_signature(b.points))))
    rows, cols = linear_sum_assignment(C)
    return [(int(i), int(j)) for i, j in zip(rows, cols)
            if abs(desired[i].period_s / current[j].period_s - 1.0) <= period_tol]
