import signal
import subprocess
import sys
import textwrap
import time

import cv2
import numpy as np
import pytest
from skimage import data

from visnav.appearance.global_descriptor import GlobalDescriptorConfig, global_descriptor
from visnav.appearance.retrieval import HybridConfig
from visnav.errors import InvalidInputError, LocalizationError, NoPathError, StoreError
from visnav.geometry.camera import intrinsics_from_hfov
from visnav.localization import Localizer
from visnav.memory.experience import ExperienceConfig, VisualExperience
from visnav.memory.store import ImageDatabase
from visnav.planning import edge_between, view_path

K = intrinsics_from_hfov(320, 240, np.radians(60))
SOURCES = ("astronaut", "coffee", "chelsea", "rocket", "immunohistochemistry")


def _scene(name, dx=0, dy=0):
    img = getattr(data, name)()
    img = cv2.resize(img, (400, 300))
    return np.ascontiguousarray(img[30 + dy: 270 + dy, 40 + dx: 360 + dx])


def _build(path):
    exp = VisualExperience.create(path, K)
    ids = []
    for i, name in enumerate(SOURCES):
        for j, dx in enumerate((-25, 25)):
            ids.append(exp.add_view(_scene(name, dx), [i * 1.0, j * 0.3, 0.0], place=2 * i + j))
    for a, b in zip(ids[:-1], ids[1:]):
        exp.add_edge(a, b)
    return exp, ids


def test_localize_persist_and_reload(tmp_path):
    exp, ids = _build(tmp_path / "m.sqlite")
    exp.build_index()
    loc8r = Localizer(exp)
    for method in ("hybrid", "kpca", "pca", "orb", "sift"):
        for i, name in enumerate(SOURCES):
            loc = loc8r.localize(_scene(name, 20, 8), method)
            assert loc.view_id in ids[2 * i: 2 * i + 2], (method, name)
            assert 0.0 <= loc.similarity <= 1.0 or method in ("orb", "sift")
    before = [loc8r.localize(_scene(n, -20, 5)).view_id for n in SOURCES]
    img = _scene(SOURCES[0], -20, 5)  # a ranking the caller has is not retrieved again, and answers the same
    assert loc8r.localize(img, ranking=loc8r.rank(img)).view_id == before[0]
    kp_before = loc8r.model("kpca").transform(np.eye(225)[:3])
    exp.close()
    with VisualExperience.open(tmp_path / "m.sqlite", read_only=True) as again:
        assert again.view_ids == ids and again.graph.number_of_edges() == len(ids) - 1
        loc8r = Localizer(again)
        assert [loc8r.localize(_scene(n, -20, 5)).view_id for n in SOURCES] == before
        assert np.allclose(again.stored_model("kpca").transform(np.eye(225)[:3]), kp_before)
        assert view_path(again.graph, ids[0], ids[-1]) == ids
        e = edge_between(again.graph, ids[3], ids[2])
        assert np.allclose(e["rel_pose"], [0.0, -0.3, 0.0], atol=1e-9)


def test_a_memory_keeps_the_descriptor_grid_it_was_built_with(tmp_path):
    # memories built before the grid moved to 80 x 60 store their 160 x 120 grid; views added
    # after reopening must be described the same way, or the index would compare unlike vectors
    old = GlobalDescriptorConfig(size=(160, 120), step=16, sigma=1.6)
    assert old != GlobalDescriptorConfig() and old.dim == GlobalDescriptorConfig().dim
    cfg = ExperienceConfig(retrieval=HybridConfig(descriptor=old))
    stored_before_sigma = cfg.to_dict()
    del stored_before_sigma["retrieval"]["descriptor"]["sigma"]
    assert ExperienceConfig.from_dict(stored_before_sigma) == cfg  # such stores were built with SIFT's 1.6
    exp = VisualExperience.create(tmp_path / "m.sqlite", K, cfg)
    for i, name in enumerate(SOURCES[:3]):
        exp.add_view(_scene(name), [i * 1.0, 0.0, 0.0])
    exp.close()
    with VisualExperience.open(tmp_path / "m.sqlite") as again:
        assert again.config.retrieval.descriptor == old
        img = _scene(SOURCES[3])
        vid = again.add_view(img, [3.0, 0.0, 0.0])
    with ImageDatabase.open(tmp_path / "m.sqlite") as stored:
        g = stored.view_arrays(vid)["global"]
    assert np.allclose(g, global_descriptor(img, old)) and not np.allclose(g, global_descriptor(img))
    assert float(g @ global_descriptor(img)) > 0.99  # the new grid describes the scene as the old one did


