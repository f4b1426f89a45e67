"""Stores that are valid SQLite but wrong inside: opening them gives StoreError or a usable memory, never
another exception, and never changes the file."""

import hashlib
import shutil
import sqlite3

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from skimage import data

from visnav.errors import StoreError
from visnav.geometry.camera import intrinsics_from_hfov
from visnav.memory.experience import VisualExperience

K = intrinsics_from_hfov(320, 240, np.radians(60))


@pytest.fixture(scope="module")
def good_store(tmp_path_factory):
    path = tmp_path_factory.mktemp("fuzz") / "m.sqlite"
    exp = VisualExperience.create(path, K, camera_height_m=0.5, camera_tilt_rad=0.26, camera_forward_m=0.1)
    ids = [exp.add_view(np.ascontiguousarray(cv2.resize(getattr(data, n)(), (320, 240))), [i, 0.0, 0.0], place=i)
           for i, n in enumerate(("astronaut", "coffee", "chelsea"))]
    exp.add_edge(ids[0], ids[1])
    exp.build_index()
    exp.close()
    return path


VALUES = st.one_of(st.none(), st.integers(-10**6, 10**6), st.floats(allow_nan=True, allow_infinity=True),
                   st.text(max_size=30), st.binary(max_size=40),
                   st.sampled_from(["{}", "[]", "null", '{"width": "wide"}', '{"experience": 3}', "not json",
                                    '{"fx": 1}', '{"experience": {"method": 7}}']))
TARGETS = st.sampled_from([
    ("meta", "value", "key='intrinsics'"), ("meta", "value", "key='metadata'"), ("meta", "value", "key='config'"),
    ("views", "x", "id=1"), ("views", "theta", "id=2"), ("views", "place", "id=1"), ("views", "facing", "id=3"),
    ("views", "image_png", "id=2"), ("edges", "dx", "id=1"), ("edges", "info", "id=1"), ("edges", "kind", "id=1"),
    ("view_arrays", "data", "view_id=1 AND name='global'"), ("view_arrays", "data", "view_id=2 AND name='kp_xy'"),
    ("models", "params", "name='kpca'"), ("model_arrays", "data", "model='vocabulary'"),
])


def _sha(p):
    return hashlib.sha256(p.read_bytes()).hexdigest()


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(target=TARGETS, value=VALUES)
def test_a_store_with_a_wrong_value_opens_cleanly_or_is_refused_with_store_error(good_store, tmp_path, target, value):
    path = tmp_path / f"m{abs(hash((target, repr(value)))) % 10**9}.sqlite"
    shutil.copy(good_store, path)
    table, column, where = target
    con = sqlite3.connect(path)
    try:
        con.execute(f"UPDATE {table} SET {column}=? WHERE {where}", (value,))
        con.commit()
    except sqlite3.IntegrityError:  # NOT NULL and the like: SQLite itself keeps that value out
        return
    finally:
        con.close()
    before = _sha(path)
    try:
        with VisualExperience.open(path, read_only=True) as exp:
            assert len(exp) == 3
            for v in exp.view_ids:  # the local arrays are read when first used: StoreError then, or arrays
                assert exp.features(v).xy.shape[1:] == (2,) and exp.landmarks(v).ndim == 2
    except StoreError:
        pass
    assert _sha(path) == before


def test_a_store_missing_its_intrinsics_is_refused_by_name(good_store, tmp_path):
    path = tmp_path / "m.sqlite"
    shutil.copy(good_store, path)
    con = sqlite3.connect(path)
    con.execute("DELETE FROM meta WHERE key='intrinsics'")
    con.commit()
    con.close()
    with pytest.raises(StoreError, match="no 'intrinsics'"):
        VisualExperience.open(path)


@pytest.mark.parametrize("table, column, where, value, says", [
    ("views", "x", "id=2", "left", "view 2 has a x of type text"),
    ("views", "place", "id=1", 1.5, "view 1 has a place of type real"),
    ("views", "theta", "id=3", 1e300, "view 3 has a theta of type real or out of range"),
    ("views", "facing", "id=3", "up", "view 3 faces 'up'"),
    ("views", "image_png", "id=2", b"GIF89a" + bytes(30), "view 2's image is not a PNG"),
    ("views", "image_png", "id=1", b"\x89PNG", "view 1's image is not a PNG"),
    ("edges", "dx", "id=1", "far", "edge 1 has a dx of type text"),
])
def test_a_wrong_column_is_named_with_its_view_or_edge(good_store, tmp_path, table, column, where, value, says):
    """All of a table's columns are checked in one scan; the message still names the first wrong one."""
    path = tmp_path / "m.sqlite"
    shutil.copy(good_store, path)
    con = sqlite3.connect(path)
    con.execute(f"UPDATE {table} SET {column}=? WHERE {where}", (value,))
    con.commit()
    con.close()
    with pytest.raises(StoreError, match=says.replace("(", r"\(")):
        VisualExperience.open(path, read_only=True)


def _copy_changed(store, path, *statements):
    """A copy of ``store`` at ``path`` with the SQL ``statements`` run on it."""
    shutil.copy(store, path)
    con = sqlite3.connect(path)
    for sql in statements:
        con.execute(sql)
    con.commit()
    con.close()
    return path


def test_a_view_lacking_one_of_its_arrays_is_refused_on_opening_and_a_bad_one_when_first_used(good_store, tmp_path):
    lacking = _copy_changed(good_store, tmp_path / "lacking.sqlite",
                            "DELETE FROM view_arrays WHERE view_id=2 AND name='kp_desc'")
    before = _sha(lacking)
    with pytest.raises(StoreError, match="view 2 lacks its derived arrays kp_desc"):
        VisualExperience.open(lacking, read_only=True)
    assert _sha(lacking) == before
    bad = _copy_changed(good_store, tmp_path / "bad.sqlite",  # landmark positions of another length than the landmarks
                        "UPDATE view_arrays SET data=(SELECT data FROM view_arrays WHERE view_id=1 AND name='kp_xy') "
                        "WHERE view_id=3 AND name='landmark_xy'")
    before = _sha(bad)
    with VisualExperience.open(bad, read_only=True) as exp:
        assert len(exp.features(1)) > 0
        with pytest.raises(StoreError, match="view 3: its arrays disagree in shape"):
            exp.landmarks(3)
    assert _sha(bad) == before


def test_a_store_without_the_views_index_is_read_as_it_is_and_gains_the_index_when_opened_for_writing(good_store,
                                                                                                    tmp_path):
    path = _copy_changed(good_store, tmp_path / "old.sqlite", "DROP INDEX views_rows")
    before = _sha(path)
    with VisualExperience.open(path, read_only=True) as exp:
        poses = {v: exp.info(v)["odom_pose"].tolist() for v in exp.view_ids}
    assert _sha(path) == before
    with VisualExperience.open(path) as exp:
        assert {v: exp.info(v)["odom_pose"].tolist() for v in exp.view_ids} == poses
    con = sqlite3.connect(path)
    assert con.execute("SELECT 1 FROM sqlite_master WHERE name='views_rows'").fetchone() is not None
    con.close()
