"""``visnav eval vpr``: image retrieval on a place-recognition set.

The CSV has ``query_file`` and ``matching_ref_files`` (space-separated),
paths relative to the CSV's folder (the format of shared/data/corridor_vpr).
For every method: recall@1 and recall@5 (a query is correct when a
matching reference is among the top 1 / 5), PR-AUC (average precision of
the top-1 answers ranked by their score: can the method tell when it is
right?) and milliseconds per query.

Methods: ``kpca`` and ``pca`` (landmark voting over a kernel / linear PCA
of the thesis's 15x15 landmark patches, 10 components), ``orb`` (1000 ORB
features at >= 640 px, ratio-test match counts against every reference),
``correlation`` (normalised cross-correlation of 32x24 thumbnails),
``global`` (the dense-SIFT whole-image descriptor alone), ``hybrid``
(global shortlist of 50, re-ranked by ORB matches: visnav's default),
``hybrid-verified`` (re-ranked by homography inliers) and
``hybrid-sequence`` (hybrid plus the sequence filter; it assumes that the
CSV lists queries in the order they were taken and that neighbouring
references in the CSV are neighbouring places, so it is reported but never
the default).

The default is fixed in advance (``hybrid``), not picked by this run's
numbers, so that the set being scored does not choose its own winner.
"""

from __future__ import annotations

import csv
import time
from pathlib import Path

import cv2
import numpy as np
from sklearn.decomposition import PCA
from sklearn.metrics import average_precision_score

from visnav.appearance.global_descriptor import global_descriptors
from visnav.appearance.kpca import KernelPCA
from visnav.appearance.retrieval import (
    FeatureMatchRetrieval,
    HybridConfig,
    HybridRetrieval,
    LandmarkVoting,
    SequenceFilter,
)
from visnav.errors import InvalidInputError
from visnav.experiments.common import Progress, versions, write_json

__all__ = ["load_vpr_set", "eval_vpr", "METHODS", "DEFAULT_METHOD"]

METHODS = ("kpca", "pca", "orb", "correlation", "global", "hybrid", "hybrid-verified", "hybrid-sequence")
DEFAULT_METHOD = "hybrid"


def _read(p: Path) -> np.ndarray:
    img = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise InvalidInputError(f"cannot read image {p}")
    return img


def load_vpr_set(ground_truth_csv: str | Path):
    """(reference paths, query paths, list of sets of matching reference indices)."""
    csv_path = Path(ground_truth_csv)
    if not csv_path.is_file():
        raise InvalidInputError(f"ground-truth file {csv_path} does not exist")
    base = csv_path.parent
    with open(csv_path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    if not rows or "query_file" not in rows[0] or "matching_ref_files" not in rows[0]:
        raise InvalidInputError(f"{csv_path} needs the columns query_file and matching_ref_files")
    refs: dict[str, int] = {}
    queries, truth = [], []
    for r in rows:
        ms = r["matching_ref_files"].split()
        for m in ms:
            refs.setdefault(m, len(refs))
        queries.append(base / r["query_file"])
        truth.append({refs[m] for m in ms})
    ref_paths = [None] * len(refs)
    for name, i in refs.items():
        ref_paths[i] = base / name
    return ref_paths, queries, truth


def _scores_ranking(retriever, refs, queries, sequence: bool = False):
    retriever.fit(refs)
    n = len(refs)
    filt = None
    if sequence:
        # neighbouring references (in CSV order) are neighbouring places
        A = (np.abs(np.arange(n)[:, None] - np.arange(n)[None, :]) <= 2).astype(float)
        filt = SequenceFilter(A)
    out = []
    for q in queries:
        rk = retriever.rank(q)
        if filt is not None:
            out.append(filt.update(rk))
            continue
        s = np.full(n, -np.inf)
        s[rk.views] = rk.score if rk.score is not None else rk.similarity
        out.append(s)
    return out


def _scores_global(refs, queries):
    R = global_descriptors(refs)
    return list(global_descriptors(queries) @ R.T)


def _scores_corr(refs, queries):
    def thumb(im):
        t = cv2.resize(im, (32, 24), interpolation=cv2.INTER_AREA).astype(np.float64).ravel()
        t -= t.mean()
        return t / (np.linalg.norm(t) + 1e-9)

    R = np.array([thumb(im) for im in refs])
    return [R @ thumb(q) for q in queries]


def _scores_voting(model, refs, queries):
    v = LandmarkVoting(model).fit(refs)
    out = []
    for q in queries:
        rk = v.rank(q)
        s = np.zeros(len(refs))
        s[rk.views] = rk.similarity
        out.append(s)
    return out


def eval_vpr(ref_dir, query_dir, ground_truth_csv, json_path, *, methods=METHODS, progress: bool = True) -> dict:
    """Score every method and write the JSON report."""
    say = Progress("vpr", progress)
    ref_paths, query_paths, truth = load_vpr_set(ground_truth_csv)
    for d, name in ((ref_dir, "--ref"), (query_dir, "--query")):
        if not Path(d).is_dir():
            raise InvalidInputError(f"{name} folder {d} does not exist")
    refs = [_read(p) for p in ref_paths]
    queries = [_read(p) for p in query_paths]
    results = {}
    for m in methods:
        t0 = time.perf_counter()
        if m == "kpca":
            scores = _scores_voting(KernelPCA(10), refs, queries)
        elif m == "pca":
            scores = _scores_voting(PCA(10, random_state=0), refs, queries)
        elif m == "orb":
            scores = _scores_ranking(FeatureMatchRetrieval(), refs, queries)
        elif m == "global":
            scores = _scores_global(refs, queries)
        elif m == "hybrid":
            scores = _scores_ranking(HybridRetrieval(), refs, queries)
        elif m == "hybrid-verified":
            scores = _scores_ranking(HybridRetrieval(HybridConfig(verify=True)), refs, queries)
        elif m == "hybrid-sequence":
            scores = _scores_ranking(HybridRetrieval(), refs, queries, sequence=True)
        elif m == "correlation":
            scores = _scores_corr(refs, queries)
        else:
            raise InvalidInputError(f"unknown method {m!r}")
        ms = (time.perf_counter() - t0) * 1000 / len(queries)
        top = [np.argsort(-s, kind="stable") for s in scores]
        r1 = np.array([int(t[0]) in tr for t, tr in zip(top, truth)])
        r5 = np.array([bool(set(map(int, t[:5])) & tr) for t, tr in zip(top, truth)])
        conf = np.array([s[t[0]] for s, t in zip(scores, top)])
        conf = np.where(np.isfinite(conf), conf, -1e9)
        pr_auc = float(average_precision_score(r1, conf)) if r1.any() and not r1.all() else float(r1.mean())
        results[m] = {"recall@1": float(r1.mean()), "recall@5": float(r5.mean()), "pr_auc": pr_auc, "ms_per_query": ms}
        say(f"{m}: recall@1 {r1.mean():.3f}, recall@5 {r5.mean():.3f}, {ms:.1f} ms/query")
    default = DEFAULT_METHOD if DEFAULT_METHOD in results else max(results, key=lambda k: results[k]["recall@1"])
    payload = {"methods": results, "default": default, "queries": len(queries), "references": len(refs),
               "dataset": str(Path(ground_truth_csv)), "versions": versions()}
    if json_path is not None:
        write_json(json_path, payload)
    return payload
