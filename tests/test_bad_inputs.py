"""A battery of bad inputs to the command line, of every kind a user (or a
hostile one) gives: each must end with exit code 2 and one line
``visnav: error: ...`` naming the problem, no traceback, every input file
byte for byte as it was, and no output left behind.

The commands run in this process (``visnav.cli.main``), so the battery is
quick; ``test_cli.py`` runs the real executable on a few of them.
"""

import hashlib
import json
import shutil
import sqlite3

import cv2
import numpy as np
import pytest

from visnav.cli import main
from visnav.geometry.camera import intrinsics_from_hfov
from visnav.memory.experience import VisualExperience

W, H = 320, 240


def _image(seed: int) -> np.ndarray:
    img = np.random.default_rng(seed).integers(0, 255, (H // 8, W // 8, 3), dtype=np.uint8)
    return cv2.resize(img, (W, H), interpolation=cv2.INTER_LINEAR)


def _memory(folder, layout="lab-open", seed=0):
    folder.mkdir(parents=True)
    with VisualExperience.create(folder / "memory.sqlite", intrinsics_from_hfov(W, H, np.radians(60)),
                                 metadata={"layout": layout, "seed": seed}) as exp:
        ids = [exp.add_view(_image(i), [float(i), 0.0, 0.0], place=i) for i in range(2)]
        exp.add_edge(ids[0], ids[1])
    (folder / "truth.json").write_text(json.dumps({"view_base_pose": [[1, 1, 0], [2, 1, 0]],
                                                   "view_camera_pose": [[1.1, 1, 0], [2.1, 1, 0]]}))


def _spoil(src, dst, sql, *args):
    shutil.copytree(src, dst)
    con = sqlite3.connect(dst / "memory.sqlite")
    con.execute(sql, args)
    con.commit()
    con.close()


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    d = tmp_path_factory.mktemp("bad-inputs")
    _memory(d / "mem")
    _memory(d / "mem-corridor", layout="corridor", seed=2)
    _spoil(d / "mem", d / "mem-no-intrinsics", "DELETE FROM meta WHERE key='intrinsics'")
    _spoil(d / "mem", d / "mem-meta-not-json", "UPDATE meta SET value='{not json' WHERE key='metadata'")
    _spoil(d / "mem", d / "mem-text-pose", "UPDATE views SET x='far away' WHERE id=1")
    _spoil(d / "mem", d / "mem-bad-image", "UPDATE views SET image_png=X'00ff00' WHERE id=2")
    _spoil(d / "mem", d / "mem-inf-edge", "UPDATE edges SET dx=9e999 WHERE id=1")
    (d / "mem-not-sqlite").mkdir()
    (d / "mem-not-sqlite" / "memory.sqlite").write_bytes(np.random.default_rng(0).bytes(8192))
    (d / "mem-empty-file").mkdir()
    (d / "mem-empty-file" / "memory.sqlite").write_bytes(b"")
    for name in ("mem-not-sqlite", "mem-empty-file"):  # with their truth: the store itself is what is wrong
        shutil.copy(d / "mem" / "truth.json", d / name / "truth.json")
    shutil.copytree(d / "mem", d / "mem-bad-truth")
    (d / "mem-bad-truth" / "truth.json").write_bytes(b"\x89PNG not json")
    shutil.copytree(d / "mem", d / "mem-short-truth")
    (d / "mem-short-truth" / "truth.json").write_text(json.dumps({"view_base_pose": [[1, 1, 0]],
                                                                  "view_camera_pose": [[1, 1, 0]]}))
    (d / "empty").mkdir()
    (d / "a-file").write_text("keep me")
    # place recognition sets
    for name in ("ref", "query"):
        (d / name).mkdir()
    for i in range(2):
        cv2.imwrite(str(d / "ref" / f"r{i}.png"), _image(10 + i))
    cv2.imwrite(str(d / "query" / "q0.png"), _image(20))
    (d / "gt-random.csv").write_bytes(np.random.default_rng(1).bytes(600))
    (d / "gt-no-columns.csv").write_text("a,b\n1,2\n")
    (d / "gt-outside.csv").write_text("query_file,matching_ref_files\n../../../../etc/hostname,ref/r0.png\n")
    (d / "gt-unmatched.csv").write_text("query_file,matching_ref_files\nquery/q0.png,ref/r9.png\n")
    (d / "gt-good.csv").write_text("query_file,matching_ref_files\nquery/q0.png,ref/r0.png\n")
    (d / "query-cut").mkdir()
    jpg = cv2.imencode(".jpg", _image(30))[1].tobytes()
    (d / "query-cut" / "q0.jpg").write_bytes(jpg[: len(jpg) // 2])
    (d / "gt-cut.csv").write_text("query_file,matching_ref_files\nquery-cut/q0.jpg,ref/r0.png\n")
    (d / "query-tiny").mkdir()
    cv2.imwrite(str(d / "query-tiny" / "q0.png"), np.zeros((1, 1, 3), np.uint8))
    (d / "gt-tiny.csv").write_text("query_file,matching_ref_files\nquery-tiny/q0.png,ref/r0.png\n")
    # homography sets
    for name, H12 in (("hp-folder", None), ("hp-nan", "nan nan nan\n" * 3), ("hp-zero", "0 0 0\n" * 3),
                      ("hp-text", "one two three\n"), ("hp-tiny", "1 0 0\n0 1 0\n0 0 1\n")):
        (d / name).mkdir()
        size = (1, 1) if name == "hp-tiny" else (H, W)
        for k in (1, 2):
            cv2.imwrite(str(d / name / f"img{k}.png"), np.full((*size, 3), 90 * k, np.uint8))
        if H12 is None:
            (d / name / "H1to2p").mkdir()
        else:
            (d / name / "H1to2p").write_text(H12)
    # learning schedules
    (d / "schedule-bad.txt").write_text("dim  # the first day\nfog+moved\n")
    (d / "schedule-empty.txt").write_text("# nothing planned\n\n")
    # config files
    (d / "random.toml").write_bytes(np.random.default_rng(2).bytes(300))
    (d / "unknown-key.toml").write_text("teleport = true\n")
    (d / "wrong-type.toml").write_text('seed = "seven"\n')
    (d / "result-of-another.json").write_text(json.dumps({"stage": "bench sim", "config": {"frames": 3}}))
    (d / "results-ok" / "x").mkdir(parents=True)
    (d / "results-ok" / "x" / "result.json").write_text(json.dumps({"stage": "bench sim", "envelope_version": 1,
                                                                     "config": {"frames": 3}, "metrics": {}}))
    nav_metrics = {"cases": [], "success_rate": 1.0, "translational_error_mm_median": 10.0,
                   "rotational_error_deg_median": 0.2, "collisions": 0}
    (d / "nav-corridor" / "result.json").parent.mkdir()
    (d / "nav-corridor" / "result.json").write_text(json.dumps({
        "stage": "eval navigation", "envelope_version": 1, "metrics": nav_metrics,
        "config": {"layout": "corridor", "seed": 2, "destinations": 8, "starts_per_destination": 10,
                   "navigation": {"servo": "thesis"}}}))
    return d


def _cases():
    """(id, argv with {d} for the inputs and {o} for the output, text the error must contain)."""
    nav = ["navigate", "--layout", "lab-open", "--seed", "0", "--goal", "1", "--out", "{o}"]
    evn = ["eval", "navigation", "--layout", "lab-open", "--seed", "0", "--out", "{o}"]
    evf = ["eval", "faults", "--layout", "lab-open", "--seed", "0", "--out", "{o}"]
    evl = ["eval", "localization", "--layout", "lab-open", "--seed", "0", "--out", "{o}"]
    vpr = ["eval", "vpr", "--ref", "{d}/ref", "--query", "{d}/query", "--out", "{o}"]
    hom = ["eval", "homography", "--out", "{o}"]
    lrn = ["learn", "--layout", "lab-open", "--seed", "0", "--out", "{o}"]
    evr = ["eval", "rooms", "--out", "{o}"]
    rts = ["eval", "routes", "--layout", "lab-open", "--seed", "0", "--out", "{o}"]
    out = []
    stores = [("mem-no-intrinsics", "intrinsics"), ("mem-meta-not-json", "metadata"), ("mem-text-pose", "x"),
              ("mem-bad-image", "image"), ("mem-inf-edge", "edge"), ("mem-not-sqlite", "not a visnav memory"),
              ("mem-empty-file", "not a visnav memory"), ("empty", "memory.sqlite"), ("a-file", "")]
    for mem, text in stores:
        for cmd, argv in (("navigate", nav), ("check", ["memory", "check", "--out", "{o}"]),
                          ("close-loops", ["memory", "close-loops", "--out", "{o}"]),
                          ("build-index", ["memory", "build-index", "--out", "{o}"]), ("eval-navigation", evn)):
            out.append((f"{cmd}-{mem}", [*argv, "--memory", f"{{d}}/{mem}"], text))
    out += [
        ("navigate-other-world", [*nav, "--memory", "{d}/mem-corridor"], "was built in corridor seed 2"),
        ("eval-navigation-other-world", [*evn, "--memory", "{d}/mem-corridor"], "was built in corridor seed 2"),
        ("eval-faults-other-world", [*evf, "--memory", "{d}/mem-corridor"], "was built in corridor seed 2"),
        ("eval-routes-other-world", [*rts, "--memory", "{d}/mem-corridor"], "was built in corridor seed 2"),
        ("eval-routes-no-floor-map", [*rts, "--memory", "{d}/mem"], "no floor map"),
        ("eval-routes-zero-rounds", [*rts, "--memory", "{d}/mem", "--rounds", "0"], "rounds"),
        ("eval-routes-radius-zero", [*rts, "--memory", "{d}/mem", "--set", "routes.radius_m=0"], "radius_m"),
        ("eval-localization-other-world", [*evl, "--memory", "{d}/mem-corridor"], "corridor"),
        ("eval-rooms-no-twin-rooms", [*evr, "--layout", "lab-open", "--seed", "0", "--memory", "{d}/mem"],
         "no rooms furnished alike"),
        ("eval-rooms-other-world", [*evr, "--layout", "office", "--seed", "0", "--memory", "{d}/mem"],
         "lab-open seed 0"),
        ("eval-rooms-no-memory", [*evr, "--layout", "office", "--seed", "0"], "--memory"),
        ("eval-rooms-no-truth", [*evr, "--layout", "office", "--seed", "0", "--memory", "{d}/empty"],
         "truth.json"),
        ("eval-navigation-truth-not-json", [*evn, "--memory", "{d}/mem-bad-truth"], "truth.json"),
        ("eval-faults-truth-too-short", [*evf, "--memory", "{d}/mem-short-truth"], "truth.json"),
        ("navigate-goal-99", [*nav[:-4], "--goal", "99", "--out", "{o}", "--memory", "{d}/mem"], "no view 99"),
        ("navigate-goal-file-not-image", [*nav[:-4], "--goal", "{d}/a-file", "--out", "{o}", "--memory", "{d}/mem"],
         "cannot read"),
        ("navigate-start-nan", [*nav, "--memory", "{d}/mem", "--start", "nan,0,0"], "finite"),
        ("navigate-start-far", [*nav, "--memory", "{d}/mem", "--start", "1e6,1e6,0"], "not on the free floor"),
        ("navigate-start-two-numbers", [*nav, "--memory", "{d}/mem", "--start", "1,2"], "--start"),
        ("eval-faults-unknown", [*evf, "--memory", "{d}/mem", "--faults", "lightning"], "unknown fault"),
        ("eval-faults-zero-runs", [*evf, "--memory", "{d}/mem", "--runs", "0"], "runs_per_fault"),
        ("eval-faults-blocker", [*evf, "--memory", "{d}/mem", "--set", "options.blockers=[[1.0]]"], "blocker"),
        ("eval-navigation-zero-starts", [*evn, "--memory", "{d}/mem", "--starts", "0"], ">= 1"),
        ("eval-navigation-servo-unknown", [*evn, "--memory", "{d}/mem", "--set", "navigation.servo=wall"],
         "servo must be"),
        ("eval-navigation-compare-not-result", [*evn, "--memory", "{d}/mem", "--compare", "{d}/random.toml"],
         "not an eval navigation result"),
        ("eval-navigation-compare-other-stage", [*evn, "--memory", "{d}/mem", "--compare", "{d}/results-ok/x"],
         "not an eval navigation result"),
        ("eval-navigation-compare-missing", [*evn, "--memory", "{d}/mem", "--compare", "{d}/nothing.json"],
         "not an eval navigation result"),
        ("eval-navigation-compare-other-world", [*evn, "--memory", "{d}/mem", "--compare", "{d}/nav-corridor"],
         "another world or protocol"),
        ("vpr-csv-random-bytes", [*vpr, "--ground-truth", "{d}/gt-random.csv"], "CSV"),
        ("vpr-csv-no-columns", [*vpr, "--ground-truth", "{d}/gt-no-columns.csv"], "query_file"),
        ("vpr-csv-path-outside", [*vpr, "--ground-truth", "{d}/gt-outside.csv"], "outside"),
        ("vpr-csv-unmatched", [*vpr, "--ground-truth", "{d}/gt-unmatched.csv"], "r9.png"),
        ("vpr-empty-ref", ["eval", "vpr", "--ref", "{d}/empty", "--query", "{d}/query", "--ground-truth",
                           "{d}/gt-good.csv", "--out", "{o}"], "no images"),
        ("vpr-missing-csv", [*vpr, "--ground-truth", "{d}/nothing.csv"], "does not exist"),
        ("sweep-unknown-stage", ["sweep", "--stage", "fly", "--layouts", "lab-open", "--seeds", "1", "--out", "{o}"],
         "unknown stage"),
        ("sweep-stage-without-world", ["sweep", "--stage", "eval vpr", "--layouts", "lab-open", "--seeds", "1",
                                       "--out", "{o}"], "no world to sweep"),
        ("sweep-no-seeds", ["sweep", "--stage", "world show", "--layouts", "lab-open", "--out", "{o}"], "--seeds"),
        ("sweep-dask-nobody-there", ["sweep", "--stage", "world show", "--layouts", "lab-open", "--seeds", "1",
                                     "--backend", "dask", "--address", "tcp://127.0.0.1:9", "--out", "{o}"],
         "no Dask scheduler answers"),
        ("vpr-datasets-not-a-set", ["eval", "vpr", "--datasets", "{d}/empty", "--out", "{o}"],
         "has no ref, query, ground_truth.csv"),
        ("vpr-datasets-a-file", ["eval", "vpr", "--datasets", "{d}/a-file", "--out", "{o}"], "is not a folder"),
        ("vpr-datasets-and-ref", ["eval", "vpr", "--datasets", "{d}/empty", "--ref", "{d}/ref", "--out", "{o}"],
         "not both"),
        ("vpr-unknown-method", [*vpr, "--ground-truth", "{d}/gt-good.csv", "--methods", "telepathy"],
         "unknown vpr methods"),
        ("vpr-truncated-jpeg", ["eval", "vpr", "--ref", "{d}/ref", "--query", "{d}/query-cut", "--ground-truth",
                                "{d}/gt-cut.csv", "--out", "{o}"], "q0.jpg"),
        ("vpr-one-pixel-image", ["eval", "vpr", "--ref", "{d}/ref", "--query", "{d}/query-tiny", "--ground-truth",
                                 "{d}/gt-tiny.csv", "--out", "{o}"], "q0.png"),
        ("homography-H-is-a-folder", [*hom, "--dataset", "{d}/hp-folder"], "H1to2p"),
        ("homography-H-all-nan", [*hom, "--dataset", "{d}/hp-nan"], "not a homography"),
        ("homography-H-all-zero", [*hom, "--dataset", "{d}/hp-zero"], "not a homography"),
        ("homography-H-text", [*hom, "--dataset", "{d}/hp-text"], "3x3"),
        ("homography-one-pixel-images", [*hom, "--dataset", "{d}/hp-tiny"], "need 16 px"),
        ("homography-no-dataset", [*hom, "--dataset", "{d}/nothing"], "does not exist"),
        ("explore-unknown-layout", ["explore", "--layout", "moon", "--out", "{o}"], "unknown layout"),
        ("explore-negative-seed", ["explore", "--layout", "lab-open", "--seed", "-3", "--out", "{o}"], "seed"),
        ("explore-tiny-camera", ["explore", "--layout", "lab-open", "--width", "5", "--out", "{o}"], "16"),
        ("explore-huge-camera", ["explore", "--layout", "lab-open", "--width", "100000", "--out", "{o}"],
         "larger than the supported"),
        ("explore-door-width", ["explore", "--layout", "corridor", "--door-width", "9", "--out", "{o}"],
         "door width"),
        ("explore-set-unknown-key", ["explore", "--layout", "lab-open", "--set", "warp_drive=1", "--out", "{o}"],
         "warp_drive"),
        ("explore-set-wrong-type", ["explore", "--layout", "lab-open", "--set", "seed=seven", "--out", "{o}"],
         "seed"),
        ("explore-set-no-equals", ["explore", "--layout", "lab-open", "--set", "seed", "--out", "{o}"], "="),
        ("explore-config-random", ["explore", "--layout", "lab-open", "--config", "{d}/random.toml", "--out", "{o}"],
         "random.toml"),
        ("explore-config-unknown-key", ["explore", "--layout", "lab-open", "--config", "{d}/unknown-key.toml",
                                        "--out", "{o}"],
         "teleport"),
        ("explore-config-wrong-type", ["explore", "--layout", "lab-open", "--config", "{d}/wrong-type.toml",
                                       "--out", "{o}"], "seed"),
        ("explore-config-missing", ["explore", "--layout", "lab-open", "--config", "{d}/nothing.toml",
                                    "--out", "{o}"], "nothing.toml"),
        ("explore-config-other-stage", ["explore", "--layout", "lab-open", "--config",
                                        "{d}/result-of-another.json", "--out", "{o}"], "bench sim"),
        ("explore-no-layout", ["explore", "--out", "{o}"], "layout"),
        ("bench-out-under-a-file", ["bench", "geometry", "--configs", "5", "--out", "{d}/a-file/sub"],
         "not a folder"),
        ("bench-json-is-a-folder", ["bench", "geometry", "--configs", "5", "--json", "{d}/empty"], "is a folder"),
        ("bench-memory-huge", ["bench", "memory", "--sizes", "100000000", "--out", "{o}"], "sizes"),
        ("world-show-unknown-lighting", ["world", "show", "--layout", "lab-open", "--lighting", "disco",
                                         "--out", "{o}"], "lighting"),
        ("docs-results-missing", ["docs", "results", "--results", "{d}/nothing", "--out", "{o}/results.md"],
         "nothing"),
        ("unknown-command", ["fly", "--to", "moon"], "invalid choice"),
        ("navigate-rerun-not-rrd", [*nav, "--memory", "{d}/mem", "--rerun", "{o}/live.txt"], ".rrd"),
        ("reproduce-unknown-step", ["reproduce", "--steps", "ch9-teleport", "--out", "{o}"], "unknown reproduce"),
        ("reproduce-missing-data", ["reproduce", "--data", "{d}/nothing", "--out", "{o}"], "does not exist"),
        ("reproduce-negative-workers", ["reproduce", "--workers", "-1", "--out", "{o}"], "workers"),
        ("reproduce-no-out", ["reproduce", "--quick"], "--out"),
        ("report-no-results", ["report", "{d}/empty"], "no result.json"),
        ("report-missing-folder", ["report", "{d}/nothing"], "not a folder"),
        ("report-out-is-a-folder", ["report", "{d}/results-ok", "--out", "{d}/empty"], "is a folder"),
        ("servo-nonrigid-slow-camera", ["eval", "servo-nonrigid", "--track-hz", "5", "--out", "{o}"], "track_hz"),
        ("servo-essential-negative-noise", ["eval", "servo-essential", "--noise", "-1", "--out", "{o}"], "noise"),
        ("eval-navigation-unknown-servo", [*evn, "--memory", "{d}/mem", "--servo", "telepathy"], "invalid choice"),
        ("servo-visibility-negative-goals", ["eval", "servo-visibility", "--goals", "-1", "--out", "{o}"], "goals"),
        ("servo-visibility-unknown-layout", ["eval", "servo-visibility", "--layout", "castle", "--out", "{o}"],
         "castle"),
        ("planning-negative-noise", ["eval", "planning", "--noise", "-1", "--out", "{o}"], "noise"),
        ("learn-no-memory", [*lrn], "--memory"),
        ("learn-other-world", [*lrn, "--memory", "{d}/mem-corridor"], "was built in corridor seed 2"),
        ("learn-bad-schedule", [*lrn, "--memory", "{d}/mem", "--schedule", "{d}/schedule-bad.txt"], "line 2"),
        ("learn-empty-schedule", [*lrn, "--memory", "{d}/mem", "--schedule", "{d}/schedule-empty.txt"],
         "no condition"),
        ("learn-missing-schedule", [*lrn, "--memory", "{d}/mem", "--schedule", "{d}/nothing.txt"], "nothing.txt"),
        ("learn-zero-passes", [*lrn, "--memory", "{d}/mem", "--passes", "0"], "passes"),
        ("learn-budget-below-one", [*lrn, "--memory", "{d}/mem", "--set", "learning.budget=0.5"], "budget"),
        ("learn-not-a-store", [*lrn, "--memory", "{d}/mem-not-sqlite"], "not a visnav memory"),
    ]
    return out


CASES = _cases()


def _digest(folder):
    """Every file's SHA-256. SQLite's own housekeeping is left out: the
    ``-shm`` index that readers update, and an empty ``-wal`` log that a
    read-only open of a WAL store creates (it holds no data)."""
    return {p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file() and not p.name.endswith("-shm")
            and not (p.name.endswith("-wal") and p.stat().st_size == 0)}


@pytest.mark.parametrize(("argv", "text"), [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_a_bad_input_gets_one_line_exit_2_and_changes_nothing(inputs, tmp_path, capsys, argv, text):
    before = _digest(inputs)
    out = tmp_path / "out"
    args = [a.replace("{d}", str(inputs)).replace("{o}", str(out)) for a in argv]
    try:
        rc = main(["--quiet", *args])
    except SystemExit as exc:  # argparse
        rc = exc.code
    err = capsys.readouterr().err.strip()
    assert rc == 2, err
    assert len(err.splitlines()) == 1 and err.startswith("visnav: error: ") and "Traceback" not in err, err
    assert text in err, err
    assert _digest(inputs) == before, "an input changed"
    assert not out.exists(), f"output left behind: {sorted(p.name for p in out.rglob('*'))}"


def test_the_battery_covers_every_kind_of_bad_input():
    kinds = {"store": "mem-", "output path": "bench-", "image set": "vpr-", "dataset": "homography-",
             "world": "other-world", "numbers": "start-", "config": "config-"}
    ids = [c[0] for c in CASES]
    assert all(any(k in i for i in ids) for k in kinds.values())
    assert len(CASES) >= 90
