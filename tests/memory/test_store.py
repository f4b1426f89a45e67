import os
import signal
import sqlite3
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from visnav.errors import InvalidInputError, StoreError
from visnav.geometry.camera import intrinsics_from_hfov
from visnav.memory.store import ImageDatabase, array_from_bytes, array_to_bytes

K = intrinsics_from_hfov(32, 24, 1.0)


def _view(i, rng):
    return {"image": rng.integers(0, 256, (24, 32, 3), dtype=np.uint8), "odom_pose": [i * 0.5, 0.1 * i, 0.2],
            "pan_rad": 0.0, "tilt_rad": 0.26, "timestamp_s": float(i), "place": i, "facing": "front"}


def test_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    views = [_view(i, rng) for i in range(5)]
    with ImageDatabase.create(tmp_path / "m.sqlite", intrinsics=K, metadata={"layout": "x"}) as db:
        ids = db.add_views(views)
    with ImageDatabase.open(tmp_path / "m.sqlite") as db:
        assert len(db) == 5 and db.intrinsics == K and db.metadata == {"layout": "x"}
        for vid, v in zip(ids, views):
            got = db.view(vid)
            assert np.array_equal(got.image, v["image"])
            assert np.allclose(got.odom_pose, v["odom_pose"])
        assert db.poses().shape == (5, 3)


def test_corrected_poses_keep_the_odometry_and_land_together(tmp_path):
    """set_poses replaces poses in one transaction and keeps each view's
    first (odometry) pose; a bad pose anywhere in the batch changes nothing."""
    rng = np.random.default_rng(1)
    with ImageDatabase.create(tmp_path / "m.sqlite", intrinsics=K) as db:
        ids = db.add_views([_view(i, rng) for i in range(3)])
        assert db.poses_source == "odometry"
        db.set_poses({ids[0]: [9.0, 8.0, 0.1], ids[2]: [7.0, 6.0, -0.1]}, source="loop closure")
        db.set_poses({ids[0]: [9.5, 8.0, 0.1]}, source="loop closure")  # a second correction
        with pytest.raises(InvalidInputError):
            db.set_poses({ids[1]: [1.0, 1.0, 1.0], ids[2]: [np.nan, 0.0, 0.0]})
    with ImageDatabase.open(tmp_path / "m.sqlite") as db:
        assert db.poses_source == "loop closure"
        assert np.allclose(db.view(ids[0]).odom_pose, [9.5, 8.0, 0.1])
        assert np.allclose(db.view(ids[1]).odom_pose, [0.5, 0.1, 0.2])  # untouched by the refused batch
        assert np.allclose(db.view(ids[2]).odom_pose, [7.0, 6.0, -0.1])
        odo = db.arrays_named("odometry_pose")
        assert set(odo) == {ids[0], ids[2]} and np.allclose(odo[ids[0]], [0.0, 0.0, 0.2])


def test_arrays_never_unpickle():
    a = np.arange(6.0).reshape(2, 3)
    assert np.array_equal(array_from_bytes(array_to_bytes(a)), a)
    with pytest.raises(InvalidInputError):
        array_to_bytes(np.array([{"a": 1}], dtype=object))
    import io

    # a .npy file that declares an object array (its payload would be a pickle)
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": "|O", "fortran_order": False, "shape": (1,)})
    buf.write(b"not a pickle, and never unpickled")
    with pytest.raises(StoreError):
        array_from_bytes(buf.getvalue())


def test_bad_views_are_rejected_and_nothing_is_written(tmp_path):
    rng = np.random.default_rng(0)
    with ImageDatabase.create(tmp_path / "m.sqlite", intrinsics=K) as db:
        db.add_views([_view(0, rng)])
        bad = _view(1, rng)
        bad["image"] = bad["image"][:, :, 0]
        with pytest.raises(InvalidInputError, match="uint8"):
            db.add_views([_view(2, rng), bad])
        bad2 = _view(3, rng)
        bad2["image"] = bad2["image"].astype(np.float32)
        with pytest.raises(InvalidInputError):
            db.add_views([bad2])
        assert len(db) == 1


def test_not_a_store_is_refused_and_untouched(tmp_path):
    f = tmp_path / "notes.txt"
    f.write_text("hello")
    with pytest.raises(StoreError, match="not a visnav memory store"):
        ImageDatabase.open(f)
    with pytest.raises(StoreError):
        ImageDatabase.create(f, intrinsics=K, overwrite=True)
    assert f.read_text() == "hello"
    other = tmp_path / "other.sqlite"
    sqlite3.connect(other).execute("CREATE TABLE t(x)").connection.commit()
    with pytest.raises(StoreError, match="not a visnav memory store"):
        ImageDatabase.open(other)
    with pytest.raises(StoreError, match="no memory store"):
        ImageDatabase.open(tmp_path / "missing.sqlite")
    with pytest.raises(StoreError, match="already exists"):
        ImageDatabase.create(f, intrinsics=K)


