"""``visnav bench memory``: retrieval latency and storage against memory size.

Views are rendered at random free poses of several sim worlds (kinematic
placement, so 10 000 views take minutes, not hours); queries are rendered
0.05-0.2 m and 3-10 deg away from randomly chosen stored views. For each
memory size (default 100, 1 000 and 10 000 views) it measures, per query:

* ``exact`` / ``hnsw``: the whole-image descriptor plus the index search
  (ms; ``descriptor_ms_median`` and ``search_ms_median`` are the two parts),
  and recall@1 against the rule of ``eval localization`` (the
  retrieved view is the one nearest the query's true camera pose, 5 cm
  ties), with ``recall_difference`` = exact - hnsw;
* ``hybrid_ms``: the full default localization (shortlist of 50 by the
  HNSW index and the visual words, plus ORB re-ranking);
* ``sequence_ms``: one frame of the sequence matcher
  (:class:`~visnav.appearance.sequence.SequenceMatcher`, 20 frames, 9
  speeds) over the whole-image similarities to every view (the exact
  search's dot products included);
* bytes per view: the PNG and each derived array as stored, and the HNSW
  index's resident size.

And for each store size (``store_sizes``, default 5 000 and 20 000 views), a
memory of that many views is written (images and derived arrays repeated
from rendered samples, two views per place, places on a grid 0.5 m apart
joined to their four neighbours, as an exploration of a large floor would
join them) and measured: its file size, the time to open it
(:meth:`VisualExperience.open`, read-only: every row of the views and edges
validated, every whole-image descriptor read and checked, the graph built;
median and largest of ``open_repeats`` openings), the process's peak memory
after the first opening, the time to read one view's landmarks and local
features when they are first asked for (opening leaves them in the store),
and planning (:func:`visnav.planning.view_path`, Dijkstra) between random
pairs of views.
"""

from __future__ import annotations

import math
import resource
import tempfile
import time
from pathlib import Path

import numpy as np

from visnav.appearance.global_descriptor import global_descriptor
from visnav.appearance.index import ExactIndex, HNSWIndex
from visnav.appearance.landmarks import extract_landmarks
from visnav.appearance.retrieval import HybridConfig, HybridRetrieval, local_features
from visnav.appearance.sequence import SequenceMatcher
from visnav.errors import InvalidInputError
from visnav.experiments.common import Progress, versions, write_json
from visnav.experiments.eval_localization import correct_views
from visnav.memory.experience import VisualExperience
from visnav.memory.store import array_to_bytes, encode_png
from visnav.planning import view_path
from visnav.sim.oracle import Oracle
from visnav.sim.world import SimWorld

__all__ = ["bench_memory"]

WORLDS = (("lab-cluttered", 101), ("lab-open", 102), ("corridor", 103), ("lab-cluttered", 104), ("lab-open", 105))


def _sample_poses(oracle: Oracle, n: int, rng) -> np.ndarray:
    grid = oracle.accessible_grid(0.3)
    cells = np.argwhere(grid)
    X, Y = oracle.spec.cell_centers()
    pick = cells[rng.integers(0, len(cells), n)]
    return np.column_stack([X[pick[:, 0], pick[:, 1]], Y[pick[:, 0], pick[:, 1]], rng.uniform(-math.pi, math.pi, n)])


def _memory_views(per_world: int, cfg: HybridConfig, rng: np.random.Generator, say, t0: float):
    """Views rendered at ``per_world`` random poses of each of :data:`WORLDS`:
    their descriptors, camera poses, world indices and local features, and the
    byte sizes of one view's PNG and arrays as the store keeps them."""
    descs, cams, owner = [], [], []
    sample_png = sample_arrays = None
    feats_all = []
    for w_i, (layout, wseed) in enumerate(WORLDS):
        world = SimWorld(layout, wseed)
        oracle = Oracle(world)
        poses = _sample_poses(oracle, per_world, rng)
        for k, pose in enumerate(poses):
            world.place_robot(pose, 0.0)
            img = world.render("head")
            descs.append(global_descriptor(img, cfg.descriptor))
            cams.append(oracle.camera_pose_2d())
            owner.append(w_i)
            feats_all.append(local_features(img, cfg.features, cfg.min_width))
            if sample_png is None:
                lm = extract_landmarks(img)
                f = local_features(img, cfg.features, cfg.min_width)
                sample_png = len(encode_png(img))
                sample_arrays = {"global": len(array_to_bytes(descs[-1])), "landmarks": len(array_to_bytes(lm.vectors)),
                                 "landmark_xy": len(array_to_bytes(lm.xy)), "kp_xy": len(array_to_bytes(f.xy)),
                                 "kp_desc": len(array_to_bytes(f.descriptors))}
            if (len(descs)) % 1000 == 0:
                say(f"{len(descs)} views rendered ({time.perf_counter() - t0:.0f} s)")
        world.close()
    return descs, cams, owner, feats_all, sample_png, sample_arrays


