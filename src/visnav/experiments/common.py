"""Helpers shared by the experiments: output folders, result files, progress."""

from __future__ import annotations

import json
import math
import platform
import sys
import time
from dataclasses import asdict, is_dataclass
from pathlib import Path

import numpy as np

from visnav.errors import InvalidInputError

__all__ = ["prepare_out_dir", "write_json", "versions", "Progress", "ProgressBar", "Heartbeat", "jsonable", "TruthRecorder",
           "check_world"]


def prepare_out_dir(path: str | Path) -> Path:
    """Create the output folder (and parents); refuse a path that is a file."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise InvalidInputError(f"output path {p} exists and is not a folder")
    p.mkdir(parents=True, exist_ok=True)
    return p


def jsonable(obj):
    """Convert dataclasses, numpy scalars/arrays and tuples to JSON types."""
    if is_dataclass(obj) and not isinstance(obj, type):
        return jsonable(asdict(obj))
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


#: Distributions that provide each module results depend on (first installed wins).
_DISTRIBUTIONS = {
    "numpy": ("numpy",), "scipy": ("scipy",),
    "cv2": ("opencv-python-headless", "opencv-python", "opencv-contrib-python-headless", "opencv-contrib-python"),
    "skimage": ("scikit-image",), "sklearn": ("scikit-learn",), "networkx": ("networkx",), "mujoco": ("mujoco",),
    "gymnasium": ("gymnasium",), "matplotlib": ("matplotlib",),
}


def versions() -> dict:
    """Versions of Python, visnav and the libraries results depend on.

    Read from the installed distributions' metadata, never by importing:
    importing ``mujoco`` here, before :func:`visnav.sim.gl.import_mujoco` has
    chosen the GL backend, would break every later rendering in the process."""
    from importlib import metadata  # noqa: PLC0415

    out = {"python": sys.version.split()[0], "platform": platform.platform()}
    import visnav  # noqa: PLC0415

    out["visnav"] = visnav.__version__
    for mod, dists in _DISTRIBUTIONS.items():
        for dist in dists:
            try:
                out[mod] = metadata.version(dist)
                break
            except metadata.PackageNotFoundError:  # a missing optional library is just not listed
                continue
    return out


def write_json(path: str | Path, payload: dict) -> Path:
    """Write ``payload`` as indented JSON (atomically: temp file, then rename)."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_suffix(p.suffix + ".tmp")
    tmp.write_text(json.dumps(jsonable(payload), indent=2, sort_keys=False) + "\n")
    tmp.replace(p)
    return p


#: when a progress line was last printed (time.monotonic) and what it said, for the Heartbeat
_LAST_LINE = {"t": time.monotonic(), "text": ""}


class Progress:
    """One-line progress messages on stderr, with elapsed wall time; and,
    for a run of known length, :meth:`bar`."""

    def __init__(self, stage: str, enabled: bool = True):
        self.stage = stage
        self.enabled = enabled
        self.t0 = time.perf_counter()
        self._bar = None  # the tqdm bar lines are written above, while one is open

    def __call__(self, message: str) -> None:
        if self.enabled:
            line = f"[{self.stage} {time.perf_counter() - self.t0:6.1f}s] {message}"
            if self._bar is not None:
                self._bar.write(line, file=sys.stderr)
            else:
                print(line, file=sys.stderr, flush=True)
            _LAST_LINE["t"], _LAST_LINE["text"] = time.monotonic(), message

    def bar(self, total: int, unit: str) -> "ProgressBar":
        """A counter of ``total`` steps (missions, worlds): see :class:`ProgressBar`."""
        return ProgressBar(self, total, unit)


