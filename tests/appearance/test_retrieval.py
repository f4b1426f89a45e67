"""Retrieval by landmark voting, and the place-recognition evaluation."""

from pathlib import Path

import numpy as np
import pytest
from sklearn.decomposition import PCA

from visnav.appearance.kpca import KernelPCA
from visnav.appearance.retrieval import LandmarkVoting
from visnav.errors import InvalidInputError, LocalizationError
from visnav.experiments.eval_vpr import eval_vpr, load_vpr_set

CORRIDOR = Path(__file__).resolve().parents[3] / "shared" / "data" / "corridor_vpr"


def _photos():
    import skimage
    from PIL import Image

    names = ["camera", "coins", "moon", "page", "astronaut", "coffee", "chelsea", "rocket"]
    out = []
    for n in names:
        p = next((Path(skimage.__file__).parent / "data").glob(f"{n}.*"))
        out.append(np.asarray(Image.open(p).convert("L").resize((320, 240))))
    return out


@pytest.mark.parametrize("model", [KernelPCA(10), PCA(10, random_state=0)])
def test_voting_retrieves_the_same_place_under_small_changes(model):
    refs = _photos()
    index = LandmarkVoting(model).fit(refs)
    rng = np.random.default_rng(0)
    for i, im in enumerate(refs):
        q = np.clip(im.astype(float) * 0.9 + 10 + rng.normal(0, 2, im.shape), 0, 255).astype(np.uint8)
        rk = index.rank(q)
        assert rk.best == i
        assert 0.0 <= rk.similarity[-1] <= rk.similarity[0] <= 1.0


def test_empty_memory_and_unfitted_index():
    with pytest.raises(LocalizationError, match="empty"):
        LandmarkVoting(KernelPCA(5)).fit([])
    with pytest.raises(InvalidInputError, match="not built"):
        LandmarkVoting(KernelPCA(5)).rank(np.zeros((50, 50), np.uint8))


def test_bad_ground_truth(tmp_path):
    with pytest.raises(InvalidInputError, match="does not exist"):
        load_vpr_set(tmp_path / "nope.csv")
    (tmp_path / "gt.csv").write_text("a,b\n1,2\n")
    with pytest.raises(InvalidInputError, match="columns"):
        load_vpr_set(tmp_path / "gt.csv")


@pytest.mark.slow
@pytest.mark.data
@pytest.mark.skipif(not CORRIDOR.is_dir(), reason=f"corridor_vpr not found at {CORRIDOR} (see shared/data/corridor_vpr/SOURCE.md)")
def test_corridor_vpr_report(tmp_path):
    # ``orb`` alone (48 s here) is left to the command; hybrid contains it
    methods = ("kpca", "pca", "correlation", "global", "hybrid")
    res = eval_vpr(CORRIDOR / "ref", CORRIDOR / "query", CORRIDOR / "ground_truth.csv", tmp_path / "v.json",
                   methods=methods, progress=False)
    m = res["methods"]
    assert set(m) == set(methods) and res["default"] == "hybrid"
    for name, r in m.items():
        assert set(r) == {"recall@1", "recall@5", "pr_auc", "ms_per_query"}
        assert r["recall@1"] > 5 / 111 * 3, name  # well above chance (5 matches among 111)
        assert r["recall@5"] >= r["recall@1"]
    assert m["global"]["recall@1"] > m["correlation"]["recall@1"]
    assert m["hybrid"]["recall@1"] >= 0.70  # issue 4's target on real images (measured: 0.802)
