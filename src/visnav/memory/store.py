"""The image database of Sect. 2.2.1 in an embedded SQLite file.

The database holds reference images ``I_k`` with the poses ``P_k = (x, y,
theta)`` at which they were taken, in the odometry frame F of the robot's
initial pose, plus the head angles and the camera's intrinsics. Later parts of
visnav add landmarks, features, the graph and the appearance model to the
same store under a higher schema version.

Safety rules (DESIGN.md): images are PNG bytes, arrays ``.npy`` bytes read
with ``allow_pickle=False``; every change is one transaction, so a crash in
the middle of a write leaves the previous content; a file that is not a
visnav store, is corrupt or has another schema version raises
:class:`~visnav.errors.StoreError` and is never written to.
"""

from __future__ import annotations

import io
import json
import os
import sqlite3
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import cv2
import numpy as np

from visnav.errors import InvalidInputError, StoreError
from visnav.geometry.camera import CameraIntrinsics

__all__ = ["SCHEMA_VERSION", "StoredView", "ImageDatabase", "encode_png", "decode_png", "array_to_bytes", "array_from_bytes"]

SCHEMA_VERSION = 1
APPLICATION = "visnav-memory"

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
"""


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
    """Inverse of :func:`encode_png` (RGB for colour images)."""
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


def array_from_bytes(data: bytes) -> np.ndarray:
    """Inverse of :func:`array_to_bytes`; never unpickles."""
    try:
        return np.load(io.BytesIO(data), allow_pickle=False)
    except ValueError as exc:
        raise StoreError(f"stored array is not a plain .npy array: {exc}") from exc


@dataclass(frozen=True)
class StoredView:
    """One reference image and where it was taken.

    ``odom_pose`` is ``(x, y, theta)`` of the base in frame F (metres,
    radians); ``place`` groups the views taken at one stop (front and rear);
    ``facing`` is ``"front"`` or ``"rear"``.
    """

    id: int
    image: np.ndarray
    odom_pose: np.ndarray
    pan_rad: float
    tilt_rad: float
    timestamp_s: float
    place: int
    facing: str


class ImageDatabase:
    """An open image database file. Use :meth:`create` or :meth:`open`."""

    def __init__(self, conn: sqlite3.Connection, path: Path):
        self._conn = conn
        self.path = path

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
        conn = sqlite3.connect(p, isolation_level=None)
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
    def open(cls, path: str | os.PathLike) -> "ImageDatabase":
        """Open an existing store; raises :class:`StoreError` for anything else."""
        p = Path(path)
        if not p.is_file():
            raise StoreError(f"no memory store at {p}")
        with open(p, "rb") as fh:
            if fh.read(16) != b"SQLite format 3\x00":
                raise StoreError(f"{p} is not a visnav memory store (not an SQLite file)")
        conn = sqlite3.connect(f"file:{p}?mode=rw", uri=True, isolation_level=None)
        try:
            rows = dict(conn.execute("SELECT key, value FROM meta").fetchall())
        except sqlite3.DatabaseError as exc:
            conn.close()
            raise StoreError(f"{p} is not a visnav memory store ({exc})") from exc
        if rows.get("application") != APPLICATION:
            conn.close()
            raise StoreError(f"{p} is an SQLite file but not a visnav memory store")
        version = rows.get("schema_version")
        if version != str(SCHEMA_VERSION):
            conn.close()
            raise StoreError(f"{p} has schema version {version}; this visnav reads version {SCHEMA_VERSION}")
        try:
            ok = conn.execute("PRAGMA quick_check").fetchone()[0]
        except sqlite3.DatabaseError as exc:
            conn.close()
            raise StoreError(f"{p} is corrupt: {exc}") from exc
        if ok != "ok":
            conn.close()
            raise StoreError(f"{p} is corrupt: {ok}")
        return cls(conn, p)

    def close(self) -> None:
        self._conn.close()

    def __enter__(self) -> "ImageDatabase":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------ content
    @property
    def intrinsics(self) -> CameraIntrinsics:
        row = self._conn.execute("SELECT value FROM meta WHERE key='intrinsics'").fetchone()
        return CameraIntrinsics(**json.loads(row[0]))

    @property
    def metadata(self) -> dict:
        row = self._conn.execute("SELECT value FROM meta WHERE key='metadata'").fetchone()
        return json.loads(row[0])

    def add_views(self, views: list[dict]) -> list[int]:
        """Add views in one transaction; returns their ids.

        Each dict has ``image`` (uint8 RGB ``(H, W, 3)`` of the store's size),
        ``odom_pose`` (3,), ``pan_rad``, ``tilt_rad``, ``timestamp_s``,
        ``place`` (int) and ``facing`` (``"front"``/``"rear"``).
        """
        K = self.intrinsics
        rows = []
        for v in views:
            img = np.asarray(v["image"])
            if img.dtype != np.uint8 or img.shape != (K.height, K.width, 3):
                raise InvalidInputError(
                    f"view image must be uint8 ({K.height}, {K.width}, 3) like the store's camera, got {img.dtype} {img.shape}"
                )
            pose = np.asarray(v["odom_pose"], float)
            if pose.shape != (3,) or not np.isfinite(pose).all():
                raise InvalidInputError(f"odom_pose must be 3 finite numbers, got {pose}")
            if v["facing"] not in ("front", "rear"):
                raise InvalidInputError(f"facing must be 'front' or 'rear', got {v['facing']!r}")
            rows.append((encode_png(img), *map(float, pose), float(v["pan_rad"]), float(v["tilt_rad"]),
                         float(v["timestamp_s"]), int(v["place"]), v["facing"]))
        cur = self._conn.cursor()
        try:
            cur.execute("BEGIN IMMEDIATE")
            ids = []
            for r in rows:
                cur.execute(
                    "INSERT INTO views(image_png, x, y, theta, pan, tilt, timestamp, place, facing) VALUES (?,?,?,?,?,?,?,?,?)", r
                )
                ids.append(int(cur.lastrowid))
            cur.execute("COMMIT")
        except BaseException:
            cur.execute("ROLLBACK")
            raise
        return ids

    def __len__(self) -> int:
        return int(self._conn.execute("SELECT COUNT(*) FROM views").fetchone()[0])

    def view(self, view_id: int) -> StoredView:
        row = self._conn.execute(
            "SELECT id, image_png, x, y, theta, pan, tilt, timestamp, place, facing FROM views WHERE id=?", (int(view_id),)
        ).fetchone()
        if row is None:
            raise InvalidInputError(f"no view {view_id} in {self.path}")
        return self._row(row)

    def views(self) -> Iterator[StoredView]:
        for row in self._conn.execute(
            "SELECT id, image_png, x, y, theta, pan, tilt, timestamp, place, facing FROM views ORDER BY id"
        ):
            yield self._row(row)

    def poses(self) -> np.ndarray:
        """Odometry poses of all views, ``(N, 3)``, in id order."""
        rows = self._conn.execute("SELECT x, y, theta FROM views ORDER BY id").fetchall()
        return np.array(rows, dtype=float).reshape(-1, 3)

    @staticmethod
    def _row(row) -> StoredView:
        vid, png, x, y, th, pan, tilt, ts, place, facing = row
        return StoredView(int(vid), decode_png(png), np.array([x, y, th]), pan, tilt, ts, int(place), facing)
