import numpy as np
import pytest

from appliance.estimators.visitor import features
from appliance.estimators.visitor.features import BINS, cell_histograms, feature, lbp_codes, ltp_codes


def face_like(seed=0):
    """A 72x64 grey image with structure (blobs) and noise, grey levels well inside 0-255."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:72, 0:64]
    image = 110.0 + 40.0 * np.sin(x / 5.0) * np.cos(y / 7.0) + rng.normal(0.0, 3.0, (72, 64))
    return np.clip(image, 20, 230).astype(np.uint8)


def test_brighter_code_at_no_margin_is_the_binary_pattern():
    grey = face_like()
    for radius in (1, 2):
        brighter, _ = ltp_codes(grey, radius, margin=-1e-3)
        assert np.array_equal(brighter, lbp_codes(grey, radius))


def test_noise_below_the_margin_codes_as_flat():
    rng = np.random.default_rng(1)
    grey = (120 + rng.integers(-3, 4, (72, 64))).astype(np.uint8)
    brighter, darker = ltp_codes(grey, 1, margin=8.0)
    flat = features._uniform_table()[0]
    assert (brighter == flat).all() and (darker == flat).all()
    # the binary pattern codes the same noise as texture
    assert len(np.unique(lbp_codes(grey, 1))) > 10


def test_a_step_edge_codes_brighter_on_one_side_darker_on_the_other():
    grey = np.full((20, 20), 50, np.uint8)
    grey[:, 10:] = 200
    brighter, darker = ltp_codes(grey, 1, margin=8.0)
    # left of the edge (column 9 of the image, 8 of the codes): brighter neighbours on the right
    assert brighter[5, 8] != features._uniform_table()[0] and darker[5, 8] == features._uniform_table()[0]
    assert darker[5, 9] != features._uniform_table()[0] and brighter[5, 9] == features._uniform_table()[0]


def test_feature_ignores_a_grey_offset_and_has_unit_cells():
    grey = face_like()
    x = feature(grey)
    assert x.dtype == np.float32
    assert x.shape == (2 * len(features.RADII) * features.GRID[0] * features.GRID[1] * BINS,)
    for radius in features.RADII:  # the same codes but where float rounding meets the margin
        offset = ltp_codes(grey + np.uint8(20), radius)
        for before, after in zip(ltp_codes(grey, radius), offset, strict=True):
            assert np.mean(before == after) > 0.99
    cells = x.reshape(-1, BINS).astype(np.float64)
    assert np.allclose((cells ** 2).sum(axis=1), 1.0)  # square-rooted shares summing to 1


def test_feature_tells_two_textures_apart_more_than_noise_does():
    a, a_again = face_like(0), face_like(1)
    y, x = np.mgrid[0:72, 0:64]
    b = np.clip(110.0 + 40.0 * np.sin((x + y) / 3.0), 20, 230).astype(np.uint8)  # diagonal stripes
    same = np.linalg.norm(feature(a) - feature(a_again))
    other = np.linalg.norm(feature(a) - feature(b))
    assert other > 1.5 * same


def test_cell_histograms_count_each_cell_separately():
    bins = np.zeros((16, 16), np.intp)
    bins[:8, :8] = 3  # top-left cell of a 2x2 grid all bin 3
    h = cell_histograms(bins, (2, 2)).reshape(4, BINS)
    assert h[0, 3] == pytest.approx(1.0) and h[1, 0] == pytest.approx(1.0) and h[3, 0] == pytest.approx(1.0)