def test_graph_paths_and_unreachable_goal(tmp_path):
    exp, ids = _build(tmp_path / "m.sqlite")
    exp.add_edge(ids[0], ids[4], length_m=0.5)  # a shortcut
    assert view_path(exp.graph, ids[0], ids[5]) == [ids[0], ids[4], ids[5]]
    lone = exp.add_view(_scene("coffee", 0, 10), [9.0, 9.0, 0.0], place=99)
    with pytest.raises(NoPathError, match=f"no path from view {ids[0]} to view {lone}"):
        view_path(exp.graph, ids[0], lone)
    assert exp.neighbours(ids[0]) == [ids[1], ids[4]]
    exp.close()


def test_bad_input(tmp_path):
    exp = VisualExperience.create(tmp_path / "e.sqlite", K)
    with pytest.raises(LocalizationError, match="empty"):
        Localizer(exp).localize(_scene("coffee"))
    with pytest.raises(InvalidInputError, match="320x240"):
        exp.add_view(_scene("coffee")[:100], [0, 0, 0])
    with pytest.raises(InvalidInputError, match="uint8"):
        exp.add_view(_scene("coffee").astype(np.float32), [0, 0, 0])
    with pytest.raises(InvalidInputError, match="unknown localization method"):
        exp.add_view(_scene("coffee"), [0, 0, 0]) and Localizer(exp).localize(_scene("coffee"), "sift-magic")
    assert len(exp) == 1
    exp.close()
    for bad in ({"floor_search_max": -1}, {"floor_cache_views": 0}, {"floor_consensus_m": -1.0}):
        with pytest.raises(InvalidInputError, match=next(iter(bad))):
            ExperienceConfig(**bad).validate()
    f = tmp_path / "notes.txt"
    f.write_text("not a store")
    with pytest.raises(StoreError, match="not a visnav memory store"):
        VisualExperience.open(f)
    assert f.read_text() == "not a store"


def test_other_schema_version_is_refused_untouched(tmp_path):
    exp, _ = _build(tmp_path / "m.sqlite")
    exp.close()
    import sqlite3

    c = sqlite3.connect(tmp_path / "m.sqlite")
    c.execute("UPDATE meta SET value='1' WHERE key='schema_version'")
    c.commit()
    c.close()
    raw = (tmp_path / "m.sqlite").read_bytes()
    with pytest.raises(StoreError, match="schema version 1"):
        VisualExperience.open(tmp_path / "m.sqlite")
    assert (tmp_path / "m.sqlite").read_bytes() == raw


def test_killed_during_updates_keeps_the_previous_content(tmp_path):
    path = tmp_path / "m.sqlite"
    exp, ids = _build(path)
    exp.close()
    script = textwrap.dedent(f"""
        import sys, numpy as np
        sys.path.insert(0, {str(__import__('pathlib').Path(__file__).parent)!r})
        from test_experience import _scene, SOURCES
        from visnav.memory.experience import VisualExperience
        exp = VisualExperience.open({str(path)!r})
        print("open", flush=True)
        i = 0
        while True:  # replace views and add views and edges until killed
            vid = exp.view_ids[i % len(exp.view_ids)]
            exp.replace_view(vid, _scene(SOURCES[i % 5], 10, i % 7))
            new = exp.add_view(_scene(SOURCES[(i + 1) % 5], -10, i % 5), [0.0, 0.0, 0.0], place=100 + i)
            exp.add_edge(vid, new)
            i += 1
    """)
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "open"
    time.sleep(1.5)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    with VisualExperience.open(path) as again:
        n = len(again)
        assert n >= len(ids)
        # every stored view has all its derived arrays, every edge joins stored views
        for vid in again.view_ids:
            assert set(again.db.view_arrays(vid)) == {"landmarks", "landmark_xy", "kp_xy", "kp_desc", "global"}
        for e in again.db.edges():
            assert e.a in again.view_ids and e.b in again.view_ids
        assert Localizer(again).localize(_scene("rocket", 0, 0)).view_id in again.view_ids
    with ImageDatabase.open(path) as db:
        assert len(db) == n


