"""Self-calibration on the session's simulated sequence: a surface far from the grey start, and
frames whose exposure changed or that a cloud's shadow covers in part."""

import dataclasses

import numpy as np
import pytest

from appliance.estimators.illumination.gauge import Gauge
from appliance.estimators.illumination.pipeline import Illumination
from appliance.estimators.illumination.scene import load_scene
from appliance.estimators.illumination.selfcal import self_calibrate
from appliance.harness.bench.illumination import disturb


def _bare(sequence, start_for=None):
    """An Illumination with every albedo unknown: grey 0.5, or ``start_for`` {name: rgb} instead."""
    scene = load_scene(sequence / "scene.toml")
    bare = dataclasses.replace(scene, surfaces=tuple(dataclasses.replace(s, albedo=None)
                                                     for s in scene.surfaces))
    start = np.array([[0.5] * 3 if s.diffuse else [np.nan] * 3 for s in scene.surfaces])
    for i, s in enumerate(scene.surfaces):
        if start_for and s.name in start_for:
            start[i] = start_for[s.name]
    return scene, Illumination(bare, albedos=start)


def _relative(result, scene):
    rows = np.flatnonzero(result.samples > 0)
    table = result.albedos[rows]
    return {scene.surfaces[i].name: table[n] / table.mean(axis=0) for n, i in enumerate(rows)}


@pytest.fixture(scope="module")
def clean(sequence, frames):
    scene, ill = _bare(sequence)
    lapse = [(image, ill.sun_at(epoch)[0]) for image, epoch, _ in frames]
    return scene, lapse, self_calibrate(ill, lapse, gauge=Gauge("grey"))


def test_a_surface_far_from_its_start_is_not_taken_for_a_cloud_s_shadow(sequence, clean):
    """The buildings started 5-20x too bright read, against the ground, as sunlit samples far
    darker than the rest (what a cloud's shadow looks like); they must still be calibrated, to
    the same relative albedos as from grey 0.5."""
    scene, lapse, reference = clean
    _, ill = _bare(sequence, {name: (3.0, 3.0, 3.0) for name in ("brick", "render", "wall")})
    result = self_calibrate(ill, lapse, gauge=Gauge("grey"))
    want, got = _relative(reference, scene), _relative(result, scene)
    for name in want:
        np.testing.assert_allclose(got[name], want[name], rtol=0.02, err_msg=name)


def test_exposure_changes_and_a_cloud_s_shadow_do_not_pull_the_calibration(sequence, clean):
    """Two frames with their exposure changed and one half in a cloud's shadow: the no-change
    selection and the frame weights keep the relative albedos where the clean frames put them."""
    scene, lapse, reference = clean
    disturbed = list(lapse)
    for n, (kind, factor) in zip((1, 3, 5), (("exposure", 0.6), ("cloud_left", 0.3), ("exposure", 1.5)),
                                 strict=True):
        disturbed[n] = (disturb(lapse[n][0], kind, factor), lapse[n][1])
    _, ill = _bare(sequence)
    result = self_calibrate(ill, disturbed, gauge=Gauge("grey"))
    want, got = _relative(reference, scene), _relative(result, scene)
    for name in want:
        np.testing.assert_allclose(got[name], want[name], rtol=0.02, err_msg=name)
    assert result.changed > reference.changed  # the shadowed half left its frame


def test_every_calibrated_surface_carries_a_model_error_sd(clean):
    """Each calibrated albedo's sd is finite and above the pure noise term (the split and gain
    terms are in it), also for surfaces the frames never show in shadow."""
    _, _, result = clean
    rows = np.flatnonzero(result.samples > 0)
    sd = result.albedo_sd[rows]
    assert np.isfinite(sd).all() and (sd > 0).all()
    terms = {name: term[rows] for name, term in result.sd_terms.items()}
    assert set(terms) == {"noise", "scale", "split", "frames", "surfaces", "gain"}
    np.testing.assert_allclose(np.sqrt(sum(t**2 for t in terms.values())), sd)
    for name in ("split", "frames", "surfaces", "gain"):  # the model-error probes all say something
        assert (terms[name] > 0).any(), name
    assert (terms["noise"] < sd).all()


def test_disturb_changes_exposure_and_half_the_view_in_linear_light():
    image = np.full((4, 6, 3), 188, np.uint8)  # about 0.5 linear
    darker = disturb(image, "exposure", 0.5)
    assert 130 <= darker[0, 0, 0] <= 140  # 0.25 linear
    shadowed = disturb(image, "cloud_left", 0.5)
    assert (shadowed[:, :3] == darker[:, :3]).all() and (shadowed[:, 3:] == image[:, 3:]).all()

