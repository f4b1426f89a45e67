"""Robust fits are functions of their input: the same in one process and a fresh one, after other fits
have drawn from OpenCV's generator, and with one or two OpenCV threads."""

import json
import subprocess
import sys

SCRIPT = """
import json, sys
import cv2, numpy as np
from visnav.geometry.estimation import estimate_homography
from visnav.vision.birdseye import BirdsEye, BirdsEyeConfig, FloorMatcher

def fits(threads):
    cv2.setNumThreads(threads)
    rng = np.random.default_rng(7)
    a = rng.uniform(0, 300, (80, 2))
    H = np.array([[1.02, 0.03, 4.0], [-0.02, 0.98, 2.0], [1e-5, 0.0, 1.0]])
    h = np.c_[a, np.ones(len(a))] @ H.T
    b = h[:, :2] / h[:, 2:] + rng.normal(0, 0.4, (80, 2))
    b[:25] = rng.uniform(0, 300, (25, 2))  # outliers
    cv2.randu(np.zeros((50, 50), np.uint8), 0, 255)  # another user of OpenCV's generator
    fit = estimate_homography(a, b, method="ransac", threshold_px=1.0)
    K = np.array([[277.0, 0, 159.5], [0, 277.0, 119.5], [0, 0, 1]])
    eye = BirdsEye(K, 320, 240, 0.5, 0.26, BirdsEyeConfig())
    tex = (rng.uniform(0, 255, (240, 320, 3))).astype(np.uint8)
    tex = cv2.GaussianBlur(tex, (5, 5), 1.0)
    shifted = np.roll(tex, 6, axis=1)
    reg = FloorMatcher(eye).register("v", tex, shifted)
    return [fit.H.round(12).tolist(), int(fit.n_inliers),
            None if reg.pose is None else np.round(reg.pose, 12).tolist(), int(reg.inliers)]

print(json.dumps([fits(int(t)) for t in sys.argv[1:]]))
"""


def _run(*threads):
    out = subprocess.run([sys.executable, "-c", SCRIPT, *map(str, threads)], capture_output=True, text=True,
                         timeout=300, check=True)
    return json.loads(out.stdout)


def test_the_same_input_gives_the_same_fit_in_any_process_order_and_thread_count():
    one_process = _run(1, 2, 2, 1)
    assert one_process[0] == one_process[1] == one_process[2] == one_process[3]
    assert _run(2)[0] == one_process[0]  # a fresh process
    assert one_process[0][1] >= 40  # the fit found the plane of the 55 true matches
