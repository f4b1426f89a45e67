"""Stages: one result envelope, configs from files and --set, runs repeated from their own result file."""

import json
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from skimage import data

ENVELOPE = {"stage", "envelope_version", "config_type", "config", "seeds", "versions", "git_commit", "started_utc",
            "finished_utc", "wall_time_s", "metrics", "figures"}


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "visnav.cli", "--quiet", *args], capture_output=True, text=True,
                          timeout=300, env=dict(os.environ))


def _one_error_line(proc):
    assert proc.returncode == 2, proc.stderr
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("visnav: error:") and "Traceback" not in proc.stderr, proc.stderr
    return lines[0]


@pytest.fixture
def pair_dataset(tmp_path):
    """One Oxford-format pair: a photograph and its image under a known homography."""
    d = tmp_path / "pair"
    d.mkdir()
    img = cv2.cvtColor(data.astronaut(), cv2.COLOR_RGB2GRAY)[::2, ::2]
    H = np.array([[0.95, 0.05, 8.0], [-0.04, 0.97, 5.0], [1e-5, 2e-5, 1.0]])
    cv2.imwrite(str(d / "img1.png"), img)
    cv2.imwrite(str(d / "img2.png"), cv2.warpPerspective(img, H, img.shape[::-1]))
    (d / "H1to2p").write_text("\n".join(" ".join(f"{v:.8f}" for v in row) for row in H) + "\n")
    return d


