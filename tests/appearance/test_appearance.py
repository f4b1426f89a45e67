import numpy as np
import pytest
from sklearn.decomposition import KernelPCA as SkKernelPCA

from visnav.appearance.kpca import KernelPCA
from visnav.appearance.landmarks import LandmarkConfig, extract_landmarks
from visnav.errors import InvalidInputError


def _photo():
    from pathlib import Path

    import skimage
    from PIL import Image

    return np.asarray(Image.open(Path(skimage.__file__).parent / "data" / "camera.png").convert("L"))


def test_kpca_agrees_with_scikit_learn():
    rng = np.random.default_rng(2345)
    X = rng.normal(size=(60, 12))
    Y = rng.normal(size=(15, 12))
    sigma = 3.0
    ours = KernelPCA(n_components=8, sigma=sigma).fit(X)
    ref = SkKernelPCA(n_components=8, kernel="rbf", gamma=1.0 / (2 * sigma**2), eigen_solver="dense").fit(X)
    assert np.allclose(ours.eigenvalues_, ref.eigenvalues_, rtol=1e-8)
    a, b = ours.transform(Y), ref.transform(Y)
    signs = np.sign((a * b).sum(axis=0))
    assert np.allclose(a, b * signs, atol=1e-8)
    assert np.allclose(ours.transform(X), ref.transform(X) * signs, atol=1e-8)


def test_kpca_errors():
    with pytest.raises(InvalidInputError, match="not fitted"):
        KernelPCA().transform(np.zeros((2, 3)))
    with pytest.raises(InvalidInputError):
        KernelPCA(n_components=5).fit(np.zeros((3, 4)))
    k = KernelPCA(n_components=2, sigma=1.0).fit(np.random.default_rng(0).normal(size=(10, 4)))
    with pytest.raises(InvalidInputError, match="features"):
        k.transform(np.zeros((1, 5)))


def test_landmarks_are_normalised_patches():
    img = _photo()
    lm = extract_landmarks(img)
    assert len(lm) == 20 and lm.vectors.shape == (20, 225)
    assert np.allclose(lm.vectors.mean(axis=1), 0, atol=1e-12)
    assert np.allclose(np.linalg.norm(lm.vectors, axis=1), 1)
    h, w = img.shape
    assert (lm.xy[:, 0] >= 7).all() and (lm.xy[:, 0] < w - 7).all() and (lm.xy[:, 1] >= 7).all()
    # photometric normalisation: brightness gain and offset do not change a patch
    brighter = np.clip(img.astype(float) * 0.8 + 20, 0, 255).astype(np.uint8)
    lm2 = extract_landmarks(brighter)
    common = [i for i, p in enumerate(lm.xy) if (np.abs(lm2.xy - p).sum(axis=1) < 0.5).any()]
    assert len(common) >= 10
    for i in common:
        j = int(np.argmin(np.abs(lm2.xy - lm.xy[i]).sum(axis=1)))
        assert lm.vectors[i] @ lm2.vectors[j] > 0.99


def test_landmarks_on_flat_and_tiny_images():
    assert len(extract_landmarks(np.full((50, 50), 128, np.uint8))) == 0
    with pytest.raises(InvalidInputError):
        extract_landmarks(np.zeros((10, 10), np.uint8))
    with pytest.raises(InvalidInputError):
        extract_landmarks(np.zeros((50, 50), np.float32))
    with pytest.raises(InvalidInputError):
        LandmarkConfig(size=14).validate()
