"""``visnav eval homography``: homography accuracy on real image pairs.

A dataset folder in the Oxford affine format holds a reference ``img1.*``,
targets ``img2.*``, ... and ground truth ``H1to2p``, ... (3x3, text, mapping
img1 pixels to imgN pixels). For each pair the score is the mean distance
between img1's four corners mapped by the estimated and by the true H;
a pair succeeds under 3 px.
"""

from __future__ import annotations

import re
import time
import warnings
from pathlib import Path

import cv2
import numpy as np

from visnav.errors import DegenerateGeometryError, InvalidInputError
from visnav.experiments.common import Progress, versions, write_json
from visnav.vision.features import FeatureConfig, detect
from visnav.vision.pairs import PairConfig, homography_between

__all__ = ["find_pairs", "corner_error", "eval_homography", "SUCCESS_PX"]

SUCCESS_PX = 3.0
_IMG_EXT = (".png", ".ppm", ".pgm", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


def _image(folder: Path, stem: str) -> Path | None:
    for ext in _IMG_EXT:
        for p in (folder / f"{stem}{ext}", folder / f"{stem}{ext.upper()}"):
            if p.is_file():
                return p
    return None


def find_pairs(folder: str | Path) -> tuple[Path, list[tuple[str, Path, np.ndarray]]]:
    """The reference image and ``(name, target image, H_true)`` of a dataset.

    Raises InvalidInputError for a folder without img1 or without any pair.
    """
    d = Path(folder)
    if not d.is_dir():
        raise InvalidInputError(f"dataset folder {d} does not exist")
    ref = _image(d, "img1")
    if ref is None:
        raise InvalidInputError(f"{d} has no img1 image (expected img1.png, img1.ppm, ...)")
    pairs = []
    for h in sorted(d.iterdir(), key=lambda p: p.name):
        m = re.fullmatch(r"H1to(\d+)p", h.name)
        if not m:
            continue
        tgt = _image(d, f"img{m.group(1)}")
        if tgt is None:
            continue
        if not h.is_file():
            raise InvalidInputError(f"{h} is not a file of a 3x3 matrix")
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("error")  # an empty file is a warning of loadtxt's: here an error
                H = np.loadtxt(h).reshape(3, 3)
        except (ValueError, OSError, UserWarning) as exc:  # a UnicodeDecodeError is a ValueError
            raise InvalidInputError(f"{h} is not a 3x3 matrix of numbers: {exc}") from None
        cond = np.linalg.cond(H) if np.isfinite(H).all() else np.inf
        if not np.isfinite(cond) or cond > 1e12:
            raise InvalidInputError(f"{h} is not a homography (entries not finite, or the matrix singular)")
        pairs.append((f"1-{m.group(1)}", tgt, H))
    if not pairs:
        raise InvalidInputError(f"{d} has no pair (img1 + imgN + H1toNp)")
    return ref, pairs


def corner_error(H_est: np.ndarray, H_true: np.ndarray, width: int, height: int) -> float:
    """Mean distance (px) between the image corners mapped by two homographies."""
    c = np.array([[0, 0], [width, 0], [width, height], [0, height]], float).reshape(-1, 1, 2)
    a = cv2.perspectiveTransform(c, np.asarray(H_est, float))
    b = cv2.perspectiveTransform(c, np.asarray(H_true, float))
    return float(np.linalg.norm(a - b, axis=2).mean())


def _read_grey(p: Path) -> np.ndarray:
    """The dataset's image ``p`` as grey uint8, checked as every image set's are
    (:func:`visnav.experiments.eval_vpr.read_grey`)."""
    from visnav.experiments.eval_vpr import read_grey  # noqa: PLC0415

    return read_grey(p)


def eval_homography(dataset: str | Path, json_path: str | Path, *, detector: str = "sift", affine: bool = True,
                    max_features: int = 1000, threshold_px: float = 1.5, progress: bool = True) -> dict:
    """Score every pair of a dataset and write the JSON report."""
    say = Progress("homography", progress)
    ref_path, pairs = find_pairs(dataset)
    cfg = PairConfig(FeatureConfig(detector=detector, max_features=max_features, affine=affine), "magsac", threshold_px)
    cfg.features.validate()
    ref = _read_grey(ref_path)
    h, w = ref.shape
    t0 = time.perf_counter()
    feats = detect(ref, cfg.features)
    out = []
    for name, tgt_path, H_true in pairs:
        t = time.perf_counter()
        try:
            res = homography_between(ref, _read_grey(tgt_path), cfg, feats_ref=feats)
            err = corner_error(res.fit.H, H_true, w, h)
            row = {"name": name, "corner_error_px": err, "success": bool(err < SUCCESS_PX),
                   "matches": res.n_matches, "inliers": res.fit.n_inliers}
        except DegenerateGeometryError as exc:
            row = {"name": name, "corner_error_px": None, "success": False, "failure": str(exc)}
        row["seconds"] = time.perf_counter() - t
        out.append(row)
        err_txt = "failed" if row["corner_error_px"] is None else f"{row['corner_error_px']:.2f} px"
        say(f"pair {name}: {err_txt}")
    errs = [r["corner_error_px"] if r["corner_error_px"] is not None else float("inf") for r in out]
    payload = {
        "pairs": out,
        "success_rate": float(np.mean([r["success"] for r in out])),
        "median_corner_error_px": float(np.median(errs)),
        "success_threshold_px": SUCCESS_PX,
        "dataset": str(Path(dataset)),
        "config": {"detector": detector, "affine": affine, "max_features": max_features, "method": "magsac",
                   "threshold_px": threshold_px},
        "seconds": time.perf_counter() - t0,
        "versions": versions(),
    }
    if json_path is not None:
        write_json(json_path, payload)
    return payload