def test_other_schema_version_is_refused(tmp_path):
    p = tmp_path / "m.sqlite"
    ImageDatabase.create(p, intrinsics=K).close()
    conn = sqlite3.connect(p)
    conn.execute("UPDATE meta SET value='99' WHERE key='schema_version'")
    conn.commit()
    conn.close()
    before = p.read_bytes()
    with pytest.raises(StoreError, match="schema version 99"):
        ImageDatabase.open(p)
    assert p.read_bytes() == before


def test_corrupt_file_is_refused(tmp_path):
    p = tmp_path / "m.sqlite"
    with ImageDatabase.create(p, intrinsics=K) as db:
        db.add_views([_view(i, np.random.default_rng(i)) for i in range(20)])
    data = bytearray(p.read_bytes())
    data[200:4000] = b"\xff" * 3800
    p.write_bytes(bytes(data))
    with pytest.raises(StoreError):
        ImageDatabase.open(p)


@pytest.mark.parametrize("table", ["views", "view_arrays", "edges"])
def test_a_damaged_page_of_a_table_a_memory_loads_is_a_store_error_on_opening(tmp_path, table):
    """Opening does not run SQLite's whole-file check, but it reads every row
    of these tables: a page of theirs overwritten is a StoreError, and the
    file is left as it was."""
    import hashlib

    from visnav.memory.experience import VisualExperience

    p = tmp_path / "m.sqlite"
    rng = np.random.default_rng(0)
    with VisualExperience.create(p, intrinsics_from_hfov(320, 240, 1.0)) as exp:
        ids = [exp.add_view(rng.integers(0, 255, (240, 320, 3), dtype=np.uint8), [0.5 * i, 0.0, 0.0], place=i)
               for i in range(3)]
        exp.add_edge(ids[0], ids[1])
    con = sqlite3.connect(p)
    page_size = con.execute("PRAGMA page_size").fetchone()[0]
    root = con.execute("SELECT rootpage FROM sqlite_master WHERE type='table' AND name=?", (table,)).fetchone()[0]
    con.close()
    data = bytearray(p.read_bytes())
    data[(root - 1) * page_size:root * page_size] = b"\xa5" * page_size
    p.write_bytes(bytes(data))
    before = hashlib.sha256(p.read_bytes()).hexdigest()
    with pytest.raises(StoreError, match="is corrupt"):
        VisualExperience.open(p, read_only=True)
    assert hashlib.sha256(p.read_bytes()).hexdigest() == before


def test_killed_writer_leaves_previous_content(tmp_path):
    """A process killed (SIGKILL) while adding views in batches of 7: the store
    opens afterwards and holds whole batches only."""
    p = tmp_path / "m.sqlite"
    with ImageDatabase.create(p, intrinsics=K) as db:
        db.add_views([_view(0, np.random.default_rng(0))])
    script = textwrap.dedent(f"""
        import numpy as np, sys
        from visnav.geometry.camera import CameraIntrinsics
        from visnav.memory.store import ImageDatabase
        db = ImageDatabase.open({str(p)!r})
        rng = np.random.default_rng(1)
        k = 0
        while True:
            batch = [{{"image": rng.integers(0, 256, (24, 32, 3), dtype=np.uint8), "odom_pose": [k, 0, 0],
                      "pan_rad": 0.0, "tilt_rad": 0.0, "timestamp_s": 0.0, "place": k, "facing": "rear"}}
                     for _ in range(7)]
            db.add_views(batch)
            k += 1
            if k == 3:
                print("ready", flush=True)
    """)
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "ready"
    time.sleep(0.3)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    with ImageDatabase.open(p) as db:
        n = len(db)
        assert n >= 1 + 3 * 7 and (n - 1) % 7 == 0
        for v in db.views():
            assert v.image.shape == (24, 32, 3)


