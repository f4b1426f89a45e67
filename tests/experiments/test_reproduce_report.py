"""``visnav reproduce`` and ``visnav report``: steps run in worker processes,
a failed step is reported while the others run, a step done before with the
same config and code is kept, and the page renders in headless Chromium with
every image and the result files' numbers."""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from visnav.cli import main
from visnav.errors import InvalidInputError
from visnav.experiments import reproduce as rp
from visnav.experiments.report import render_report, write_report
from visnav.experiments.results_doc import FORMATS
from visnav.experiments.stages import BenchGeometryConfig, HomographyEvalConfig, ReproduceConfig

CHROMIUM, CHROMEDRIVER = shutil.which("chromium"), shutil.which("chromedriver")


@pytest.fixture(scope="module")
def reproduced(tmp_path_factory):
    """A reproduction of one real step (the decomposition benchmark), one
    that fails while running (an image folder with no images) and one
    skipped for want of data, with the code version fixed so that a second
    run can take the first's results."""
    root = tmp_path_factory.mktemp("rep")
    empty = root.parent / "no-images"
    empty.mkdir(exist_ok=True)
    mp = pytest.MonkeyPatch()
    mp.setattr(rp, "code_version", lambda: "test-code")
    mp.setitem(rp.STEPS, "test-decomposition", rp.Step(
        "test-decomposition", "bench geometry", "App. B: decomposition",
        lambda quick, r, d: BenchGeometryConfig(configs=40), target="right on nearly every configuration"))
    mp.setitem(rp.STEPS, "test-broken", rp.Step(
        "test-broken", "eval homography", "a step whose data is broken",
        lambda quick, r, d: HomographyEvalConfig(dataset=str(empty))))
    mp.setitem(rp.STEPS, "test-no-data", rp.Step(
        "test-no-data", "eval homography", "a step whose data is absent", lambda quick, r, d: (rp.SKIP, "no data")))
    mp.setitem(rp.STEPS, "test-after-broken", rp.Step(
        "test-after-broken", "bench geometry", "needs the broken one",
        lambda quick, r, d: BenchGeometryConfig(configs=40), needs=("test-broken",)))
    steps = ("test-decomposition", "test-broken", "test-no-data", "test-after-broken")
    cfg = ReproduceConfig(quick=True, workers=2, steps=steps)
    first = rp.reproduce(cfg, root, progress=False)
    second = rp.reproduce(cfg, root, progress=False)
    yield root, first, second
    mp.undo()


def test_a_failed_step_is_recorded_and_the_others_still_run(reproduced):
    root, first, _ = reproduced
    st = first["steps"]
    assert st["test-decomposition"]["status"] == "done"
    assert (root / "test-decomposition" / "result.json").is_file()
    assert st["test-broken"]["status"] == "failed" and "img1" in st["test-broken"]["error"]
    assert st["test-no-data"]["status"] == "skipped" and st["test-no-data"]["error"] == "no data"
    assert st["test-after-broken"]["status"] == "not run" and "test-broken" in st["test-after-broken"]["error"]
    assert st["ch3-exploration"]["status"] == "not chosen"
    assert json.loads((root / "reproduce.json").read_text())["steps"]["test-broken"]["status"] == "failed"


def test_a_step_done_with_the_same_config_and_code_is_not_run_again(reproduced, tmp_path):
    root, first, second = reproduced
    assert second["steps"]["test-decomposition"]["status"] == "reused"
    assert second["steps"]["test-broken"]["status"] == "failed"  # a failed step is tried again
    env = json.loads((root / "test-decomposition" / "result.json").read_text())
    assert env["config"]["configs"] == 40
    assert not rp._done_before(root / "test-decomposition", "bench geometry", env["config"], "other-code",
                               second["steps"]["test-decomposition"])
    changed = {**env["config"], "configs": 41}
    assert not rp._done_before(root / "test-decomposition", "bench geometry", changed, "test-code",
                               {"status": "done", "code": "test-code"})
    assert not rp._done_before(root / "test-decomposition", "bench geometry", env["config"], "abc+changes",
                               {"status": "done", "code": "abc+changes"})


