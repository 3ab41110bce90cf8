import numpy as np
import pytest

from appliance.estimators.shadow import OBJECT, SHADOW
from appliance.estimators.shadow.classify import ShadowConfig, ShadowSegmenter
from appliance.estimators.shadow.physics import PhysicsConfig, SimilarityFeature, edge_band, reconstruct
from appliance.estimators.shadow.poisson import divergence, forward_gradient, reintegrate, solve_poisson


def test_poisson_round_trip_recovers_image_up_to_a_constant():
    image = np.random.default_rng(3).normal(0, 1, (37, 53))
    gx, gy = forward_gradient(image)
    back = reintegrate(gx, gy)
    np.testing.assert_allclose(back, image - image.mean(), atol=1e-9)


def test_poisson_solution_has_the_requested_laplacian():
    rhs = np.random.default_rng(4).normal(0, 1, (20, 30))
    rhs -= rhs.mean()  # Neumann: the right side must integrate to zero
    q = solve_poisson(rhs)
    np.testing.assert_allclose(divergence(*forward_gradient(q)), rhs, atol=1e-9)


def test_reconstruction_without_foreground_is_the_frame(scene):
    fg = np.zeros(scene["shadow"].shape, bool)
    out = reconstruct(scene["frame"], fg, PhysicsConfig())
    np.testing.assert_allclose(out, scene["frame"].astype(np.float32))


def test_edge_band_surrounds_the_mask_edge():
    mask = np.zeros((30, 30), bool)
    mask[10:20, 10:20] = True
    band = edge_band(mask, 2)
    assert band[10, 15] and band[8, 15] and band[12, 15]
    assert not band[15, 15] and not band[2, 2]


@pytest.mark.parametrize("fast_sizes", [False, True])
def test_cs_is_lower_for_shadow_than_for_object(scene, fast_sizes):
    fg = scene["shadow"] | scene["object"]
    feature = SimilarityFeature(PhysicsConfig(anchor="background", fast_sizes=fast_sizes))
    feature.observe(scene["background"].astype(np.uint8), scene["background"], np.zeros_like(fg))
    regions = np.zeros(fg.shape, np.int32)
    regions[scene["shadow"]] = 1
    regions[scene["object"]] = 2
    cs = feature.per_region(scene["frame"], scene["background"], fg, regions)
    assert cs[1] < cs[2] / 3


def test_enhanced_uses_cs_for_the_reject_class(scene):
    fg = scene["shadow"] | scene["object"]
    # thresholds that put every region in the reject class: CS alone decides
    config = ShadowConfig(method="enhanced", corr_threshold=1.01, reject_k=0.0, cs_threshold=1000.0,
                          physics=PhysicsConfig(anchor="background"))
    segmenter = ShadowSegmenter(config)
    segmenter.similarity.observe(scene["background"].astype(np.uint8), scene["background"],
                                 np.zeros_like(fg))
    result = segmenter.classify(scene["frame"], fg, scene["background"])
    assert result.similarity is not None
    assert (result.labels[scene["shadow"]] == SHADOW).mean() > 0.8
    assert (result.labels[scene["object"]] == OBJECT).mean() > 0.8


def test_poisson_round_trip_per_channel_in_float32():
    image = np.random.default_rng(5).normal(0, 1, (24, 40, 3)).astype(np.float32)
    back = reintegrate(*forward_gradient(image))
    assert back.dtype == np.float32 and back.shape == image.shape
    np.testing.assert_allclose(back, image - image.mean(axis=(0, 1)), atol=1e-4)


def test_fast_sizes_widen_crops_to_fast_lengths_inside_the_frame():
    from appliance.estimators.shadow.physics import _box

    exact = _box(3, 99, 250, 310, (240, 320), margin=12)
    assert (exact[0].start, exact[0].stop, exact[1].start, exact[1].stop) == (0, 112, 238, 320)
    rows, cols = _box(3, 99, 250, 310, (240, 320), margin=12, fast=True)
    assert (rows.start, rows.stop) == (0, 120)  # 112 -> 120 = 2^3 * 3 * 5
    assert (cols.start, cols.stop) == (230, 320)  # 82 -> 90, shifted back inside the frame
    whole = _box(0, 230, 0, 10, (233, 320), margin=12, fast=True)[0]
    assert (whole.start, whole.stop) == (0, 233)  # no fast length fits: the whole side


