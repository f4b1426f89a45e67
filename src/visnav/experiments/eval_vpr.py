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
``global`` (the dense-SIFT whole-image descriptor alone), ``global-adapted``
(the same with the query stream's mean descriptor moved onto the
references', :class:`~visnav.appearance.retrieval.DescriptorMeanShift`: the
default's first stage), ``global-standardised`` (the same standardised per
dimension, the references by their own mean and spread and the queries by
the stream's, :class:`~visnav.appearance.retrieval.DescriptorStandardiser`),
``hybrid``
(visnav's default: a shortlist of 50 by the global descriptor and visual
words, re-ranked by ORB matches where the local evidence is strong: the
query's own, 25 or more homography inliers with one of its five best-matched
views, or the stream's (the queries in the CSV's order), a quarter of the
last 20 queries with their own; else the global descriptor's order;
:class:`~visnav.appearance.retrieval.HybridConfig`),
``hybrid-always`` (re-ranked on every query), ``hybrid-per-query`` (the
gate on each query's own evidence only), ``hybrid-verified`` (re-ranked by
homography inliers), ``hybrid-standardised`` (its first stage
``global-standardised``: ``HybridConfig.domain_spread``), and
``hybrid-sequence`` (hybrid plus the sequence filter), ``sift`` (the
thesis's SIFT matcher, Sect. 5.5: ratio-test SIFT match counts against every
reference), and the sequence matchers (SeqSLAM,
:class:`~visnav.appearance.sequence.SequenceMatcher`, over 20 frames):
``sequence`` (the global descriptor's similarities, speeds 0.5-2
references per frame searched under a prior centred on one), ``sequence-
constant`` (the same at one reference per frame), ``sequence-standardised``
(``sequence`` over ``global-standardised``'s similarities) and
``sequence-baseline``
(SeqSLAM as first published: patch-normalised 64 x 32 thumbnails, 10
frames, one speed). The sequence methods assume that the CSV lists queries
in the order they were taken and that the references, sorted by name, are
in travel order, so they are reported but never the single-frame default.

A set's queries keep the references' pace (one reference per query); a
robot does not. ``streams`` scores the sequence matchers on the same
queries resampled at other paces (:data:`PACES`: half and one and a half
references per query, stops, a pace drawn at random, a slow stretch then a
fast one): a query repeated is a robot passing a place in two frames, a
query skipped one driven past between frames.

Several sets (``datasets``: folders with ``ref/``, ``query/`` and
``ground_truth.csv``, the layout of shared/data) give one table of methods
x sets, a figure of precision-recall curves (``pr_curves.png``) and, per
set, the default's right and wrong answers (``examples_<set>.png``).

The default is fixed in advance (``hybrid``), not picked by this run's
numbers, so that the set being scored does not choose its own winner.
"""

from __future__ import annotations

import csv
import io
import time
from pathlib import Path

import cv2
import numpy as np
from sklearn.decomposition import PCA
from sklearn.metrics import average_precision_score

from visnav.appearance.condition import ConditionCheck
from visnav.appearance.global_descriptor import global_descriptors
from visnav.appearance.kpca import KernelPCA
from visnav.appearance.retrieval import (
    DescriptorMeanShift,
    DescriptorStandardiser,
    FeatureMatchRetrieval,
    HybridConfig,
    HybridRetrieval,
    LandmarkVoting,
    SequenceFilter,
)
from visnav.appearance.sequence import SequenceMatcher, SequenceMatcherConfig
from visnav.errors import InvalidInputError
from visnav.experiments.common import Progress, versions, write_json
from visnav.localization.localizer import SIFT_MATCHING
from visnav.vision.features import MIN_IMAGE_SIDE

__all__ = ["load_vpr_set", "read_grey", "eval_vpr", "eval_vpr_sets", "dataset_parts", "METHODS", "DEFAULT_METHOD"]

METHODS = ("kpca", "pca", "orb", "sift", "correlation", "global", "global-adapted", "global-standardised", "hybrid",
           "hybrid-always", "hybrid-per-query", "hybrid-verified", "hybrid-standardised", "hybrid-sequence",
           "sequence", "sequence-constant", "sequence-standardised", "sequence-baseline")
DEFAULT_METHOD = "hybrid"

#: query streams resampled to other paces (references advanced before each query, in order), for ``streams``
PACES = {
    "half": (0.5,) * 1000,
    "one and a half": (1.5,) * 1000,
    "stops": (1.0,) * 20 + (0.0,) * 5 + (1.0,) * 30 + (0.0,) * 5 + (1.2,) * 1000,
    "random 0.75-1.25": tuple(np.random.default_rng(0).uniform(0.75, 1.25, 1000).round(4)),
    "slow then fast": (0.7,) * 40 + (1.3,) * 1000,
}


#: image files an image folder holds
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".ppm", ".pgm", ".bmp", ".tif", ".tiff")


def read_grey(p: Path, min_side: int = MIN_IMAGE_SIDE) -> np.ndarray:
    """A grey uint8 image (H, W) from ``p``; InvalidInputError for a file that
    is not an image, is truncated (Pillow decodes it fully to tell) or is
    smaller than ``min_side`` px a side. The pixels are OpenCV's decoding."""
    from PIL import Image, UnidentifiedImageError  # noqa: PLC0415

    try:
        with Image.open(p) as im:
            im.load()  # raises for a truncated file, which OpenCV decodes with a warning only
    except (OSError, UnidentifiedImageError, ValueError) as exc:
        raise InvalidInputError(f"cannot read image {p}: {exc}") from None
    img = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise InvalidInputError(f"cannot read image {p}")
    if min(img.shape) < min_side:
        raise InvalidInputError(f"image {p} is {img.shape[1]}x{img.shape[0]} px; need {min_side} px a side")
    return img


def _inside(path: Path, folder: Path, what: str, csv_path: Path, row: int) -> Path:
    """``path`` resolved, which must lie inside ``folder`` (a CSV may not point elsewhere)."""
    try:
        p = path.resolve()
    except (ValueError, OSError) as exc:  # a NUL byte in the name, a loop of links
        raise InvalidInputError(f"{csv_path} row {row} names {what} that is not a usable path ({exc})") from None
    try:
        p.relative_to(folder.resolve())
    except ValueError:
        raise InvalidInputError(f"{csv_path} row {row} names {what} {path}, which is not inside {folder}") from None
    if not p.is_file():
        raise InvalidInputError(f"{csv_path} row {row} names {what} {path}, which does not exist")
    return p


def load_vpr_set(ref_dir, query_dir, ground_truth_csv) -> tuple[list[Path], list[Path], list[set[int]], int]:
    """The references (every image of ``ref_dir``, by name), the queries of
    the ground-truth CSV (columns ``query_file`` and ``matching_ref_files``,
    paths relative to the CSV's folder, which must lie inside ``query_dir``
    and ``ref_dir``) and, per query, the indices of its matching references;
    queries with no matching reference are left out (their count is the
    fourth value). InvalidInputError for anything else."""
    csv_path, refs_dir, queries_dir = Path(ground_truth_csv), Path(ref_dir), Path(query_dir)
    if not csv_path.is_file():
        raise InvalidInputError(f"ground-truth file {csv_path} does not exist")
    for d, name in ((refs_dir, "--ref"), (queries_dir, "--query")):
        if not d.is_dir():
            raise InvalidInputError(f"{name} folder {d} does not exist")
    ref_paths = sorted((p.resolve() for p in refs_dir.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES),
                       key=lambda p: p.name)
    if not ref_paths:
        raise InvalidInputError(f"the --ref folder {refs_dir} holds no images ({', '.join(IMAGE_SUFFIXES)})")
    index = {p: i for i, p in enumerate(ref_paths)}
    try:
        rows = list(csv.DictReader(io.StringIO(csv_path.read_bytes().decode("utf-8"))))
    except (UnicodeDecodeError, csv.Error) as exc:
        raise InvalidInputError(f"{csv_path} is not a CSV text file: {exc}") from None
    if not rows or "query_file" not in rows[0] or "matching_ref_files" not in rows[0]:
        raise InvalidInputError(f"{csv_path} needs the columns query_file and matching_ref_files")
    base = csv_path.parent
    queries, truth, unmatched = [], [], 0
    for k, r in enumerate(rows, start=2):  # row 1 is the header
        if not r.get("query_file"):
            raise InvalidInputError(f"{csv_path} row {k} has no query_file")
        q = _inside(base / r["query_file"], queries_dir, "the query", csv_path, k)
        ms = [_inside(base / m, refs_dir, "the reference", csv_path, k) for m in (r["matching_ref_files"] or "").split()]
        if not ms:
            unmatched += 1  # no place of the map matches it: it scores no method
            continue
        queries.append(q)
        truth.append({index[m] for m in ms})
    if not queries:
        raise InvalidInputError(f"{csv_path} has no query with a matching reference")
    return ref_paths, queries, truth, unmatched


def _relative(path: Path, csv_path: Path) -> str:
    """``path`` relative to the CSV's folder (as the CSV names it), so that results name no machine's folders."""
    try:
        return str(Path(path).resolve().relative_to(csv_path.resolve().parent))
    except ValueError:
        return Path(path).name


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


def _scores_global_adapted(refs, queries):
    R = global_descriptors(refs)
    shift = DescriptorMeanShift.of(R, HybridConfig().domain_prior_frames)
    return [R @ shift(g) for g in global_descriptors(queries)]


def _scores_global_standardised(refs, queries):
    R = global_descriptors(refs)
    cfg = HybridConfig()
    std = DescriptorStandardiser.of(R, cfg.domain_prior_frames, cfg.domain_spread_floor)
    Z, _ = std.memory(R)
    return [Z @ std(g) for g in global_descriptors(queries)]


def _scores_corr(refs, queries):
    def thumb(im):
        t = cv2.resize(im, (32, 24), interpolation=cv2.INTER_AREA).astype(np.float64).ravel()
        t -= t.mean()
        return t / (np.linalg.norm(t) + 1e-9)

    R = np.array([thumb(im) for im in refs])
    return [R @ thumb(q) for q in queries]


def _patch_normalised(im: np.ndarray, size=(64, 32), patch: int = 8) -> np.ndarray:
    """SeqSLAM's image: a ``size`` thumbnail whose ``patch`` x ``patch``
    patches are each normalised to zero mean and unit spread, flattened."""
    t = cv2.resize(im, size, interpolation=cv2.INTER_AREA).astype(np.float64)
    h, w = t.shape
    blocks = t[: h - h % patch, : w - w % patch].reshape(h // patch, patch, w // patch, patch)
    mean = blocks.mean(axis=(1, 3), keepdims=True)
    sd = blocks.std(axis=(1, 3), keepdims=True)
    return ((blocks - mean) / (sd + 1e-9)).ravel()


def _scores_sequence(similarities: list[np.ndarray], config: SequenceMatcherConfig) -> list[np.ndarray]:
    """SeqSLAM over the queries in order: each query's scores over every reference."""
    matcher = SequenceMatcher(len(similarities[0]), config)
    return [matcher.update(s).scores for s in similarities]


def paced_stream(n_queries: int, steps) -> np.ndarray:
    """Query indices of a stream that advances ``steps[k]`` queries before
    its frame ``k + 1`` (its first frame is query 0), while it lasts."""
    pos = np.r_[0.0, np.cumsum(steps)]
    return np.rint(pos[pos <= n_queries - 1]).astype(int)


def _streams(similarities: list[np.ndarray], truth: list[set[int]]) -> dict:
    """recall@1 of ``sequence`` and ``sequence-constant`` on the queries
    resampled at each of :data:`PACES`."""
    G = np.asarray(similarities)
    out = {}
    for name, steps in PACES.items():
        qi = paced_stream(len(G), steps)
        out[name] = {"frames": int(len(qi))}
        for m, cfg in (("sequence", SequenceMatcherConfig()), ("sequence-constant", SequenceMatcherConfig(speeds=(1.0,)))):
            top = [int(np.argmax(s)) for s in _scores_sequence(list(G[qi]), cfg)]
            out[name][m] = float(np.mean([t in truth[q] for t, q in zip(top, qi)]))
    return out


def _scores_sad(refs, queries):
    """Negated mean absolute difference of patch-normalised thumbnails (SeqSLAM's image difference)."""
    R = np.array([_patch_normalised(im) for im in refs])
    return [-np.abs(R - _patch_normalised(q)).mean(axis=1) for q in queries]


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
    ref_paths, query_paths, truth, unmatched = load_vpr_set(ref_dir, query_dir, ground_truth_csv)
    refs = [read_grey(p) for p in ref_paths]
    queries = [read_grey(p) for p in query_paths]
    check = ConditionCheck().fit(refs)
    conditions = [check.check(q) for q in queries]
    flagged = np.array([bool(c.flags) for c in conditions])
    results = {}
    global_sims = None  # the global descriptor's similarities, when a method computed them (for ``streams``)
    for m in methods:
        t0 = time.perf_counter()
        if m == "kpca":
            scores = _scores_voting(KernelPCA(10), refs, queries)
        elif m == "pca":
            scores = _scores_voting(PCA(10, random_state=0), refs, queries)
        elif m == "orb":
            scores = _scores_ranking(FeatureMatchRetrieval(), refs, queries)
        elif m == "sift":
            scores = _scores_ranking(FeatureMatchRetrieval(SIFT_MATCHING), refs, queries)
        elif m == "sequence":
            global_sims = _scores_global(refs, queries)
            scores = _scores_sequence(global_sims, SequenceMatcherConfig())
        elif m == "sequence-constant":
            global_sims = _scores_global(refs, queries)
            scores = _scores_sequence(global_sims, SequenceMatcherConfig(speeds=(1.0,)))
        elif m == "sequence-standardised":
            scores = _scores_sequence(_scores_global_standardised(refs, queries), SequenceMatcherConfig())
        elif m == "sequence-baseline":
            scores = _scores_sequence(_scores_sad(refs, queries), SequenceMatcherConfig(length=10, speeds=(1.0,)))
        elif m == "global":
            scores = global_sims = _scores_global(refs, queries)
        elif m == "global-adapted":
            scores = _scores_global_adapted(refs, queries)
        elif m == "global-standardised":
            scores = _scores_global_standardised(refs, queries)
        elif m == "hybrid-standardised":
            scores = _scores_ranking(HybridRetrieval(HybridConfig(domain_spread=True)), refs, queries)
        elif m == "hybrid":
            scores = _scores_ranking(HybridRetrieval(), refs, queries)
        elif m == "hybrid-verified":
            scores = _scores_ranking(HybridRetrieval(HybridConfig(verify=True)), refs, queries)
        elif m == "hybrid-always":
            scores = _scores_ranking(HybridRetrieval(HybridConfig(rerank_min_inliers=0)), refs, queries)
        elif m == "hybrid-per-query":
            scores = _scores_ranking(HybridRetrieval(HybridConfig(evidence_window=0)), refs, queries)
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
        results[m] = {"recall@1": float(r1.mean()), "recall@5": float(r5.mean()), "pr_auc": pr_auc, "ms_per_query": ms,
                      #: recall@1 on the queries flagged as unlike the references (dark, low contrast) and the others
                      "recall@1_flagged": float(r1[flagged].mean()) if flagged.any() else None,
                      "recall@1_unflagged": float(r1[~flagged].mean()) if (~flagged).any() else None,
                      "per_query": {"top1": [int(t[0]) for t in top], "correct": r1.tolist(), "confidence": conf.tolist()}}
        say(f"{m}: recall@1 {r1.mean():.3f}, recall@5 {r5.mean():.3f}, {ms:.1f} ms/query")
    default = DEFAULT_METHOD if DEFAULT_METHOD in results else max(results, key=lambda k: results[k]["recall@1"])
    payload = {"methods": results, "default": default, "queries": len(queries), "references": len(refs),
               "queries_without_match": unmatched,
               "condition": {"flagged": int(flagged.sum()),
                             "dark": sum("dark" in c.flags for c in conditions),
                             "low_contrast": sum("low contrast" in c.flags for c in conditions),
                             "reference_mean": check.mean_, "reference_contrast": check.contrast_,
                             "rule": "mean or spread of the grey levels below half the references' median"},
               "image_size": [int(queries[0].shape[1]), int(queries[0].shape[0])],
               "dataset": str(Path(ground_truth_csv)), "versions": versions(),
               "query_files": [_relative(p, Path(ground_truth_csv)) for p in query_paths],
               "reference_files": [_relative(p, Path(ground_truth_csv)) for p in ref_paths],
               "truth": [sorted(t) for t in truth]}
    if {"sequence", "sequence-constant"} & set(methods):
        payload["streams"] = _streams(global_sims if global_sims is not None else _scores_global(refs, queries), truth)
    if json_path is not None:
        write_json(json_path, payload)
    return payload


def dataset_parts(folder) -> tuple[Path, Path, Path]:
    """``(ref/, query/, ground_truth.csv)`` of a set folder laid out as
    shared/data's; InvalidInputError naming what is missing."""
    d = Path(folder)
    if not d.is_dir():
        raise InvalidInputError(f"the set {d} is not a folder")
    parts = (d / "ref", d / "query", d / "ground_truth.csv")
    missing = [x.name for x in parts if not x.exists()]
    if missing:
        raise InvalidInputError(f"the set {d} has no {', '.join(missing)} (a set folder holds ref/, query/ and "
                                "ground_truth.csv)")
    return parts


def eval_vpr_sets(datasets, json_path, out_dir=None, *, methods=METHODS, progress: bool = True) -> dict:
    """:func:`eval_vpr` on each set folder of ``datasets``; one table of
    methods x sets (recall@1, recall@5, PR-AUC, ms per query) and, with
    ``out_dir``, ``pr_curves.png`` and ``examples_<set>.png``."""
    folders = [Path(d) for d in datasets]
    names = [f.resolve().name for f in folders]
    if len(set(names)) != len(names):
        raise InvalidInputError(f"two sets have the same name: {names}")
    parts = [dataset_parts(f) for f in folders]  # every set checked before any runs
    say = Progress("vpr", progress)
    sets = {}
    for name, (ref, query, gt) in zip(names, parts):
        say(f"set {name}")
        sets[name] = eval_vpr(ref, query, gt, None, methods=methods, progress=progress)
    table = {m: {n: {k: sets[n]["methods"][m][k] for k in ("recall@1", "recall@5", "pr_auc", "ms_per_query")}
                 for n in names} for m in methods}
    payload = {"sets": sets, "table": table, "default": DEFAULT_METHOD, "versions": versions()}
    if out_dir is not None:
        out = Path(out_dir)
        plot_pr_curves(sets, out / "pr_curves.png")
        for name, (_, _, gt) in zip(names, parts):
            plot_examples(sets[name], Path(gt).parent, out / f"examples_{name}.png")
    if json_path is not None:
        write_json(json_path, payload)
    return payload


def plot_pr_curves(sets: dict, path: Path) -> Path:
    """Precision against recall of each method's top-1 answers ranked by
    their confidence, one panel per set."""
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415
    from sklearn.metrics import precision_recall_curve  # noqa: PLC0415

    fig, axes = plt.subplots(1, len(sets), figsize=(5.2 * len(sets) + 2.2, 4.6), squeeze=False)
    names = list(dict.fromkeys(m for res in sets.values() for m in res["methods"]))
    colours = plt.get_cmap("tab20")(np.linspace(0, 1, 20))
    # one colour per method in every panel; a stream's methods (sequence matchers and filters) dashed;
    # the default thick and black
    style = {m: {"color": "black" if m == DEFAULT_METHOD else colours[(2 * i) % 20 + (2 * i) // 20],
                 "ls": "--" if "sequence" in m else "-", "lw": 2.4 if m == DEFAULT_METHOD else 1.1,
                 "zorder": 3 if m == DEFAULT_METHOD else 2}
             for i, m in enumerate(names)}
    for ax, (name, res) in zip(axes[0], sets.items()):
        for m, r in res["methods"].items():
            pq = r["per_query"]
            correct, conf = np.array(pq["correct"], bool), np.array(pq["confidence"], float)
            if correct.any():
                prec, rec, _ = precision_recall_curve(correct, conf)
                # recall of the whole set: the share of queries answered right above each threshold
                ax.plot(rec * correct.mean(), prec, **style[m])
        ax.set_xlabel("recall (queries answered right)")
        ax.set_ylabel("precision")
        ax.set_xlim(0, 1)
        ax.set_ylim(0, 1.02)
        ax.set_title(f"{name}: {res['queries']} queries, {res['references']} references, "
                     f"{res['image_size'][0]}x{res['image_size'][1]} px", fontsize=9)
    from matplotlib.lines import Line2D  # noqa: PLC0415

    def r1(m):
        return " / ".join(f"{res['methods'][m]['recall@1']:.2f}" if m in res["methods"] else "-" for res in sets.values())

    axes[0][-1].legend([Line2D([], [], **style[m]) for m in names], [f"{m} ({r1(m)})" for m in names], fontsize=6.5,
                       loc="upper left", bbox_to_anchor=(1.02, 1.0), title="recall@1: " + " / ".join(sets),
                       title_fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_examples(res: dict, root: Path, path: Path, n: int = 3) -> Path:
    """The default method's first ``n`` right and ``n`` wrong answers: each
    row the query, the reference it retrieved, and a true match."""
    from visnav.experiments.figures import save_mosaic  # noqa: PLC0415

    pq = res["methods"][res["default"]]["per_query"]
    right = [i for i, c in enumerate(pq["correct"]) if c][:n]
    wrong = [i for i, c in enumerate(pq["correct"]) if not c][:n]
    imgs, caps = [], []
    for i in right + wrong:
        q = cv2.imread(str(root / res["query_files"][i]), cv2.IMREAD_COLOR)
        got = cv2.imread(str(root / res["reference_files"][pq["top1"][i]]), cv2.IMREAD_COLOR)
        true = cv2.imread(str(root / res["reference_files"][res["truth"][i][0]]), cv2.IMREAD_COLOR)
        size = (max(160, q.shape[1]), max(120, q.shape[0] * max(160, q.shape[1]) // q.shape[1]))
        for im, cap in ((q, f"query {i}"), (got, ("right: " if i in right else "wrong: ") + "retrieved"),
                        (true, "a true match")):
            imgs.append(cv2.cvtColor(cv2.resize(im, size, interpolation=cv2.INTER_NEAREST), cv2.COLOR_BGR2RGB))
            caps.append(cap)
    if imgs:
        save_mosaic(imgs, caps, path, cols=3)
    return path