def test_a_reader_is_not_blocked_by_a_writer_and_a_second_writer_gets_store_error(tmp_path, monkeypatch):
    from visnav.memory import store

    path = tmp_path / "m.sqlite"
    with ImageDatabase.create(path, intrinsics=K) as db:
        db.add_views([_view(0, np.random.default_rng(0))])
    writer = sqlite3.connect(path, isolation_level=None)
    writer.execute("BEGIN IMMEDIATE")  # another process in the middle of a write
    writer.execute("UPDATE views SET place = 7")
    try:
        with ImageDatabase.open(path, read_only=True) as reader:
            assert len(reader) == 1 and reader.view(reader.view_ids()[0]).place == 0  # the committed state only
        monkeypatch.setattr(store, "BUSY_TIMEOUT_S", 0.2)
        with ImageDatabase.open(path) as second:
            with pytest.raises(StoreError, match="being written by another process"):
                second.add_views([_view(1, np.random.default_rng(1))])
    finally:
        writer.execute("COMMIT")
        writer.close()
    with ImageDatabase.open(path) as again:
        assert len(again) == 1 and again.view(again.view_ids()[0]).place == 7


def test_a_cleanly_closed_store_is_one_file_that_can_be_copied(tmp_path):
    import shutil

    path = tmp_path / "m.sqlite"
    with ImageDatabase.create(path, intrinsics=K) as db:
        db.add_views([_view(i, np.random.default_rng(i)) for i in range(3)])
    wal = tmp_path / "m.sqlite-wal"
    assert not wal.exists() or wal.stat().st_size == 0
    shutil.copy(path, tmp_path / "copy.sqlite")
    with ImageDatabase.open(tmp_path / "copy.sqlite") as copy:
        assert len(copy) == 3 and copy.check()["views"] == 3


def test_a_reader_in_one_process_sees_only_whole_updates_while_another_process_writes(tmp_path):
    """Another process adds 30 batches of 4 views (one transaction each,
    every view of a batch with the batch's place number) while this one
    opens the store read-only again and again: both finish, and every
    reading shows whole batches only, with every image decoding."""
    path = tmp_path / "m.sqlite"
    with ImageDatabase.create(path, intrinsics=K) as db:
        db.add_views([{**_view(0, np.random.default_rng(0)), "place": 0} for _ in range(4)])
    writer = subprocess.Popen([sys.executable, "-c", textwrap.dedent(f"""
        import time
        import numpy as np
        from visnav.geometry.camera import intrinsics_from_hfov
        from visnav.memory.store import ImageDatabase
        rng = np.random.default_rng(1)
        with ImageDatabase.open({str(path)!r}) as db:
            for batch in range(1, 31):
                db.add_views([{{"image": rng.integers(0, 256, (24, 32, 3), dtype=np.uint8),
                               "odom_pose": [0.0, 0.0, 0.0], "pan_rad": 0.0, "tilt_rad": 0.26,
                               "timestamp_s": float(batch), "place": batch, "facing": "front"}} for _ in range(4)])
                time.sleep(0.03)  # the reader gets its turns in the middle of the writing
        """)])
    readings = []
    try:
        while writer.poll() is None or not readings:
            with ImageDatabase.open(path, read_only=True) as reader:
                places = [v.place for v in reader.views()]  # every image decodes
            readings.append(len(places))
            assert len(places) % 4 == 0
            assert all(places.count(p) == 4 for p in set(places)), "a batch seen half written"
    finally:
        writer.wait(timeout=60)
    assert writer.returncode == 0
    assert any(4 < n < 124 for n in readings), "no reading fell between the writer's first and last update"
    with ImageDatabase.open(path, read_only=True) as db:
        assert len(db) == 124 and db.check()["views"] == 124


def test_an_image_that_is_no_png_or_of_another_size_is_refused_on_opening(tmp_path):
    """Opening reads each image's PNG header (not the whole image): bytes that
    are no PNG, or a PNG of another size than the store's camera, are a
    StoreError naming the view, and the file is left as it was."""
    import hashlib

    from visnav.memory.store import encode_png

    rng = np.random.default_rng(3)
    with ImageDatabase.create(tmp_path / "m.sqlite", intrinsics=K) as db:
        db.add_views([_view(i, rng) for i in range(3)])
    for name, blob in (("junk", b"\x00\xff\x00" * 20), ("big", encode_png(np.zeros((48, 64, 3), np.uint8)))):
        path = tmp_path / f"{name}.sqlite"
        path.write_bytes((tmp_path / "m.sqlite").read_bytes())
        con = sqlite3.connect(path)
        con.execute("UPDATE views SET image_png=? WHERE id=2", (blob,))
        con.commit()
        con.close()
        sha = hashlib.sha256(path.read_bytes()).hexdigest()
        with pytest.raises(StoreError, match="view 2's image"):
            ImageDatabase.open(path, read_only=True)
        assert hashlib.sha256(path.read_bytes()).hexdigest() == sha