def test_registrations_that_place_the_query_elsewhere_are_dropped():
    """Registrations that put the query where the strongest one does (up to
    the stored poses' drift) stay; one that puts it 3 m away (a false match
    on a repeating floor) goes; the strongest decides, even against the sum
    of two weaker ones; a lone registration is kept as it is."""
    from visnav.geometry.pose import compose, inverse
    from visnav.localization import consistent_registrations

    query_M = np.array([1.0, 1.0, 0.3])
    cams = {1: np.array([1.5, 1.2, 0.0]), 2: np.array([0.2, 0.8, 2.0]), 3: np.array([2.0, 3.0, -1.0])}
    fixes = {v: (compose(inverse(query_M), c), n) for v, c, n in ((1, cams[1], 60), (2, cams[2], 30))}
    fixes[2] = (fixes[2][0] + np.array([0.3, -0.2, 0.0]), 30)  # the stored poses disagree a little (drift)
    wrong_M = np.array([4.0, 1.0, 0.3])
    fixes[3] = (compose(inverse(wrong_M), cams[3]), 50)
    assert set(consistent_registrations(fixes, cams, 1.2)) == {1, 2}
    assert set(consistent_registrations({**fixes, 3: (fixes[3][0], 80)}, cams, 1.2)) == {3}  # 80 against 60 + 30
    assert set(consistent_registrations(fixes, cams, 0.0)) == {1, 2, 3}  # consensus off
    assert consistent_registrations({3: fixes[3]}, cams, 1.2) == {3: fixes[3]}


def _sha(path):
    import hashlib

    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.mark.parametrize("read_only", [True, False])
def test_localizing_leaves_the_store_byte_identical(tmp_path, read_only):
    """Localizing reads: every method, the floor check, relative poses and a
    localizer that has to fit its models itself leave memory.sqlite as it was,
    whether the memory was opened read-only or for writing."""
    path = tmp_path / "m.sqlite"
    exp = VisualExperience.create(path, K, camera_height_m=0.5, camera_tilt_rad=np.radians(15), camera_forward_m=0.1)
    for i, name in enumerate(SOURCES):
        exp.add_view(_scene(name), [i * 1.0, 0.0, 0.0], place=i)
    exp.close()  # no index built: the localizer must fit models and words in memory only
    before = _sha(path)
    with VisualExperience.open(path, read_only=read_only) as again:
        loc8r = Localizer(again)
        for method in ("hybrid", "kpca", "pca", "orb", "sift"):
            assert loc8r.localize(_scene("chelsea", 10, 5), method).view_id == again.view_ids[2], method
        rel = loc8r.relative_pose(again.view_ids[1], _scene("coffee", 8, 4))
        assert rel.fit.inliers.sum() >= 8
        assert again.stored_model("kpca") is None and again.db.model("vocabulary") is None
    assert _sha(path) == before
    assert not (tmp_path / "m.sqlite-wal").exists() or (tmp_path / "m.sqlite-wal").stat().st_size == 0


