"""The readers of image sets and datasets under random and mutated input:
only InvalidInputError or a good result, never another exception, never a hang."""

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from visnav.errors import InvalidInputError
from visnav.experiments.eval_homography import find_pairs
from visnav.experiments.eval_vpr import load_vpr_set, read_grey

FUZZ = settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
GOOD_CSV = "query_file,matching_ref_files\nquery/q0.png,ref/r0.png ref/r1.png\nquery/q1.png,ref/r1.png\n"


def _png(seed: int, size=(48, 64)) -> bytes:
    img = np.random.default_rng(seed).integers(0, 256, (*size, 3), dtype=np.uint8)
    return cv2.imencode(".png", img)[1].tobytes()


def _mutate(data: bytes, edits: list[tuple[int, int]], cut: int | None) -> bytes:
    """``data`` with bytes overwritten at (position fraction / 1000, value) and cut at ``cut`` / 1000."""
    out = bytearray(data)
    for pos, val in edits:
        if out:
            out[pos * len(out) // 1001] = val
    return bytes(out[: cut * len(out) // 1000] if cut is not None else out)


EDITS = st.lists(st.tuples(st.integers(0, 1000), st.integers(0, 255)), max_size=6)
CUT = st.one_of(st.none(), st.integers(0, 1000))


@pytest.fixture
def vpr_set(tmp_path):
    for d in ("ref", "query"):
        (tmp_path / d).mkdir()
    for i in range(2):
        (tmp_path / "ref" / f"r{i}.png").write_bytes(_png(i))
        (tmp_path / "query" / f"q{i}.png").write_bytes(_png(10 + i))
    return tmp_path


@FUZZ
@given(edits=EDITS, cut=CUT, text=st.one_of(st.none(), st.text(max_size=200)))
def test_a_mutated_ground_truth_csv_is_read_or_refused(vpr_set, edits, cut, text):
    raw = text.encode("utf-8", "surrogatepass") if text is not None else _mutate(GOOD_CSV.encode(), edits, cut)
    (vpr_set / "gt.csv").write_bytes(raw)
    try:
        refs, queries, truth, unmatched = load_vpr_set(vpr_set / "ref", vpr_set / "query", vpr_set / "gt.csv")
    except InvalidInputError:
        return
    assert len(queries) == len(truth) >= 1 and all(t for t in truth)  # every query kept has a matching reference
    assert all(p.is_relative_to(vpr_set.resolve()) for p in [*refs, *queries])


@FUZZ
@given(edits=EDITS, cut=CUT)
def test_a_mutated_image_is_decoded_or_refused(tmp_path, edits, cut):
    p = tmp_path / "img.png"
    p.write_bytes(_mutate(_png(3), edits, cut))
    try:
        img = read_grey(p)
    except InvalidInputError:
        return
    assert img.dtype == np.uint8 and img.ndim == 2 and min(img.shape) >= 16


@FUZZ
@given(h=st.one_of(st.binary(max_size=120), st.text(max_size=120).map(lambda t: t.encode("utf-8", "surrogatepass")),
                   st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=0, max_size=12).map(
                       lambda v: " ".join(map(str, v)).encode())))
def test_a_random_ground_truth_homography_is_read_or_refused(tmp_path, h):
    (tmp_path / "img1.png").write_bytes(_png(4))
    (tmp_path / "img2.png").write_bytes(_png(5))
    (tmp_path / "H1to2p").write_bytes(h)
    try:
        _, pairs = find_pairs(tmp_path)
    except InvalidInputError:
        return
    H = pairs[0][2]
    assert H.shape == (3, 3) and np.isfinite(H).all() and np.linalg.cond(H) < 1e12

