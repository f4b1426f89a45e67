"""The image database of Sect. 2.2.1 in an embedded SQLite file.

The database holds reference images ``I_k`` with the poses ``P_k = (x, y,
theta)`` at which they were taken, in the odometry frame F of the robot's
initial pose, plus the head angles and the camera's intrinsics. Schema 2
adds what the visual experience derives from them: named arrays per view
(landmark patches, feature points and descriptors, the whole-image
descriptor), the edges of the topological graph, appearance models as named
arrays with JSON parameters, and the configuration they were made with.
Schema 3 adds what online learning keeps per view (``view_stats``: how often
it was retrieved, confirmed and contradicted, when it was last used, and
whether exploration or learning stored it). A schema-2 store opened for
writing is migrated in one transaction (it gains the table; nothing else
changes); opened read-only it is read as it is, with every view's counts
zero.

Safety rules (DESIGN.md): images are PNG bytes, arrays ``.npy`` bytes read
with ``allow_pickle=False``; every change is one transaction, so a crash in
the middle of a write leaves the previous content; a file that is not a
visnav store, is corrupt or has another schema version raises
:class:`~visnav.errors.StoreError` and is never written to.

Opening reads every row of the views and edges tables and the arrays a
memory loads at once (the whole-image descriptors), which walks their
pages, so a damaged page there is a StoreError at opening; a view's other
arrays (landmarks, local features) and its image are read when first used,
and damage there is a StoreError then. The views' columns other than the
image are read through an index of their own (``views_rows``), which a
store written before it gains when opened for writing. SQLite's whole-file
check (``PRAGMA quick_check``) is not run at opening, since it reads every
byte of the file again (0.5 s for a store of 5000 views, 1.2 GB).
:meth:`ImageDatabase.check` runs the full ``integrity_check`` and decodes
every image.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import sqlite3
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import cv2
import numpy as np

from visnav.errors import InvalidInputError, StoreError
from visnav.geometry.camera import CameraIntrinsics

__all__ = ["SCHEMA_VERSION", "MIGRATES_FROM", "VIEW_COUNTERS", "VIEW_ORIGINS", "StoredView", "StoredEdge", "ImageDatabase", "encode_png", "decode_png", "array_to_bytes", "array_from_bytes"]

SCHEMA_VERSION = 3
#: the earlier versions this visnav opens (and migrates when opened for writing)
MIGRATES_FROM = (2,)
APPLICATION = "visnav-memory"
#: how long (s) a write waits for another process's write to finish before it gives up with StoreError
#: (readers never wait: the store is in WAL mode)
BUSY_TIMEOUT_S = 10.0

_SCHEMA = """
CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE views (
    id INTEGER PRIMARY KEY,
    image_png BLOB NOT NULL,
    x REAL NOT NULL, y REAL NOT NULL, theta REAL NOT NULL,
    pan REAL NOT NULL, tilt REAL NOT NULL,
    timestamp REAL NOT NULL,
    place INTEGER NOT NULL,
    facing TEXT NOT NULL
);
CREATE INDEX views_place ON views(place);
CREATE INDEX views_rows ON views(id, x, y, theta, pan, tilt, timestamp, place, facing);
CREATE TABLE view_arrays (
    view_id INTEGER NOT NULL REFERENCES views(id) ON DELETE CASCADE,
    name TEXT NOT NULL,
    data BLOB NOT NULL,
    PRIMARY KEY (view_id, name)
);
CREATE TABLE edges (
    id INTEGER PRIMARY KEY,
    a INTEGER NOT NULL REFERENCES views(id) ON DELETE CASCADE,
    b INTEGER NOT NULL REFERENCES views(id) ON DELETE CASCADE,
    dx REAL NOT NULL, dy REAL NOT NULL, dtheta REAL NOT NULL,
    length_m REAL NOT NULL, time_s REAL NOT NULL,
    kind TEXT NOT NULL,
    info TEXT NOT NULL
);
CREATE INDEX edges_a ON edges(a);
CREATE INDEX edges_b ON edges(b);
CREATE TABLE models (name TEXT PRIMARY KEY, params TEXT NOT NULL);
CREATE TABLE view_stats (
    view_id INTEGER PRIMARY KEY REFERENCES views(id) ON DELETE CASCADE,
    retrieved INTEGER NOT NULL DEFAULT 0,
    confirmed INTEGER NOT NULL DEFAULT 0,
    failed INTEGER NOT NULL DEFAULT 0,
    last_used REAL NOT NULL DEFAULT 0,
    origin TEXT NOT NULL DEFAULT 'explored'
);
CREATE TABLE model_arrays (
    model TEXT NOT NULL REFERENCES models(name) ON DELETE CASCADE,
    key TEXT NOT NULL,
    data BLOB NOT NULL,
    PRIMARY KEY (model, key)
);
"""

#: what a schema-2 store lacks: the statements that make it a schema-3 one
_MIGRATE_2_TO_3 = [stmt for stmt in _SCHEMA.split(";") if "CREATE TABLE view_stats" in stmt]
#: the views' columns other than the image, in an index of their own: reading them then does not walk each image's
#: overflow pages (a store of 20 000 views: 0.04 s instead of 0.95). Stores written before it gain it when opened
#: for writing; opened read-only they are read as they are, by the table
_VIEWS_INDEX = next(stmt for stmt in _SCHEMA.split(";") if "views_rows" in stmt)

#: the counters of ``view_stats`` and the origins a view may have
VIEW_COUNTERS = ("retrieved", "confirmed", "failed")
VIEW_ORIGINS = ("explored", "learnt", "route")


def encode_png(image: np.ndarray) -> bytes:
    """PNG bytes of an RGB ``(H, W, 3)`` or grey ``(H, W)`` uint8 image."""
    img = np.asarray(image)
    if img.dtype != np.uint8 or img.ndim not in (2, 3) or (img.ndim == 3 and img.shape[2] != 3):
        raise InvalidInputError(f"expected a uint8 (H, W) or (H, W, 3) image, got {img.dtype} {img.shape}")
    ok, buf = cv2.imencode(".png", img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
    if not ok:  # pragma: no cover
        raise StoreError("could not encode image as PNG")
    return buf.tobytes()


def decode_png(data: bytes) -> np.ndarray:
    """Inverse of :func:`encode_png` (RGB for colour images); StoreError for
    anything that is not a PNG."""
    if not isinstance(data, (bytes, bytearray, memoryview)) or len(data) == 0:
        raise StoreError("stored image is not PNG bytes")
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise StoreError("stored image is not a valid PNG")
    return img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def array_to_bytes(a: np.ndarray) -> bytes:
    """``.npy`` bytes of a numeric array (no object arrays)."""
    arr = np.asarray(a)
    if arr.dtype.hasobject:
        raise InvalidInputError("object arrays cannot be stored")
    buf = io.BytesIO()
    np.save(buf, arr, allow_pickle=False)
    return buf.getvalue()


#: .npy headers already parsed: header bytes -> (its length, dtype, shape, Fortran order). A store holds
#: thousands of arrays of a few kinds, and parsing each header again (``ast.literal_eval``) was most of the
#: time a large memory took to open
_NPY_HEADERS: dict[bytes, tuple[int, np.dtype, tuple, bool]] = {}
_NPY_MAGIC = b"\x93NUMPY\x01\x00"  # format 1.0: a 2-byte header length follows
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def array_from_bytes(data: bytes, *, copy: bool = True) -> np.ndarray:
    """Inverse of :func:`array_to_bytes`; never unpickles. StoreError for
    anything that is not a plain ``.npy`` array. A header seen before is not
    parsed again (the data must then fill exactly the shape it names); such
    an array is, with ``copy=False``, a read-only view of ``data`` (no second
    allocation, which for a large memory's descriptors is most of their
    reading time)."""
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise StoreError(f"stored array is a {type(data).__name__}, not .npy bytes")
    raw = bytes(data)
    if raw[:8] == _NPY_MAGIC and len(raw) >= 10:
        end = 10 + int.from_bytes(raw[8:10], "little")
        known = _NPY_HEADERS.get(raw[:end])
        if known is not None:
            _, dtype, shape, fortran = known
            if len(raw) - end != dtype.itemsize * math.prod(shape):
                raise StoreError(f"stored array holds {len(raw) - end} bytes, not the {shape} {dtype} its header names")
            arr = np.frombuffer(raw, dtype, offset=end).reshape(shape, order="F" if fortran else "C")
            return arr.copy() if copy else arr
    try:
        arr = np.load(io.BytesIO(raw), allow_pickle=False)
    except (ValueError, OSError, EOFError) as exc:
        raise StoreError(f"stored array is not a plain .npy array: {exc}") from exc
    if raw[:8] == _NPY_MAGIC and not arr.dtype.hasobject and len(_NPY_HEADERS) < 4096:
        end = 10 + int.from_bytes(raw[8:10], "little")
        _NPY_HEADERS[raw[:end]] = (end, arr.dtype, arr.shape, bool(np.isfortran(arr) and arr.ndim > 1))
    return arr


@dataclass(frozen=True)
class StoredView:
    """One reference image and where it was taken.

    ``odom_pose`` is ``(x, y, theta)`` of the base in frame F (metres,
    radians): the odometry's pose when stored, the loop-closed one after
    :meth:`ImageDatabase.set_poses` (which keeps the odometry's as the view's
    ``odometry_pose`` array); ``place`` groups the views taken at one stop (front and rear);
    ``facing`` is ``"front"`` (pan 0), ``"rear"`` (pan pi) or ``"side"``
    (another pan of a look-around). ``image`` is None where the view was read
    without it (:meth:`ImageDatabase.views` with ``images=False``).
    """

    id: int
    image: np.ndarray | None
    odom_pose: np.ndarray
    pan_rad: float
    tilt_rad: float
    timestamp_s: float
    place: int
    facing: str


@dataclass(frozen=True)
class StoredEdge:
    """A traversable path from view ``a`` to view ``b``.

    ``rel_pose`` is ``(dx, dy, dtheta)``: the base pose at ``b`` in the base
    frame at ``a`` (metres, radians); ``length_m`` and ``time_s`` are its
    costs; ``kind`` says how it was made (``"drive"``, ``"turn"``, ...);
    ``info`` is free JSON (e.g. the number of homography inliers).
    """

    id: int
    a: int
    b: int
    rel_pose: np.ndarray
    length_m: float
    time_s: float
    kind: str
    info: dict


class ImageDatabase:
    """An open image database file. Use :meth:`create` or :meth:`open`.

    Every public write is one transaction; :meth:`transaction` groups several
    writes into one (all of them land, or none).
    """

    def __init__(self, conn: sqlite3.Connection, path: Path, *, read_only: bool = False):
        self._conn = conn
        self.path = path
        #: opened with ``read_only=True``: SQLite refuses every write, and so do the methods here
        self.read_only = read_only
        #: the schema of the file as opened (an older one only when opened read-only; see the module docs)
        self.schema_version = SCHEMA_VERSION
        self._depth = 0
        #: the views' rows (no images) as read and checked by :meth:`open`; dropped at the first write
        self._views_at_open: list[StoredView] | None = None
        self._edges_at_open: list[StoredEdge] | None = None  # the same for the edges
        conn.execute("PRAGMA foreign_keys=ON")

    @contextlib.contextmanager
    def transaction(self):
        """``with db.transaction(): ...`` commits at the end, rolls back on any error."""
        if self.read_only:
            raise StoreError(f"{self.path} was opened read-only; open it for writing to change it")
        if self._depth:
            self._depth += 1
            try:
                yield self
            finally:
                self._depth -= 1
            return
        try:
            self._conn.execute("BEGIN IMMEDIATE")
        except sqlite3.OperationalError as exc:  # another process holds the write lock beyond the busy timeout
            raise StoreError(f"{self.path} is being written by another process ({exc}); wait for it to finish, "
                             f"or work on a copy") from None
        self._views_at_open = self._edges_at_open = None
        self._depth = 1
        try:
            yield self
        except sqlite3.OperationalError as exc:
            self._depth = 0
            self._conn.execute("ROLLBACK")
            raise StoreError(f"could not write to {self.path}: {exc}") from None
        except BaseException:
            self._depth = 0
            self._conn.execute("ROLLBACK")
            raise
        self._depth = 0
        try:
            self._conn.execute("COMMIT")
        except sqlite3.Error as exc:
            self._conn.execute("ROLLBACK")
            raise StoreError(f"could not write to {self.path}: {exc}") from exc

    # ------------------------------------------------------------ open/create
    @classmethod
    def create(cls, path: str | os.PathLike, *, intrinsics: CameraIntrinsics, metadata: dict | None = None,
               overwrite: bool = False) -> "ImageDatabase":
        """Create a new store at ``path``.

        An existing file is replaced only with ``overwrite=True`` and only when
        it is itself a visnav store (never some other file).
        """
        p = Path(path)
        if p.exists():
            if not overwrite:
                raise StoreError(f"{p} already exists; pass overwrite=True to replace it")
            cls.open(p).close()  # raises StoreError unless it is one of ours
            p.unlink()
        p.parent.mkdir(parents=True, exist_ok=True)
        conn = sqlite3.connect(p, isolation_level=None, timeout=BUSY_TIMEOUT_S)
        try:
            conn.execute("PRAGMA journal_mode=WAL")
            conn.execute("BEGIN")
            for statement in _SCHEMA.split(";"):
                if statement.strip():
                    conn.execute(statement)
            meta = {
                "application": APPLICATION,
                "schema_version": str(SCHEMA_VERSION),
                "intrinsics": json.dumps(intrinsics.to_dict()),
                "metadata": json.dumps(metadata or {}),
            }
            conn.executemany("INSERT INTO meta(key, value) VALUES (?, ?)", meta.items())
            conn.execute("COMMIT")
        except sqlite3.Error as exc:
            conn.close()
            raise StoreError(f"could not create store {p}: {exc}") from exc
        return cls(conn, p)

    @classmethod
    def open(cls, path: str | os.PathLike, *, read_only: bool = False) -> "ImageDatabase":
        """Open an existing store; raises :class:`StoreError` for anything else.

        ``read_only``: SQLite's read-only mode; the store file's bytes stay as
        they are, whatever is done with the returned database."""
        p = Path(path)
        if not p.is_file():
            raise StoreError(f"no memory store at {p}")
        with open(p, "rb") as fh:
            if fh.read(16) != b"SQLite format 3\x00":
                raise StoreError(f"{p} is not a visnav memory store (not an SQLite file)")
        conn = sqlite3.connect(f"file:{p}?mode={'ro' if read_only else 'rw'}", uri=True, isolation_level=None,
                               timeout=BUSY_TIMEOUT_S)
        try:
            rows = dict(conn.execute("SELECT key, value FROM meta").fetchall())
        except sqlite3.DatabaseError as exc:
            conn.close()
            raise StoreError(f"{p} is not a visnav memory store ({exc})") from exc
        if rows.get("application") != APPLICATION:
            conn.close()
            raise StoreError(f"{p} is an SQLite file but not a visnav memory store")
        version = rows.get("schema_version")
        readable = [str(v) for v in (*MIGRATES_FROM, SCHEMA_VERSION)]
        if version not in readable:
            conn.close()
            raise StoreError(f"{p} has schema version {version}; this visnav reads versions {', '.join(readable)}")
        db = cls(conn, p, read_only=read_only)
        db.schema_version = int(version)
        try:
            db._validate(rows)
            if db.schema_version < SCHEMA_VERSION and not read_only:
                db._migrate()
            if not read_only and not db._has_index("views_rows"):
                with db.transaction():
                    db._conn.execute(_VIEWS_INDEX)
        except sqlite3.DatabaseError as exc:  # a damaged page met while reading: see the module docs
            conn.close()
            raise StoreError(f"{p} is corrupt: {' '.join(str(exc).split())[:300]}") from None
        except StoreError:
            conn.close()
            raise
        return db

    def _has_index(self, name: str) -> bool:
        return self._conn.execute("SELECT 1 FROM sqlite_master WHERE type='index' AND name=?", (name,)).fetchone() is not None

    def _migrate(self) -> None:
        """Bring a schema-2 store to schema 3 in one transaction (all of it, or nothing)."""
        with self.transaction():
            for stmt in _MIGRATE_2_TO_3:
                self._conn.execute(stmt)
            self._conn.execute("UPDATE meta SET value=? WHERE key='schema_version'", (str(SCHEMA_VERSION),))
        self.schema_version = SCHEMA_VERSION

    # columns of the rows a store holds, and the SQL types each may have
    _VIEW_COLUMNS = {"image_png": ("blob",), "x": ("real", "integer"), "y": ("real", "integer"),
                     "theta": ("real", "integer"), "pan": ("real", "integer"), "tilt": ("real", "integer"),
                     "timestamp": ("real", "integer"), "place": ("integer",), "facing": ("text",)}
    _EDGE_COLUMNS = {"a": ("integer",), "b": ("integer",), "dx": ("real", "integer"), "dy": ("real", "integer"),
                     "dtheta": ("real", "integer"), "length_m": ("real", "integer"), "time_s": ("real", "integer"),
                     "kind": ("text",), "info": ("text",)}

    def _first_bad_row(self, table: str, columns: dict, what: str) -> None:
        """StoreError naming the first row of ``table`` with a value of
        ``columns`` ({column: allowed SQL types}) of another type, or a real
        beyond 1e12 in size (the check runs in SQLite, over the index where
        one covers the columns)."""
        bad_of = [f"typeof({col}) NOT IN ({', '.join(repr(t) for t in types)}) "
                  f"OR (typeof({col}) = 'real' AND abs({col}) > 1e12)" for col, types in columns.items()]
        row = self._conn.execute(f"SELECT id, {', '.join(f'({c})' for c in bad_of)}, "
                                 f"{', '.join(f'typeof({col})' for col in columns)} "
                                 f"FROM {table} WHERE {' OR '.join(f'({c})' for c in bad_of)} LIMIT 1").fetchone()
        if row is not None:
            failed = next(k for k in range(len(bad_of)) if row[1 + k])
            col = list(columns)[failed]
            raise StoreError(f"{self.path}: {what} {row[0]} has a {col} of type {row[1 + len(bad_of) + failed]} "
                             f"or out of range (expected {' or '.join(columns[col])})")

    def _validate(self, meta: dict) -> None:
        """Check what :meth:`open` will hand out: the meta values (JSON of the
        right kinds, intrinsics of a real camera) and the types and ranges of
        every view's and edge's columns; StoreError naming the field."""
        where = self.path
        for key in ("intrinsics", "metadata"):
            if key not in meta:
                raise StoreError(f"{where} has no {key!r} in its meta table")
        for key in ("intrinsics", "metadata", "config"):
            if key in meta:
                try:
                    value = json.loads(meta[key])
                except (TypeError, ValueError) as exc:  # a JSONDecodeError or a UnicodeDecodeError of bytes
                    raise StoreError(f"{where}: meta {key!r} is not JSON ({exc})") from None
                if not isinstance(value, dict):
                    raise StoreError(f"{where}: meta {key!r} is not a JSON object")
        d = json.loads(meta["intrinsics"])
        try:
            self._intrinsics = CameraIntrinsics(**d)
            ok = all(isinstance(d[k], int) and not isinstance(d[k], bool) and 1 <= d[k] <= 100_000
                     for k in ("width", "height"))
            ok = ok and all(isinstance(d[k], (int, float)) and math.isfinite(d[k]) for k in ("fx", "fy", "cx", "cy"))
            ok = ok and d["fx"] > 0 and d["fy"] > 0
        except TypeError as exc:
            raise StoreError(f"{where}: meta 'intrinsics' is not a camera's ({exc})") from None
        if not ok:
            raise StoreError(f"{where}: meta 'intrinsics' {d} is not a camera's (sizes 1-100000 px, focal lengths > 0)")
        self._metadata = json.loads(meta["metadata"])
        # the views' rows are read once, here, and kept for the memory's loading (views_at_open); through the
        # covering index views_rows where the store has it (a view's columns after its image lie on the image's
        # overflow pages: a scan of the table reads every image's pages). The image's type is checked below
        columns = {k: v for k, v in self._VIEW_COLUMNS.items() if k != "image_png"}
        self._first_bad_row("views", columns, "view")
        bad = self._conn.execute("SELECT id, facing FROM views WHERE facing NOT IN ('front', 'rear', 'side') LIMIT 1").fetchone()
        if bad is not None:
            raise StoreError(f"{where}: view {bad[0]} faces {bad[1]!r} (expected front, rear or side)")
        kept = [StoredView(int(vid), None, np.array([x, y, th], float), float(pan), float(tilt), float(ts), int(place),
                           facing)
                for vid, x, y, th, pan, tilt, ts, place, facing in self._conn.execute(
                    "SELECT id, x, y, theta, pan, tilt, timestamp, place, facing FROM views ORDER BY id")]
        self._first_bad_row("edges", self._EDGE_COLUMNS, "edge")
        # each image's PNG header (its first 24 bytes: signature and IHDR size), not the whole image: decoding
        # every image made opening a large store slow; a PNG damaged further in is a StoreError when it is read.
        # Read through a blob handle, which touches the image's first page only (substr() reads the whole value)
        K = self._intrinsics
        for vid in (v.id for v in kept):
            try:
                with self._conn.blobopen("views", "image_png", vid, readonly=True) as blob:
                    head = blob.read(24)
            except sqlite3.OperationalError as exc:  # the value is not a blob (SQLite: "cannot open value of type")
                raise StoreError(f"{where}: view {vid}'s image is not a PNG ({exc})") from None
            if len(head) < 24 or head[:8] != _PNG_SIGNATURE or head[12:16] != b"IHDR":
                raise StoreError(f"{where}: view {vid}'s image is not a PNG")
            w, h = int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")
            if (w, h) != (K.width, K.height):
                raise StoreError(f"{where}: view {vid}'s image is {w} x {h} px, not the camera's {K.width} x {K.height}")
        edges = []
        for i, a, b, dx, dy, dt, length, t, kind, info in self._conn.execute(
                "SELECT id, a, b, dx, dy, dtheta, length_m, time_s, kind, info FROM edges ORDER BY id"):
            if info == "{}":  # most edges carry no info: no parser call for those
                edges.append(StoredEdge(int(i), int(a), int(b), np.array([dx, dy, dt]), length, t, kind, {}))
                continue
            try:
                parsed = json.loads(info)
                if not isinstance(parsed, dict):
                    raise ValueError("not an object")
            except ValueError as exc:
                raise StoreError(f"{where}: edge {i}'s info is not a JSON object ({exc})") from None
            edges.append(StoredEdge(int(i), int(a), int(b), np.array([dx, dy, dt]), length, t, kind, parsed))
        self._views_at_open, self._edges_at_open = kept, edges

    def close(self) -> None:
        """Close the store; a writer first folds the write-ahead log into the
        file, so that a cleanly closed store is one self-contained file."""
        if not self.read_only:
            try:
                self._conn.execute("PRAGMA wal_checkpoint(TRUNCATE)")
            except sqlite3.Error:  # a reader elsewhere keeps the log: SQLite folds it in later
                pass
        self._conn.close()

    def copy_to(self, path: str | os.PathLike) -> Path:
        """Write a consistent copy of the store, committed data only (what
        the write-ahead log holds included), to the new file ``path`` with
        SQLite's online backup; the store is not changed. Returns the path."""
        dest = Path(path)
        if dest.exists():
            raise InvalidInputError(f"{dest} exists; a store is copied to a new file only")
        dest.parent.mkdir(parents=True, exist_ok=True)
        out = sqlite3.connect(dest)
        try:
            self._conn.backup(out)
        except sqlite3.Error as exc:
            out.close()
            dest.unlink(missing_ok=True)
            raise StoreError(f"cannot copy {self.path} to {dest}: {exc}") from None
        out.close()
        return dest

    def check(self) -> dict:
        """A full integrity check of the file (SQLite's ``integrity_check``)
        and the counts of what it holds; StoreError when it is damaged."""
        rows = [r[0] for r in self._conn.execute("PRAGMA integrity_check").fetchall()]
        if rows != ["ok"]:
            raise StoreError(f"{self.path} is damaged: {' '.join('; '.join(map(str, rows[:5])).split())[:300]}")
        tables = ("views", "view_arrays", "edges", "models", "model_arrays") + \
            (("view_stats",) if self.schema_version >= 3 else ())
        count = {t: int(self._conn.execute(f"SELECT COUNT(*) FROM {t}").fetchone()[0]) for t in tables}
        for (data,) in self._conn.execute("SELECT data FROM view_arrays"):
            array_from_bytes(data)
        for (data,) in self._conn.execute("SELECT data FROM model_arrays"):
            array_from_bytes(data)
        for (png,) in self._conn.execute("SELECT image_png FROM views"):
            decode_png(png)
        return {"integrity": "ok", "schema_version": self.schema_version, **count}

    def __enter__(self) -> "ImageDatabase":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------ content
    @property
    def intrinsics(self) -> CameraIntrinsics:
        if not hasattr(self, "_intrinsics"):  # a store being created
            row = self._conn.execute("SELECT value FROM meta WHERE key='intrinsics'").fetchone()
            self._intrinsics = CameraIntrinsics(**json.loads(row[0]))
        return self._intrinsics

    @property
    def metadata(self) -> dict:
        if not hasattr(self, "_metadata"):  # a store being created
            row = self._conn.execute("SELECT value FROM meta WHERE key='metadata'").fetchone()
            self._metadata = json.loads(row[0])
        return dict(self._metadata)

    def add_views(self, views: list[dict]) -> list[int]:
        """Add views in one transaction; returns their ids.

        Each dict has ``image`` (uint8 RGB ``(H, W, 3)`` of the store's size),
        ``odom_pose`` (3,), ``pan_rad``, ``tilt_rad``, ``timestamp_s``,
        ``place`` (int) and ``facing`` (``"front"``/``"rear"``/``"side"``).
        """
        rows = [self._view_row(v) for v in views]
        ids = []
        with self.transaction():
            for r in rows:
                cur = self._conn.execute(
                    "INSERT INTO views(image_png, x, y, theta, pan, tilt, timestamp, place, facing) VALUES (?,?,?,?,?,?,?,?,?)", r
                )
                ids.append(int(cur.lastrowid))
        return ids

    def _view_row(self, v: dict) -> tuple:
        """Validated row of one view dict (see :meth:`add_views`)."""
        K = self.intrinsics
        img = np.asarray(v["image"])
        if img.dtype != np.uint8 or img.shape != (K.height, K.width, 3):
            raise InvalidInputError(
                f"view image must be uint8 ({K.height}, {K.width}, 3) like the store's camera, got {img.dtype} {img.shape}"
            )
        pose = np.asarray(v["odom_pose"], float)
        if pose.shape != (3,) or not np.isfinite(pose).all():
            raise InvalidInputError(f"odom_pose must be 3 finite numbers, got {pose}")
        if v["facing"] not in ("front", "rear", "side"):
            raise InvalidInputError(f"facing must be 'front', 'rear' or 'side', got {v['facing']!r}")
        return (encode_png(img), *map(float, pose), float(v["pan_rad"]), float(v["tilt_rad"]),
                float(v["timestamp_s"]), int(v["place"]), v["facing"])

    def replace_view(self, view_id: int, view: dict) -> None:
        """Replace a view's image and pose in place (Ch. 5: a better view of the
        same place); its derived arrays are dropped, to be written anew in the
        same transaction by the caller."""
        row = self._view_row(view)
        with self.transaction():
            cur = self._conn.execute(
                "UPDATE views SET image_png=?, x=?, y=?, theta=?, pan=?, tilt=?, timestamp=?, place=?, facing=? WHERE id=?",
                (*row, int(view_id)))
            if cur.rowcount != 1:
                raise InvalidInputError(f"no view {view_id} in {self.path}")
            self._conn.execute("DELETE FROM view_arrays WHERE view_id=?", (int(view_id),))

    @property
    def poses_source(self) -> str:
        """What the stored poses are: ``"odometry"`` (as stored), or the
        ``source`` of the last :meth:`set_poses` (e.g. ``"loop closure"``)."""
        row = self._conn.execute("SELECT value FROM meta WHERE key='poses_source'").fetchone()
        return "odometry" if row is None else str(row[0])

    def set_poses(self, poses: dict[int, np.ndarray], source: str = "edited") -> None:
        """Replace the base poses of views (``{view id: (x, y, theta)}``,
        frame F) in one transaction, noting ``source`` (see
        :attr:`poses_source`). A view's pose before its first change is
        kept as its ``odometry_pose`` array, so that the odometry a loop
        closure corrected is never lost."""
        rows = []
        for vid, pose in poses.items():
            p = np.asarray(pose, float)
            if p.shape != (3,) or not np.isfinite(p).all():
                raise InvalidInputError(f"pose of view {vid} must be 3 finite numbers, got {p}")
            rows.append((float(p[0]), float(p[1]), float(p[2]), int(vid)))
        with self.transaction():
            for x, y, th, vid in rows:
                old = self._conn.execute("SELECT x, y, theta FROM views WHERE id=?", (vid,)).fetchone()
                if old is None:
                    raise InvalidInputError(f"no view {vid} in {self.path}")
                self._conn.execute(
                    "INSERT OR IGNORE INTO view_arrays(view_id, name, data) VALUES (?, 'odometry_pose', ?)",
                    (vid, array_to_bytes(np.array(old, float))))
                self._conn.execute("UPDATE views SET x=?, y=?, theta=? WHERE id=?", (x, y, th, vid))
            self._conn.execute("INSERT OR REPLACE INTO meta(key, value) VALUES ('poses_source', ?)", (str(source),))

    # ------------------------------------------------------------ derived arrays
    def put_view_arrays(self, view_id: int, arrays: dict[str, np.ndarray]) -> None:
        """Store (or replace) named arrays of one view."""
        rows = [(int(view_id), str(k), array_to_bytes(a)) for k, a in arrays.items()]
        with self.transaction():
            try:
                self._conn.executemany("INSERT OR REPLACE INTO view_arrays(view_id, name, data) VALUES (?,?,?)", rows)
            except sqlite3.IntegrityError as exc:
                raise InvalidInputError(f"no view {view_id} in {self.path}") from exc

    def view_arrays(self, view_id: int) -> dict[str, np.ndarray]:
        rows = self._conn.execute("SELECT name, data FROM view_arrays WHERE view_id=?", (int(view_id),)).fetchall()
        return {n: array_from_bytes(d) for n, d in rows}

    def arrays_by_name(self) -> dict[str, dict[int, np.ndarray]]:
        """``{name: {view_id: array}}`` of every view's arrays, read in one
        scan of the table (a scan for each name reads every array's pages)."""
        out: dict[str, dict[int, np.ndarray]] = {}
        for v, name, d in self._conn.execute("SELECT view_id, name, data FROM view_arrays"):
            out.setdefault(str(name), {})[int(v)] = array_from_bytes(d)
        return out

    def arrays_of(self, names) -> dict[str, dict[int, np.ndarray]]:
        """As :meth:`arrays_by_name`, for the arrays named ``names`` only
        (the others' bytes are not read); the arrays are read-only."""
        names = [str(n) for n in names]
        out: dict[str, dict[int, np.ndarray]] = {n: {} for n in names}
        marks = ", ".join("?" * len(names))
        # the rows found through the (view_id, name) index, then read by rowid: a scan of the table would read
        # every row's first page to find their names
        for v, name, d in self._conn.execute(
                f"SELECT view_id, name, data FROM view_arrays WHERE rowid IN (SELECT rowid FROM view_arrays "
                f"INDEXED BY sqlite_autoindex_view_arrays_1 WHERE name IN ({marks}))", names):
            out[str(name)][int(v)] = array_from_bytes(d, copy=False)
        return out

    def views_lacking_arrays(self, names) -> dict[int, int]:
        """``{view_id: how many of the arrays named names it has}`` for the
        views that have some of them but not all, from the table's index (no
        array is read)."""
        names = [str(n) for n in names]
        rows = self._conn.execute(f"SELECT view_id, count(*) FROM view_arrays WHERE name IN ({', '.join('?' * len(names))}) "
                                  f"GROUP BY view_id HAVING count(*) < ?", (*names, len(names)))
        return {int(v): int(n) for v, n in rows}

    def arrays_named(self, name: str) -> dict[int, np.ndarray]:
        """``{view_id: array}`` of one named array over all views."""
        rows = self._conn.execute("SELECT view_id, data FROM view_arrays WHERE name=? ORDER BY view_id", (name,))
        return {int(v): array_from_bytes(d) for v, d in rows}

    # ------------------------------------------------------------ graph
    def add_edge(self, a: int, b: int, rel_pose, *, length_m: float, time_s: float, kind: str = "drive",
                 info: dict | None = None) -> int:
        """Add one edge a -> b; returns its id."""
        rp = np.asarray(rel_pose, float)
        if rp.shape != (3,) or not np.isfinite(rp).all():
            raise InvalidInputError(f"rel_pose must be 3 finite numbers, got {rel_pose}")
        if not (np.isfinite(length_m) and np.isfinite(time_s) and length_m >= 0 and time_s >= 0):
            raise InvalidInputError(f"edge costs must be finite and >= 0, got {length_m} m, {time_s} s")
        with self.transaction():
            try:
                cur = self._conn.execute(
                    "INSERT INTO edges(a, b, dx, dy, dtheta, length_m, time_s, kind, info) VALUES (?,?,?,?,?,?,?,?,?)",
                    (int(a), int(b), *map(float, rp), float(length_m), float(time_s), kind, json.dumps(info or {})))
            except sqlite3.IntegrityError as exc:
                raise InvalidInputError(f"edge {a} -> {b} names a view that is not stored") from exc
        return int(cur.lastrowid)

    def remove_edge(self, edge_id: int) -> None:
        """Delete one edge (InvalidInputError when there is none of that id)."""
        with self.transaction():
            if self._conn.execute("DELETE FROM edges WHERE id=?", (int(edge_id),)).rowcount != 1:
                raise InvalidInputError(f"no edge {edge_id} in {self.path}")

    def set_edge_cost(self, edge_id: int, *, length_m: float, time_s: float) -> None:
        """Replace one edge's costs (finite, >= 0); InvalidInputError for an unknown edge or a bad cost."""
        if not (np.isfinite(length_m) and np.isfinite(time_s) and length_m >= 0 and time_s >= 0):
            raise InvalidInputError(f"edge costs must be finite and >= 0, got {length_m} m, {time_s} s")
        with self.transaction():
            if self._conn.execute("UPDATE edges SET length_m=?, time_s=? WHERE id=?",
                                  (float(length_m), float(time_s), int(edge_id))).rowcount != 1:
                raise InvalidInputError(f"no edge {edge_id} in {self.path}")

    def set_edge_info(self, edge_id: int, info: dict) -> None:
        """Replace one edge's ``info`` (JSON); InvalidInputError for an unknown edge or an info that is not JSON."""
        try:
            text = json.dumps(info, allow_nan=False)
        except (TypeError, ValueError) as exc:
            raise InvalidInputError(f"edge info must be JSON, got {info!r} ({exc})") from None
        with self.transaction():
            if self._conn.execute("UPDATE edges SET info=? WHERE id=?", (text, int(edge_id))).rowcount != 1:
                raise InvalidInputError(f"no edge {edge_id} in {self.path}")

    def edges(self) -> list[StoredEdge]:
        """Every edge, in id order (as read and checked by :meth:`open` if
        nothing was written since)."""
        if self._edges_at_open is not None:
            return list(self._edges_at_open)
        rows = self._conn.execute("SELECT id, a, b, dx, dy, dtheta, length_m, time_s, kind, info FROM edges ORDER BY id")
        return [StoredEdge(int(i), int(a), int(b), np.array([dx, dy, dt]), lm, ts, k, json.loads(inf))
                for i, a, b, dx, dy, dt, lm, ts, k, inf in rows]

    # ------------------------------------------------------------ what learning keeps per view
    def view_stats(self) -> dict[int, dict]:
        """``{view id: {"retrieved", "confirmed", "failed": counts, "last_used":
        robot time (s), "origin": "explored" | "learnt" | "route"}}`` for every view
        (zeros and "explored" for a view with no record, and for every view
        of a schema-2 store opened read-only)."""
        out = {vid: {"retrieved": 0, "confirmed": 0, "failed": 0, "last_used": 0.0, "origin": "explored"}
               for vid in self.view_ids()}
        if self.schema_version < 3:
            return out
        for vid, r, c, f, t, o in self._conn.execute(
                "SELECT view_id, retrieved, confirmed, failed, last_used, origin FROM view_stats"):
            out[int(vid)] = {"retrieved": int(r), "confirmed": int(c), "failed": int(f), "last_used": float(t),
                             "origin": str(o)}
        return out

    def update_view_stats(self, counts: dict[int, dict], *, origin: dict[int, str] | None = None) -> None:
        """Add ``counts`` (``{view id: {counter: increment}}``, counters of
        :data:`VIEW_COUNTERS`, plus an optional ``"last_used"`` time that
        replaces the stored one when later) and set ``origin`` (``{view id:
        one of VIEW_ORIGINS}``), in one transaction; InvalidInputError for an
        unknown view, counter or origin, or a negative increment."""
        rows = []
        for vid, c in counts.items():
            bad = set(c) - {*VIEW_COUNTERS, "last_used"}
            inc = [int(c.get(k, 0)) for k in VIEW_COUNTERS]
            if bad or min(inc) < 0:
                raise InvalidInputError(f"view {vid}: counters must be {', '.join(VIEW_COUNTERS)} (>= 0) and "
                                        f"last_used; got {c}")
            rows.append((int(vid), *inc, float(c.get("last_used", 0.0))))
        for o in (origin or {}).values():
            if o not in VIEW_ORIGINS:
                raise InvalidInputError(f"a view's origin is one of {', '.join(VIEW_ORIGINS)}, got {o!r}")
        with self.transaction():
            try:
                self._conn.executemany(
                    "INSERT INTO view_stats(view_id, retrieved, confirmed, failed, last_used) VALUES (?,?,?,?,?) "
                    "ON CONFLICT(view_id) DO UPDATE SET retrieved=retrieved+excluded.retrieved, "
                    "confirmed=confirmed+excluded.confirmed, failed=failed+excluded.failed, "
                    "last_used=max(last_used, excluded.last_used)", rows)
                self._conn.executemany(
                    "INSERT INTO view_stats(view_id, origin) VALUES (?,?) ON CONFLICT(view_id) DO UPDATE SET "
                    "origin=excluded.origin", [(int(v), o) for v, o in (origin or {}).items()])
            except sqlite3.IntegrityError as exc:
                raise InvalidInputError(f"view statistics name a view that is not stored ({exc})") from None

    def remove_view(self, view_id: int) -> None:
        """Delete one view with its arrays, edges and statistics (one transaction)."""
        with self.transaction():
            if self._conn.execute("DELETE FROM views WHERE id=?", (int(view_id),)).rowcount != 1:
                raise InvalidInputError(f"no view {view_id} in {self.path}")

    # ------------------------------------------------------------ models and config
    def put_model(self, name: str, params: dict, arrays: dict[str, np.ndarray]) -> None:
        """Store (or replace) an appearance model: JSON parameters and named arrays."""
        blobs = [(name, k, array_to_bytes(a)) for k, a in arrays.items()]
        with self.transaction():
            self._conn.execute("DELETE FROM model_arrays WHERE model=?", (name,))
            self._conn.execute("INSERT OR REPLACE INTO models(name, params) VALUES (?, ?)", (name, json.dumps(params)))
            self._conn.executemany("INSERT INTO model_arrays(model, key, data) VALUES (?,?,?)", blobs)

    def model(self, name: str) -> tuple[dict, dict[str, np.ndarray]] | None:
        """``(params, arrays)`` of a stored model, or None."""
        row = self._conn.execute("SELECT params FROM models WHERE name=?", (name,)).fetchone()
        if row is None:
            return None
        arrays = {k: array_from_bytes(d) for k, d in
                  self._conn.execute("SELECT key, data FROM model_arrays WHERE model=?", (name,))}
        try:
            params = json.loads(row[0])
        except (TypeError, ValueError) as exc:
            raise StoreError(f"{self.path}: the parameters of model {name!r} are not JSON ({exc})") from None
        if not isinstance(params, dict):
            raise StoreError(f"{self.path}: the parameters of model {name!r} are not a JSON object")
        return params, arrays

    @property
    def config(self) -> dict:
        row = self._conn.execute("SELECT value FROM meta WHERE key='config'").fetchone()
        return json.loads(row[0]) if row else {}

    def set_config(self, config: dict) -> None:
        with self.transaction():
            self._conn.execute("INSERT OR REPLACE INTO meta(key, value) VALUES ('config', ?)", (json.dumps(config),))

    def __len__(self) -> int:
        return int(self._conn.execute("SELECT COUNT(*) FROM views").fetchone()[0])

    def view_ids(self) -> list[int]:
        return [int(r[0]) for r in self._conn.execute("SELECT id FROM views ORDER BY id")]

    def view(self, view_id: int) -> StoredView:
        row = self._conn.execute(
            "SELECT id, image_png, x, y, theta, pan, tilt, timestamp, place, facing FROM views WHERE id=?", (int(view_id),)
        ).fetchone()
        if row is None:
            raise InvalidInputError(f"no view {view_id} in {self.path}")
        return self._row(row)

    def views(self, *, images: bool = True) -> Iterator[StoredView]:
        """Every view in id order; ``images=False`` leaves the PNGs undecoded
        (``image`` None), which makes reading a large store's poses cheap."""
        if not images:
            for vid, x, y, th, pan, tilt, ts, place, facing in self._conn.execute(
                    "SELECT id, x, y, theta, pan, tilt, timestamp, place, facing FROM views ORDER BY id"):
                yield StoredView(int(vid), None, np.array([x, y, th]), pan, tilt, ts, int(place), facing)
            return
        for row in self._conn.execute(
            "SELECT id, image_png, x, y, theta, pan, tilt, timestamp, place, facing FROM views ORDER BY id"
        ):
            yield self._row(row)

    def views_at_open(self) -> list[StoredView]:
        """The views without images (as :meth:`views` with ``images=False``),
        as read and checked by :meth:`open` if nothing was written since (no
        second scan of the table), else read now."""
        if self._views_at_open is not None:
            return list(self._views_at_open)
        return list(self.views(images=False))

    def poses(self) -> np.ndarray:
        """Odometry poses of all views, ``(N, 3)``, in id order."""
        rows = self._conn.execute("SELECT x, y, theta FROM views ORDER BY id").fetchall()
        return np.array(rows, dtype=float).reshape(-1, 3)

    @staticmethod
    def _row(row) -> StoredView:
        vid, png, x, y, th, pan, tilt, ts, place, facing = row
        return StoredView(int(vid), decode_png(png), np.array([x, y, th]), pan, tilt, ts, int(place), facing)