def test_a_stage_writes_the_envelope_and_repeats_from_it(tmp_path, pair_dataset):
    out = tmp_path / "hom"
    proc = _cli("eval", "homography", "--dataset", str(pair_dataset), "--no-affine", "--set", "detector=orb",
                "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().endswith(str(out / "result.json"))
    env = json.loads((out / "result.json").read_text())
    assert set(env) == ENVELOPE and env["stage"] == "eval homography"
    assert env["config"] == {"dataset": str(pair_dataset), "detector": "orb", "affine": False}
    assert env["metrics"]["pairs"][0]["success"] and env["versions"]["cv2"]
    again = tmp_path / "again"
    proc = _cli("eval", "homography", "--config", str(out / "result.json"), "--out", str(again))
    assert proc.returncode == 0, proc.stderr
    env2 = json.loads((again / "result.json").read_text())
    assert env2["config"] == env["config"]
    strip = [{k: v for k, v in p.items() if k != "seconds"} for p in env["metrics"]["pairs"]]
    assert [{k: v for k, v in p.items() if k != "seconds"} for p in env2["metrics"]["pairs"]] == strip


def test_the_legacy_json_flag_still_writes_the_metrics(tmp_path, pair_dataset):
    proc = _cli("eval", "homography", "--dataset", str(pair_dataset), "--no-affine", "--json", str(tmp_path / "h.json"))
    assert proc.returncode == 0, proc.stderr
    metrics = json.loads((tmp_path / "h.json").read_text())
    env = json.loads((tmp_path / "h" / "result.json").read_text())
    assert metrics == env["metrics"]


@pytest.mark.parametrize("bad, says", [
    (("--set", "detektor=orb"), "unknown config key 'detektor'"),
    (("--set", "affine=maybe"), "affine: expected true or false"),
    (("--set", "novalue"), "--set takes section.field=value"),
])
def test_a_bad_config_key_or_value_is_one_line(tmp_path, pair_dataset, bad, says):
    line = _one_error_line(_cli("eval", "homography", "--dataset", str(pair_dataset), *bad, "--out", str(tmp_path / "o")))
    assert says in line
    assert not (tmp_path / "o").exists()  # nothing was written


def test_a_bad_key_names_the_valid_ones(tmp_path):
    line = _one_error_line(_cli("explore", "--layout", "corridor", "--set", "explorer.speed=3", "--out", str(tmp_path)))
    assert "unknown config key 'explorer.speed'" in line and "strategy" in line


def _config(argv):
    from visnav.cli import build_parser, stage_config

    return stage_config(build_parser().parse_args(argv))


def test_config_files_flags_and_set_for_explore_navigate_and_the_evals(tmp_path):
    toml = tmp_path / "c.toml"
    toml.write_text('layout = "lab-open"\nseed = 4\n[robot.camera]\nwidth = 640\nheight = 480\n'
                    '[options]\nlighting = "dim"\n')
    cfg = _config(["explore", "--config", str(toml), "--seed", "7", "--strategy", "information-gain",
                   "--set", "explorer.max_leg_m=1.5"])
    assert (cfg.layout, cfg.seed, cfg.robot.camera.width, cfg.options.lighting) == ("lab-open", 7, 640, "dim")
    assert cfg.explorer.strategy == "information-gain" and cfg.explorer.max_leg_m == 1.5
    cfg = _config(["navigate", "--config", str(toml), "--memory", "m", "--goal", "3", "--start", "1,2,0.5",
                   "--set", "navigation.follow.cruise_speed_m_s=0.2"])
    assert cfg.start == (1.0, 2.0, 0.5) and cfg.navigation.follow.cruise_speed_m_s == 0.2 and cfg.robot.camera.height == 480
    nav = tmp_path / "n.toml"
    nav.write_text('layout = "corridor"\ndestinations = 2\n[navigation]\nweight = "time_s"\n')
    cfg = _config(["eval", "navigation", "--config", str(nav), "--starts", "3"])
    assert (cfg.layout, cfg.destinations, cfg.starts_per_destination, cfg.navigation.weight) == ("corridor", 2, 3,
                                                                                               "time_s")
    cfg = _config(["eval", "localization", "--layout", "lab-open", "--seed", "2", "--set", "eigen_sweep=[8, 9]",
                   "--set", "teach.waypoints=5"])
    assert cfg.eigen_sweep == (8, 9) and cfg.teach.waypoints == 5
    cfg = _config(["bench", "memory", "--sizes", "100,200"])
    assert cfg.sizes == (100, 200)
    from visnav.errors import InvalidInputError

    with pytest.raises(InvalidInputError, match="needs --layout"):
        _config(["explore", "--out", "x"])
    with pytest.raises(InvalidInputError, match="unknown config key 'wander.targetz'"):  # the typo, not what is missing
        _config(["learn", "--set", "wander.targetz=8"])
    with pytest.raises(InvalidInputError, match="seeds.1.: expected an integer"):
        _config(["eval", "exploration", "--set", 'seeds=[1, "two"]'])


def test_the_shipped_office_config_is_the_office_command_of_the_readme():
    """examples/office-explore.toml holds the explorer settings of a floor of
    rooms; the README runs it, and its settings are those of the ``--set`` form."""
    root = Path(__file__).resolve().parents[2]
    cfg = _config(["explore", "--config", str(root / "examples" / "office-explore.toml"), "--seed", "7"])
    sets = ["online_correction=true", "continuous_drive=true", "min_visible_unknown_m2=1.0",
            "transit_unknown_m2=1.0", "failures_to_give_up=3", "max_sim_time_s=3600", "tight_passages=true",
            "reachable_goals=true"]
    long = _config(["explore", "--layout", "office", "--seed", "7", *[a for s in sets for a in ("--set", f"explorer.{s}")]])
    assert cfg == long and cfg.layout == "office" and cfg.explorer != type(cfg.explorer)()
    cfg.explorer.validate()
    assert "examples/office-explore.toml" in (root / "README.md").read_text()


def test_the_results_page_is_generated_from_result_files(tmp_path, pair_dataset):
    results = tmp_path / "results"
    assert _cli("eval", "homography", "--dataset", str(pair_dataset), "--no-affine",
                "--out", str(results / "homography")).returncode == 0
    page = tmp_path / "results.md"
    proc = _cli("docs", "results", "--results", str(results), "--out", str(page))
    assert proc.returncode == 0, proc.stderr
    text = page.read_text()
    env = json.loads((results / "homography" / "result.json").read_text())
    assert "## eval homography" in text and "From `homography/result.json`." in text
    assert f"{env['metrics']['median_corner_error_px']:.2f} px" in text
    assert "do not edit by hand" in text


def test_the_results_page_refuses_an_empty_folder_or_a_foreign_file(tmp_path):
    assert "no result.json" in _one_error_line(_cli("docs", "results", "--results", str(tmp_path),
                                                    "--out", str(tmp_path / "r.md")))
    (tmp_path / "old").mkdir()
    (tmp_path / "old" / "result.json").write_text(json.dumps({"stage": "x", "metrics": {}, "envelope_version": 0}))
    assert "result format 0" in _one_error_line(_cli("docs", "results", "--results", str(tmp_path),
                                                     "--out", str(tmp_path / "r.md")))
    assert not (tmp_path / "r.md").exists()


@pytest.mark.parametrize("damage, says", [
    ("folder", "is not a file"), ("nan", "not a homography"), ("zero", "not a homography"),
    ("bytes", "not a 3x3 matrix"), ("tiny", "need 16 px"),
])
def test_a_damaged_homography_dataset_is_one_line(tmp_path, pair_dataset, damage, says):
    h = pair_dataset / "H1to2p"
    if damage == "folder":
        h.unlink()
        h.mkdir()
    elif damage == "nan":
        h.write_text("nan nan nan\nnan nan nan\nnan nan nan\n")
    elif damage == "zero":
        h.write_text("0 0 0\n0 0 0\n0 0 0\n")
    elif damage == "bytes":
        h.write_bytes(bytes(range(256)))
    else:
        cv2.imwrite(str(pair_dataset / "img2.png"), np.zeros((1, 1), np.uint8))
    line = _one_error_line(_cli("eval", "homography", "--dataset", str(pair_dataset), "--no-affine",
                                "--out", str(tmp_path / "o")))
    assert says in line and not (tmp_path / "o").exists()


def test_the_committed_results_render_with_their_own_tables():
    """Every result file kept in results/ renders with its stage's table, not
    the generic fallback (a renamed metric would otherwise slip by)."""
    from pathlib import Path

    from visnav.experiments.results_doc import FORMATS, collect_results

    root = Path(__file__).resolve().parents[2] / "results"
    if not root.is_dir():
        pytest.skip("no results/ folder beside the tests (an installed copy)")
    for path, env in collect_results(root):
        fmt = FORMATS.get(env["stage"])
        assert fmt is not None, f"{path}: no table for stage {env['stage']!r}"
        rows = fmt(env["metrics"])  # raises on a metric the table expects and the file lacks
        assert rows and all(len(r) == 3 for r in rows), path