def _query_images(C: np.ndarray, owner: np.ndarray, qi: np.ndarray, rng: np.random.Generator):
    """Query images 5-20 cm and 3-10 degrees from the stored views ``qi``, and
    their camera poses with the worlds set 1 km apart (so that no query of one
    world counts as near a view of another)."""
    q_images, q_cams = [], []
    by_world: dict[int, list[int]] = {}
    for i in qi:
        by_world.setdefault(int(owner[i]), []).append(int(i))
    for w_i, idx in by_world.items():
        world = SimWorld(*WORLDS[w_i])
        oracle = Oracle(world)
        for i in idx:
            # the stored view's base pose is not kept; perturb its camera pose and place the base behind it
            x, y, psi = C[i]
            r, a = rng.uniform(0.05, 0.2), rng.uniform(-math.pi, math.pi)
            th = psi + math.radians(rng.uniform(3, 10)) * rng.choice([-1, 1])
            fwd = world.robot_config.camera.forward_m
            world.place_robot((x + r * math.cos(a) - fwd * math.cos(th), y + r * math.sin(a) - fwd * math.sin(th), th))
            q_images.append(world.render("head"))
            q_cams.append(oracle.camera_pose_2d() + np.array([w_i * 1000.0, 0.0, 0.0]))
        world.close()
    return q_images, q_cams


def _time_indexes(D: np.ndarray, q_images: list, q_cams: list, Cw: np.ndarray, cfg: HybridConfig):
    """Latency (the descriptor plus the search), recall@1 and build time of
    the exact and the HNSW index over descriptors ``D`` (N, dim); returns the
    row and the HNSW index."""
    row = {}
    for kind, index in (("exact", ExactIndex(D.shape[1])), ("hnsw", HNSWIndex(D.shape[1]))):
        tb = time.perf_counter()
        index.add(D)
        build = time.perf_counter() - tb
        hits, times, desc_ms = 0, [], []
        for im, qc in zip(q_images, q_cams):
            ts = time.perf_counter()
            v = global_descriptor(im, cfg.descriptor)
            tm = time.perf_counter()
            _, idx = index.search(v, 1)
            times.append((time.perf_counter() - ts) * 1000)
            desc_ms.append((tm - ts) * 1000)
            hits += int(idx[0, 0]) in correct_views(qc, Cw)
        # the query's latency is the descriptor plus the search; both parts are reported too
        search_ms = np.array(times) - np.array(desc_ms)
        row[kind] = {"ms_per_query_median": float(np.median(times)), "ms_per_query_p95": float(np.percentile(times, 95)),
                     "descriptor_ms_median": float(np.median(desc_ms)), "search_ms_median": float(np.median(search_ms)),
                     "recall@1": hits / len(q_images), "build_s": build}
        if kind == "hnsw":
            hnsw = index
    return row, hnsw


