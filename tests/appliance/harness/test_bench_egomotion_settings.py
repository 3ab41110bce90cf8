"""The egomotion bench's --set: dotted OdometryParams settings, refused by name when wrong; the
peer's own front end."""

import numpy as np
import pytest

from appliance.errors import ConfigError
from appliance.estimators.egomotion.features import FeatureParams, detect
from appliance.estimators.egomotion.odometry import OdometryParams
from appliance.estimators.egomotion.rig import StereoRig
from appliance.harness.bench.egomotion import PEER_FEATURES, PnpPeer, with_settings


def test_dotted_settings_replace_nested_params():
    params = with_settings(OdometryParams(), ["ransac.gate=False", "window.size=5", "scaling=False"])
    assert params.ransac.gate is False and params.window.size == 5 and params.scaling is False
    assert params.features == OdometryParams().features


@pytest.mark.parametrize(("setting", "message"), [("ransac.gat=1", "no 'gat'"),
                                                  ("window.size=five", "not a Python literal")])
def test_bad_settings_are_refused_by_name(setting, message):
    with pytest.raises(ConfigError, match=message):
        with_settings(OdometryParams(), [setting])



def test_peer_front_end_is_its_own_not_our_defaults():
    """The PnP peer keeps its own front end (FAST 12, 4 corners a bucket, 15 px KLT),
    not our tuned FeatureParams defaults, and finds up to 4 corners a bucket with it."""
    p0 = np.array([[700.0, 0, 320, 0], [0, 700, 240, 0], [0, 0, 1, 0]])
    p1 = p0.copy()
    p1[0, 3] = -0.54 * 700
    peer = PnpPeer(StereoRig(p0, p1))
    assert peer.params is PEER_FEATURES != FeatureParams()
    assert (peer.params.fast_threshold, peer.params.per_bucket, peer.params.window_px,
            peer.params.stereo_window_px) == (12, 4, 15, 15)
    image = (np.random.default_rng(0).random((96, 96)) * 255).astype(np.uint8)
    ours, theirs = detect(image, FeatureParams()), detect(image, peer.params)
    assert len(ours) <= 2 * 4 < len(theirs) <= 4 * 4


def test_ours_on_threads_scores_as_on_one_and_reports_each_time():
    """The bench's figures for ours do not depend on --set threads; each method reports the wall
    of its calls, the loop's wall with reading and the CPU without it."""
    from appliance.harness.bench.egomotion import run_method, simulated_case

    rig, pairs, gt = simulated_case("road", 6, 0)
    runs = [run_method("scaled", rig, pairs, gt, 0, [f"threads={n}"]) for n in (1, 2)]
    assert runs[0]["end_drift_pct"] == runs[1]["end_drift_pct"]
    assert runs[0]["end_rotation_deg"] == runs[1]["end_rotation_deg"]
    for figures in [*runs, run_method("peer", rig, pairs, gt, 0)]:
        assert figures["frames"] == 6
        assert all(np.isfinite(figures[k]) for k in ("ms_per_frame", "loop_ms_per_frame", "cpu_ms_per_frame"))