def test_the_report_has_every_step_with_its_status_numbers_and_command(reproduced):
    root, _, _ = reproduced
    page = render_report(root)
    for name in ("test-decomposition", "test-broken", "test-no-data", "test-after-broken", "ch3-exploration"):
        assert f'id="{name}"' in page
    env = json.loads((root / "test-decomposition" / "result.json").read_text())
    for q, v, t in FORMATS["bench geometry"](env["metrics"]):
        assert f"<td>{q}</td>" in page.replace("&#x27;", "'") and v in page
    assert "visnav bench geometry --config" in page and "has no img1 image" in page
    assert "Target: right on nearly every configuration" in page


def test_report_refuses_a_folder_with_no_results_or_of_another_version(tmp_path, capsys):
    with pytest.raises(InvalidInputError, match="no result.json"):
        render_report(tmp_path)
    (tmp_path / "x").mkdir()
    (tmp_path / "x" / "result.json").write_text(json.dumps({"stage": "explore", "metrics": {}, "envelope_version": 99}))
    assert main(["report", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "result format 99" in err[0]
    assert not (tmp_path / "report.html").exists()


def test_reproduce_refuses_unknown_steps_before_any_work(tmp_path, capsys):
    assert main(["reproduce", "--steps", "no-such-step", "--out", str(tmp_path / "r")]) == 2
    assert "unknown reproduce steps" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


@pytest.mark.skipif(not (CHROMIUM and CHROMEDRIVER),
                    reason="Chromium and ChromeDriver are not installed (scripts/test.sh installs Debian's chromium "
                           "and chromium-driver where apt-get can)")
def test_the_report_renders_in_headless_chromium_with_every_image_and_no_console_error(reproduced, tmp_path):
    import cv2  # noqa: PLC0415
    from selenium import webdriver  # noqa: PLC0415
    from selenium.webdriver.chrome.service import Service  # noqa: PLC0415
    from selenium.webdriver.common.by import By  # noqa: PLC0415

    root, _, _ = reproduced
    # a figure to embed: the page must load it from its own bytes
    png = root / "test-decomposition" / "figure.png"
    img = np.zeros((60, 90, 3), np.uint8)
    img[:, :45] = (40, 160, 220)
    cv2.imwrite(str(png), img)
    res = root / "test-decomposition" / "result.json"
    env = json.loads(res.read_text())
    env["figures"] = ["figure.png"]
    res.write_text(json.dumps(env))
    page = write_report(root)
    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for flag in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync",
                 f"--user-data-dir={tmp_path / 'profile'}", "--window-size=1200,900"):
        opts.add_argument(flag)
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    driver = webdriver.Chrome(service=Service(executable_path=CHROMEDRIVER), options=opts)
    try:
        driver.get(Path(page).as_uri())
        images = driver.find_elements(By.TAG_NAME, "img")
        assert len(images) == 1
        assert all(driver.execute_script("return arguments[0].complete && arguments[0].naturalWidth > 0", im)
                   for im in images)
        errors = [e for e in driver.get_log("browser") if e["level"] == "SEVERE"]
        assert errors == []
        cells = [[c.text for c in row.find_elements(By.TAG_NAME, "td")]
                 for row in driver.find_elements(By.CSS_SELECTOR, "#test-decomposition table.results tr")][1:]
        want = [list(r) for r in FORMATS["bench geometry"](env["metrics"])]
        assert cells == want
        shot = cv2.imdecode(np.frombuffer(driver.get_screenshot_as_png(), np.uint8), cv2.IMREAD_GRAYSCALE)
        assert shot is not None and shot.std() > 5  # not a blank page
    finally:
        driver.quit()