class ProgressBar:
    """Steps done of a known total, and the time left.

    On a terminal, a tqdm bar at the bottom of stderr (what each step did is
    printed above it); otherwise (a log file, CI) each step is one plain
    line ``[stage t] 12/80 runs, 9 min left: what it did``. Nothing when
    progress is off. :meth:`step` after each step; :meth:`close` (or a ``with``
    block) at the end.
    """

    def __init__(self, progress: Progress, total: int, unit: str):
        self.p, self.total, self.unit, self.done = progress, max(1, int(total)), unit, 0
        self.t0 = time.perf_counter()
        self._tqdm = None
        if progress.enabled and sys.stderr.isatty():
            from tqdm import tqdm  # noqa: PLC0415

            self._tqdm = tqdm(total=self.total, unit=f" {unit}", desc=progress.stage, file=sys.stderr,
                              dynamic_ncols=True, leave=True)
            progress._bar = self._tqdm

    def step(self, what: str = "") -> None:
        self.done += 1
        if self._tqdm is not None:
            self.p(what)
            self._tqdm.update(1)
            return
        elapsed = time.perf_counter() - self.t0
        left = elapsed / self.done * (self.total - self.done)
        eta = f"{left / 60:.0f} min" if left >= 90 else f"{left:.0f} s"
        self.p(f"{self.done}/{self.total} {self.unit}, {eta} left" + (f": {what}" if what else ""))

    def close(self) -> None:
        if self._tqdm is not None:
            self._tqdm.close()
            self._tqdm = self.p._bar = None

    def __enter__(self) -> "ProgressBar":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class Heartbeat:
    """While a long run works, a line on stderr whenever ``every_s`` passed
    without one (``with Heartbeat("explore"): ...``): what it last said and
    for how long it has been at it, so that no command is silent for long.
    A daemon thread; nothing when ``enabled`` is False."""

    def __init__(self, stage: str, enabled: bool = True, every_s: float = 15.0):
        import threading  # noqa: PLC0415

        self.stage, self.enabled, self.every_s = stage, enabled, every_s
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._beat, daemon=True)
        self.t0 = time.perf_counter()

    def _beat(self) -> None:
        while not self._stop.wait(1.0):
            quiet = time.monotonic() - _LAST_LINE["t"]
            if quiet >= self.every_s:
                last = _LAST_LINE["text"] or "starting"
                print(f"[{self.stage} {time.perf_counter() - self.t0:6.1f}s] still working ({last}; "
                      f"{quiet:.0f} s since)", file=sys.stderr, flush=True)
                _LAST_LINE["t"] = time.monotonic()

    def __enter__(self) -> "Heartbeat":
        if self.enabled:
            _LAST_LINE["t"] = time.monotonic()
            self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        if self.enabled:
            self._stop.set()
            self._thread.join(timeout=2.0)


def check_world(layout: str, seed: int, options=None, robot=None) -> None:
    """InvalidInputError unless ``layout`` is known, ``seed >= 0`` and the
    options (a ``WorldOptions``) and the robot's camera (a ``RobotConfig``)
    are valid."""
    from visnav.sim.layouts import LAYOUTS  # noqa: PLC0415

    if layout not in LAYOUTS:
        raise InvalidInputError(f"unknown layout {layout!r}; choose one of {', '.join(LAYOUTS)}")
    if not isinstance(seed, int) or seed < 0:
        raise InvalidInputError(f"seed must be an integer >= 0, got {seed!r}")
    if options is not None:
        options.validate()
    if robot is not None:
        robot.camera.validate()


class TruthRecorder:
    """A Robot that passes everything through to a sim robot and notes, from
    the oracle, the true pose of each capture (``captures``, keyed by
    timestamp and pan), the true base pose after each drive (``track``) and
    the bumper contacts (``bumps``). For scoring only: the mission it is
    handed to never sees these."""

    def __init__(self, robot, oracle):
        self._r, self._o = robot, oracle
        self.captures: dict[tuple[float, float], dict] = {}
        self.track = [oracle.robot_pose().tolist()]
        self.bumps: list[dict] = []

    def __getattr__(self, name):
        return getattr(self._r, name)

    @property
    def path(self) -> list[list[float]]:
        """The true (x, y) of the base after each drive, metres."""
        return [p[:2] for p in self.track]

    def capture(self):
        f = self._r.capture()
        self.captures[(round(f.timestamp_s, 6), round(f.pan_rad, 3))] = {
            "base": self._o.robot_pose().tolist(), "camera": self._o.camera_pose_2d().tolist()}
        return f

    def drive(self, *a, **kw):
        rep = self._r.drive(*a, **kw)
        self.track.append(self._o.robot_pose().tolist())
        if rep.bumped:
            bump = {"pose": self.track[-1], "v": rep.v_mps, "omega": rep.omega_radps, "t": self._r.time()}
            person = self._o.person_position()
            if person is not None:  # was it the walking person? (centre distance, m)
                bump["person_distance_m"] = float(np.hypot(*(person - np.asarray(self.track[-1][:2]))))
            self.bumps.append(bump)
        return rep