def _store_scale(n: int, images: list, work: Path, rng: np.random.Generator, plans: int, say,
                 open_repeats: int = 3) -> dict:
    """Write a memory of ``n`` views (module docs) into ``work`` and time
    opening it and planning on it."""
    from visnav.geometry.camera import intrinsics_from_hfov  # noqa: PLC0415

    h, w = images[0].shape[:2]
    path = work / f"memory-{n}.sqlite"
    t0 = time.perf_counter()
    exp = VisualExperience.create(path, intrinsics_from_hfov(w, h, math.radians(60)), camera_height_m=0.5,
                                  camera_tilt_rad=0.26)
    derived = [exp._derive(im) for im in images]  # noqa: SLF001 (each sample's arrays, derived once)
    side = math.ceil(math.sqrt(n / 2))
    ids = []
    with exp.db.transaction():
        for k in range(n):
            place = k // 2
            pose = [0.5 * (place % side), 0.5 * (place // side), 0.0]
            (vid,) = exp.db.add_views([{"image": images[k % len(images)], "odom_pose": pose, "pan_rad": math.pi * (k % 2),
                                        "tilt_rad": 0.26, "timestamp_s": float(k), "place": place,
                                        "facing": "front" if k % 2 == 0 else "rear"}])
            exp.db.put_view_arrays(vid, derived[k % len(images)])
            ids.append(vid)
        for k in range(0, n - 1, 2):
            exp.db.add_edge(ids[k], ids[k + 1], [0.0, 0.0, math.pi], length_m=0.0, time_s=4.0, kind="turn")
        for place in range(math.ceil(n / 2)):
            for nb in ((place + 1) if (place + 1) % side else None, place + side):
                if nb is not None and 2 * nb < n:
                    exp.db.add_edge(ids[2 * place], ids[2 * nb], [0.5, 0.0, 0.0], length_m=0.5, time_s=2.5)
    exp.close()
    build_s = time.perf_counter() - t0
    peak_before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    opens = []
    for k in range(open_repeats):
        if k:
            exp.close()
        t1 = time.perf_counter()
        exp = VisualExperience.open(path, read_only=True)
        opens.append(time.perf_counter() - t1)
        if not k:
            peak_after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    local_ms = []
    for v in rng.choice(exp.view_ids, min(50, n), replace=False):
        ts = time.perf_counter()
        exp.features(int(v))
        exp.landmarks(int(v))
        local_ms.append((time.perf_counter() - ts) * 1000)
    times = []
    for _ in range(plans):
        a, b = (int(x) for x in rng.choice(exp.view_ids, 2, replace=False))
        ts = time.perf_counter()
        view_path(exp.graph, a, b)
        times.append((time.perf_counter() - ts) * 1000)
    row = {"views": len(exp), "edges": exp.graph.number_of_edges(), "file_bytes": path.stat().st_size,
           "build_s": build_s, "open_s": float(np.median(opens)), "open_s_max": float(np.max(opens)),
           "open_repeats": len(opens), "peak_rss_growth_mb_on_open": (peak_after - peak_before) / 1024,
           "local_arrays_first_read_ms_median": float(np.median(local_ms)),
           "planning_ms_median": float(np.median(times)), "planning_ms_max": float(np.max(times))}
    exp.close()
    path.unlink()
    say(f"store of {n} views: {row['file_bytes'] / 1e6:.0f} MB, opened in {row['open_s']:.2f} s, planning "
        f"{row['planning_ms_median']:.1f} ms median")
    return row


def bench_memory(json_path, *, sizes=(100, 1000, 10000), queries: int = 200, seed: int = 0,
                 store_sizes=(5000, 20000), plans: int = 50, progress: bool = True) -> dict:
    """Run the benchmark and write the JSON report."""
    if not sizes or min(sizes) < 10:
        raise InvalidInputError(f"memory sizes must be >= 10, got {sizes}")
    if store_sizes and min(store_sizes) < 4:
        raise InvalidInputError(f"store sizes must be >= 4 views, got {store_sizes}")
    say = Progress("bench memory", progress)
    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    n_max = max(sizes)
    cfg = HybridConfig()
    descs, cams, owner, feats_all, sample_png, sample_arrays = _memory_views(math.ceil(n_max / len(WORLDS)), cfg,
                                                                              rng, say, t0)
    D = np.stack(descs)[:n_max]
    C = np.array(cams)[:n_max]
    owner = np.array(owner)[:n_max]

    results = {}
    for n in sorted(sizes):
        q_images, q_cams = _query_images(C, owner, rng.choice(n, size=min(queries, n), replace=False), rng)
        Cw = C[:n] + np.column_stack([owner[:n] * 1000.0, np.zeros(n), np.zeros(n)])  # worlds far apart
        row, hnsw = _time_indexes(D[:n], q_images, q_cams, Cw, cfg)
        row["recall_difference"] = row["exact"]["recall@1"] - row["hnsw"]["recall@1"]
        # the full default localization with the HNSW index
        sub = HybridRetrieval.from_parts(HybridConfig(index="hnsw"), D[:n], feats_all[:n], index=hnsw)
        th = []
        for im in q_images[:50]:
            ts = time.perf_counter()
            sub.rank(im)
            th.append((time.perf_counter() - ts) * 1000)
        row["hybrid_ms_per_query_median"] = float(np.median(th))
        # the sequence matcher on the similarities to every view, after 20 frames (a full sequence)
        matcher, ts_seq = SequenceMatcher(n), []
        for k in range(40):
            ts = time.perf_counter()
            matcher.update(D[:n] @ D[k % n])
            ts_seq.append((time.perf_counter() - ts) * 1000)
        row["sequence_ms_per_frame_median"] = float(np.median(ts_seq[20:]))
        # HNSW keeps the float32 vector and about 2 M neighbour ids (int32) per node at level 0
        row["hnsw_index_bytes_per_view"] = int(D.shape[1] * 4 + 2 * 32 * 4)
        results[str(n)] = row
        say(f"{n} views: exact {row['exact']['ms_per_query_median']:.2f} ms recall {row['exact']['recall@1']:.3f}; "
            f"hnsw {row['hnsw']['ms_per_query_median']:.2f} ms (search {row['hnsw']['search_ms_median']:.2f}) "
            f"recall {row['hnsw']['recall@1']:.3f}; "
            f"hybrid {row['hybrid_ms_per_query_median']:.1f} ms; sequence {row['sequence_ms_per_frame_median']:.1f} ms")
    stores = {}
    if store_sizes:
        samples = []
        with SimWorld(*WORLDS[0]) as world:
            for pose in _sample_poses(Oracle(world), 20, rng):
                world.place_robot(pose, 0.0)
                samples.append(world.render("head"))
        with tempfile.TemporaryDirectory(prefix="visnav-bench-store-") as work:
            for n in sorted(store_sizes):
                stores[str(n)] = _store_scale(int(n), samples, Path(work), rng, plans, say)
    payload = {
        "sizes": results,
        "stores": stores,
        "bytes_per_view": {"png": sample_png, **sample_arrays, "total": sample_png + sum(sample_arrays.values())},
        "queries_per_size": queries,
        "worlds": [list(w) for w in WORLDS],
        "wall_time_s": time.perf_counter() - t0,
        "versions": versions(),
    }
    if json_path is not None:
        write_json(json_path, payload)
    return payload