def test_a_read_only_memory_refuses_writes_and_build_index_stores_the_models(tmp_path):
    exp, ids = _build(tmp_path / "m.sqlite")
    exp.close()
    before = _sha(tmp_path / "m.sqlite")
    with VisualExperience.open(tmp_path / "m.sqlite", read_only=True) as ro:
        with pytest.raises(StoreError, match="read-only"):
            ro.add_view(_scene("coffee"), [0, 0, 0])
        with pytest.raises(StoreError, match="read-only"):
            ro.build_index()
        ro.add_edge(ids[0], ids[5], persist=False)  # a graph edge for this session only
        assert ro.graph.number_of_edges() == len(ids)
    assert _sha(tmp_path / "m.sqlite") == before
    with VisualExperience.open(tmp_path / "m.sqlite") as rw:
        built = rw.build_index()
        assert built["models"] == ["kpca", "pca"] and built["vocabulary_words"] > 0 and built["views"] == len(ids)
    with VisualExperience.open(tmp_path / "m.sqlite", read_only=True) as ro:
        loc8r = Localizer(ro)
        assert loc8r.model("kpca") is ro.stored_model("kpca")  # the stored model, not a new fit
        assert loc8r.learned_vocabulary()[1] == len(ids)


def _as_schema_2(path):
    """Make a store written by this visnav what schema 2 wrote: the same
    tables without ``view_stats``, and version 2 in its meta table."""
    import sqlite3

    c = sqlite3.connect(path)
    c.execute("DROP TABLE view_stats")
    c.execute("UPDATE meta SET value='2' WHERE key='schema_version'")
    c.commit()
    c.close()


def test_a_schema_2_store_is_read_as_it_is_read_only_and_migrated_when_opened_for_writing(tmp_path):
    exp, ids = _build(tmp_path / "m.sqlite")
    exp.build_index()
    before = [Localizer(exp).localize(_scene(n, -20, 5)).view_id for n in SOURCES]
    exp.close()
    _as_schema_2(tmp_path / "m.sqlite")
    sha = _sha(tmp_path / "m.sqlite")
    with VisualExperience.open(tmp_path / "m.sqlite", read_only=True) as old:
        assert old.db.schema_version == 2 and old.view_ids == ids
        assert all(s == {"retrieved": 0, "confirmed": 0, "failed": 0, "last_used": 0.0, "origin": "explored"}
                   for s in old.view_stats().values())
        assert [Localizer(old).localize(_scene(n, -20, 5)).view_id for n in SOURCES] == before
        assert old.db.check()["schema_version"] == 2
    assert _sha(tmp_path / "m.sqlite") == sha  # read-only: not migrated, not touched
    with VisualExperience.open(tmp_path / "m.sqlite") as exp:
        assert exp.db.schema_version == 3
        exp.db.update_view_stats({ids[0]: {"retrieved": 2, "confirmed": 1, "last_used": 5.0}},
                                 origin={ids[1]: "learnt"})
        exp.db.update_view_stats({ids[0]: {"retrieved": 1, "failed": 1, "last_used": 3.0}})
    with VisualExperience.open(tmp_path / "m.sqlite", read_only=True) as again:
        st = again.view_stats()
        assert again.db.check()["schema_version"] == 3 and again.view_ids == ids
        assert st[ids[0]] == {"retrieved": 3, "confirmed": 1, "failed": 1, "last_used": 5.0, "origin": "explored"}
        assert st[ids[1]]["origin"] == "learnt" and st[ids[2]]["retrieved"] == 0
        assert [Localizer(again).localize(_scene(n, -20, 5)).view_id for n in SOURCES] == before


def test_view_statistics_refuse_bad_input_and_change_nothing(tmp_path):
    exp, ids = _build(tmp_path / "m.sqlite")
    for counts, origin in (({10**6: {"retrieved": 1}}, None), ({ids[0]: {"retrieved": -1}}, None),
                           ({ids[0]: {"liked": 1}}, None), ({}, {ids[0]: "dreamt"})):
        with pytest.raises(InvalidInputError):
            exp.db.update_view_stats(counts, origin=origin)
    assert all(s["retrieved"] == 0 and s["origin"] == "explored" for s in exp.view_stats().values())
    exp.close()


