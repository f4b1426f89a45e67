"""The command line: bad input gives one clear line and exit code 2."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest


def _run(*args, env=None, timeout=300):
    e = dict(os.environ)
    if env:
        e.update(env)
    return subprocess.run([sys.executable, "-m", "visnav.cli", *args], capture_output=True, text=True, env=e, timeout=timeout)


def _one_error_line(proc):
    assert proc.returncode == 2, proc.stderr
    lines = [l for l in proc.stderr.splitlines() if l.strip() and not l.startswith("[")]
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("visnav: error:")
    assert "Traceback" not in proc.stderr
    return lines[0]


def test_help_lists_the_commands():
    proc = _run("--help")
    assert proc.returncode == 0
    for cmd in ("demo", "world", "bench"):
        assert cmd in proc.stdout


def test_unknown_layout(tmp_path):
    line = _one_error_line(_run("world", "show", "--layout", "kitchen", "--out", str(tmp_path)))
    assert "unknown layout 'kitchen'" in line


@pytest.mark.parametrize("size", [("5", "4"), ("100000", "240"), ("0", "0")])
def test_impossible_resolution(tmp_path, size):
    line = _one_error_line(_run("world", "show", "--layout", "corridor", "--width", size[0], "--height", size[1], "--out", str(tmp_path)))
    assert "resolution" in line


def test_bad_arguments():
    _one_error_line(_run("frobnicate"))
    _one_error_line(_run("world", "show", "--layout", "corridor"))  # --out missing
    _one_error_line(_run("world", "show", "--layout", "corridor", "--seed", "x", "--out", "o"))


def test_no_gl_is_one_line(tmp_path):
    # hide every EGL driver from libglvnd and ask for no other backend: no GL here
    proc = _run("world", "show", "--layout", "corridor", "--out", str(tmp_path),
                env={"MUJOCO_GL": "egl", "__EGL_VENDOR_LIBRARY_FILENAMES": str(tmp_path / "none.json")})
    line = _one_error_line(proc)
    assert "cannot render" in line and "install" in line


def test_world_show_writes_pictures(tmp_path, gl_backend):
    proc = _run("--quiet", "world", "show", "--layout", "lab-open", "--seed", "3", "--out", str(tmp_path))
    assert proc.returncode == 0, proc.stderr
    for name in ("map.png", "overview.png", "view_pan000.png", "view_pan180.png", "labels_front.png", "world.json"):
        assert (tmp_path / name).stat().st_size > 1000, name
    meta = json.loads((tmp_path / "world.json").read_text())
    assert meta["layout"] == "lab-open" and 30 <= meta["floor_area_m2"] <= 80


def test_bench_sim_writes_the_keys(tmp_path, gl_backend):
    out = tmp_path / "b.json"
    proc = _run("--quiet", "bench", "sim", "--json", str(out), "--frames", "20")
    assert proc.returncode == 0, proc.stderr
    res = json.loads(out.read_text())
    for key in ("render_fps_320x240", "render_fps_640x480", "physics_steps_per_s"):
        assert res[key] > 0


def test_new_commands_refuse_bad_input(tmp_path):
    assert "unknown layout" in _one_error_line(_run("explore", "--layout", "moon", "--out", str(tmp_path)))
    _one_error_line(_run("explore", "--layout", "corridor", "--out", str(tmp_path), "--strategy", "random"))
    assert "unknown layout" in _one_error_line(_run("eval", "localization", "--layout", "moon", "--seed", "1",
                                                     "--json", str(tmp_path / "l.json")))
    assert "sizes" in _one_error_line(_run("bench", "memory", "--json", str(tmp_path / "m.json"), "--sizes", "a,b"))
    assert ">= 10" in _one_error_line(_run("bench", "memory", "--json", str(tmp_path / "m.json"), "--sizes", "5"))
    notes = tmp_path / "notes.txt"
    notes.write_text("keep me")
    line = _one_error_line(_run("eval", "localization", "--layout", "corridor", "--seed", "1", "--memory", str(tmp_path),
                                "--json", str(tmp_path / "l.json")))
    assert "truth.json" in line and notes.read_text() == "keep me"


def test_close_loops_refuses_what_is_not_a_memory_and_leaves_it_alone(tmp_path):
    assert "no memory" in _one_error_line(_run("memory", "close-loops", "--memory", str(tmp_path / "none")))
    notes = tmp_path / "notes.txt"
    notes.write_text("keep me")
    assert "not a visnav memory" in _one_error_line(_run("memory", "close-loops", "--memory", str(notes)))
    assert notes.read_text() == "keep me"


def test_fault_options_are_checked(tmp_path):
    assert "door width" in _one_error_line(_run("world", "show", "--layout", "corridor", "--door-width", "5",
                                                 "--out", str(tmp_path)))


def test_navigation_commands_refuse_bad_input(tmp_path):
    import numpy as np

    from visnav.geometry.camera import intrinsics_from_hfov
    from visnav.memory.experience import VisualExperience

    mem = tmp_path / "mem"
    mem.mkdir()
    img = np.random.default_rng(0).integers(0, 255, (240, 320, 3), dtype=np.uint8)
    with VisualExperience.create(mem / "memory.sqlite", intrinsics_from_hfov(320, 240, np.radians(60)),
                                 metadata={"layout": "lab-open", "seed": 0}) as exp:
        exp.add_view(img, [0.0, 0.0, 0.0])
    before = (mem / "memory.sqlite").read_bytes()
    nav = ("navigate", "--layout", "lab-open", "--seed", "0", "--out", str(tmp_path / "o"))
    assert "no view 99" in _one_error_line(_run(*nav, "--memory", str(mem), "--goal", "99"))
    notes = tmp_path / "notes.txt"
    notes.write_text("not an image")
    assert "cannot read" in _one_error_line(_run(*nav, "--memory", str(mem), "--goal", str(notes)))
    assert "neither a view id" in _one_error_line(_run(*nav, "--memory", str(mem), "--goal", "nowhere.png"))
    assert "--start" in _one_error_line(_run(*nav, "--memory", str(mem), "--goal", "1", "--start", "1,2"))
    assert "finite" in _one_error_line(_run(*nav, "--memory", str(mem), "--goal", "1", "--start", "nan,0,0"))
    assert "not on the free floor" in _one_error_line(_run(*nav, "--memory", str(mem), "--goal", "1",
                                                           "--start", "1e6,1e6,0"))
    assert not (tmp_path / "o").exists()  # a failed run leaves no empty folder
    assert "no memory.sqlite" in _one_error_line(_run(*nav, "--memory", str(tmp_path / "o"), "--goal", "1"))
    line = _one_error_line(_run("navigate", "--layout", "corridor", "--seed", "2", "--out", str(tmp_path / "o"),
                                "--memory", str(mem), "--goal", "1"))
    assert "was built in lab-open seed 0" in line
    ev = ("eval", "navigation", "--layout", "lab-open", "--seed", "0", "--json", str(tmp_path / "n.json"))
    assert "truth.json" in _one_error_line(_run(*ev, "--memory", str(mem)))
    assert ">= 1" in _one_error_line(_run(*ev, "--memory", str(mem), "--starts", "0"))
    ef = ("eval", "faults", "--layout", "lab-open", "--seed", "0", "--memory", str(mem), "--json", str(tmp_path / "f.json"))
    assert "unknown fault lightning" in _one_error_line(_run(*ef, "--faults", "none", "lightning"))
    assert "runs_per_fault" in _one_error_line(_run(*ef, "--runs", "0"))
    assert "blocker" in _one_error_line(_run(*ef, "--set", "options.blockers=[[1.0]]"))
    assert "truth.json" in _one_error_line(_run(*ef))
    assert not (tmp_path / "f.json").exists()
    assert (mem / "memory.sqlite").read_bytes() == before and notes.read_text() == "not an image"


def test_versions_does_not_import_mujoco():
    """Result JSONs list library versions; reading them must not import
    mujoco before the GL backend is chosen (that broke later rendering)."""
    code = "import sys; from visnav.experiments.common import versions; v = versions(); " \
           "assert 'mujoco' not in sys.modules; assert v['numpy'] and v['cv2'], v"
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)


def test_memory_check_passes_a_sound_memory_and_refuses_a_damaged_one(tmp_path):
    import numpy as np

    from visnav.geometry.camera import intrinsics_from_hfov
    from visnav.memory.experience import VisualExperience

    mem = tmp_path / "mem"
    rng = np.random.default_rng(0)
    with VisualExperience.create(mem / "memory.sqlite", intrinsics_from_hfov(320, 240, np.radians(60))) as exp:
        for i in range(2):
            exp.add_view(rng.integers(0, 255, (240, 320, 3), dtype=np.uint8), [float(i), 0.0, 0.0], place=i)
    before = (mem / "memory.sqlite").read_bytes()
    proc = _run("--quiet", "memory", "check", "--memory", str(mem))
    assert proc.returncode == 0 and "is sound" in proc.stdout and "2 views" in proc.stdout, proc.stderr
    assert (mem / "memory.sqlite").read_bytes() == before  # checking reads only
    damaged = bytearray(before)
    damaged[len(damaged) // 2: len(damaged) // 2 + 4096] = b"\xff" * 4096
    (tmp_path / "bad.sqlite").write_bytes(bytes(damaged))
    line = _one_error_line(_run("memory", "check", "--memory", str(tmp_path / "bad.sqlite"), "--out", str(tmp_path / "o")))
    assert "damaged" in line or "corrupt" in line or "not" in line


@pytest.mark.slow
def test_a_long_command_is_never_silent_for_20_seconds(tmp_path, gl_backend):
    """A short exploration from the command line: the time between two lines
    on stderr (and from the start to the first, from the last to the end)
    stays under 20 s, and its lines say what is being done."""
    import time

    cmd = [sys.executable, "-m", "visnav.cli", "explore", "--layout", "lab-open", "--seed", "2", "--set",
           "explorer.max_sim_time_s=40", "--set", "training_views_per_world=6", "--out", str(tmp_path / "ex")]
    t0 = time.monotonic()
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    stamps, lines = [t0], []
    for line in proc.stderr:
        stamps.append(time.monotonic())
        lines.append(line.strip())
    proc.wait(timeout=900)
    stamps.append(time.monotonic())
    assert proc.returncode == 0, "\n".join(lines[-20:])
    gaps = np.diff(stamps)
    assert gaps.max() < 20.0, (gaps.max(), lines)
    text = "\n".join(lines)
    assert "floor classifier" in text and "exploring lab-open seed 2" in text and "coverage" in text


def test_output_paths_are_checked_before_any_work(tmp_path):
    """--out under a file, --json naming a folder, an unwritable folder: one line each, before any work
    (bench geometry would take a while), and nothing is left behind."""
    afile = tmp_path / "a-file"
    afile.write_text("keep me")
    assert "not a folder" in _one_error_line(_run("bench", "geometry", "--configs", "5", "--out", str(afile / "sub")))
    (tmp_path / "adir").mkdir()
    assert "is a folder" in _one_error_line(_run("bench", "geometry", "--configs", "5", "--json", str(tmp_path / "adir"),
                                                 "--out", str(tmp_path / "o")))
    if os.geteuid() != 0:  # root writes anywhere
        ro = tmp_path / "ro"
        ro.mkdir(mode=0o500)
        assert "not writable" in _one_error_line(_run("bench", "geometry", "--out", str(ro / "x")))
    assert afile.read_text() == "keep me" and not (tmp_path / "o").exists()