def test_removing_a_view_keeps_the_paths_through_it(tmp_path):
    """A view in the middle of the chain goes: its two neighbours are joined
    by a bridging edge whose relative pose is the composition of the two
    edges it replaces, the planner still finds the way, the localizer no
    longer answers the removed view, and all of it persists."""
    exp, ids = _build(tmp_path / "m.sqlite")
    loc8r = Localizer(exp)
    assert loc8r.localize(_scene(SOURCES[2], 25)).view_id == ids[5]
    a, v, b = ids[4], ids[5], ids[6]
    through = (edge_between(exp.graph, a, v)["length_m"] + edge_between(exp.graph, v, b)["length_m"])
    exp_pose_v = exp.odometry_pose(v)
    new = exp.remove_view(v)
    assert len(new) == 1 and v not in exp.view_ids and v not in exp.graph
    e = edge_between(exp.graph, a, b)
    assert e["kind"] == "bridged" and e["length_m"] == pytest.approx(through) and e["info"]["bridged_over"] == v
    assert e["info"]["via"] == [list(map(float, np.asarray(exp_pose_v)[:2]))]  # the route passes where v was
    rel = e["rel_pose"] if e["a"] == a else -np.asarray(e["rel_pose"])  # a straight chain: no rotation
    assert np.allclose(rel, np.asarray(exp.info(b)["odom_pose"]) - np.asarray(exp.info(a)["odom_pose"]), atol=1e-9)
    assert view_path(exp.graph, ids[0], ids[-1]) == [i for i in ids if i != v]
    assert loc8r.localize(_scene(SOURCES[2], 25)).view_id == ids[4]  # the other view of that place
    with pytest.raises(InvalidInputError):
        exp.remove_view(v)
    exp.close()
    with VisualExperience.open(tmp_path / "m.sqlite", read_only=True) as again:
        assert v not in again.view_ids and view_path(again.graph, ids[0], ids[-1]) == [i for i in ids if i != v]
        assert again.db.check()["view_stats"] == 0


def test_a_reopened_memory_has_the_graphs_it_was_built_with_edge_for_edge_and_in_order(tmp_path):
    """Opening builds the graphs in bulk: the same edges, data, parallel edges
    and adjacency order as adding the edges one by one (Dijkstra's ties
    depend on that order), and each view's local arrays read when first used."""
    exp, ids = _build(tmp_path / "m.sqlite")
    exp.add_edge(ids[3], ids[2], length_m=0.2, time_s=9.0)  # a parallel edge, the other way, shorter but slower
    exp.add_edge(ids[0], ids[5], length_m=4.0, time_s=1.0)
    exp.add_edge(ids[5], ids[0], length_m=3.0, time_s=2.0)

    def shape(g):
        return [(u, [(v, sorted((k, d.get("length_m"), d.get("time_s"), d.get("a"), d.get("b"), d.get("kind"))
                                for k, d in (nbrs.items() if isinstance(g, type(exp.graph)) else [(0, nbrs)])))
                     for v, nbrs in adj.items()]) for u, adj in g.adjacency()]

    built, routing = shape(exp.graph), shape(exp.graph.graph["routing"])
    feats = {v: exp.features(v).descriptors.copy() for v in ids}
    exp.close()
    with VisualExperience.open(tmp_path / "m.sqlite", read_only=True) as again:
        assert shape(again.graph) == built
        assert shape(again.graph.graph["routing"]) == routing
        # the routing edge: the least length of the two parallel edges, and the least time
        assert again.graph.graph["routing"][ids[2]][ids[3]] == pytest.approx({"length_m": 0.2, "time_s": 1.5})
        assert all(np.array_equal(again.features(v).descriptors, feats[v]) for v in ids)


def test_a_store_from_before_the_evidence_gate_re_ranks_every_query_as_it_did():
    """The retrieval settings are the store's: one written before re-ranking
    was gated (its settings lack the gate) keeps re-ranking every query; a new
    one gets the gate, and both read back as written."""
    new = ExperienceConfig()
    assert new.retrieval.rerank_min_inliers > 0
    before = new.to_dict()
    del before["retrieval"]["rerank_min_inliers"]
    assert ExperienceConfig.from_dict(before).retrieval.rerank_min_inliers == 0
    assert ExperienceConfig.from_dict(new.to_dict()) == new
