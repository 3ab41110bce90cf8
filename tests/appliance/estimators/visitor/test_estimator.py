import numpy as np
import pytest

from appliance import config as config_module
from appliance.clock import RealClock
from appliance.daemon import Appliance
from appliance.estimator import EstimatorContext, Status
from appliance.estimators.visitor import store
from appliance.estimators.visitor.estimator import VisitorEstimator, VisitorParams
from appliance.estimators.visitor.recognizer import enrolment_features
from drivers.samples import Frame
from simulator.kiosk import KioskScene
from simulator.scenario import load_scenario

from .kiosk_faces import crops

ENROLLED = 3  # the kiosk's identities 0-2 are enrolled as person0-2; identity 3 is a stranger


@pytest.fixture(scope="module")
def model(tmp_path_factory):
    enrolment = store.EMPTY
    for identity in range(ENROLLED + 6):  # six more people that never visit: one-vs-rest needs others
        drawn = identity if identity < ENROLLED else identity + 10
        rows = np.concatenate([enrolment_features(c) for c in crops(drawn, 5, 0)])
        enrolment = enrolment.add(f"person{identity}", rows)
    path = tmp_path_factory.mktemp("model") / "visitors.npz"
    store.save(enrolment, path)
    return path


def test_kiosk_visitors_are_named_strangers_rejected_and_timed(model):
    scene = KioskScene(load_scenario("kiosk"), seed=2)
    estimator = VisitorEstimator(VisitorParams(model_file=str(model)),
                                 EstimatorContext("visitor", None, RealClock(), 15.0))
    by_visit: dict[int, list[dict]] = {}
    for index in range(0, 32 * 15, 10):  # four visits of 6 s, 2 s apart
        t = index / 15.0
        result = estimator.step({"camera": Frame(scene.render(t, index), 1000.0 + t, index)}, t)
        truth = scene.truth(t)
        if truth["identity"] < 0:
            if t % 8.0 > 7.5:  # well after the visitor left
                assert result.values["face_present"] == 0 and result.status == Status.NOT_VISIBLE
            continue
        by_visit.setdefault(truth["identity"], []).append({"t": t, **result.values})
    for identity, rows in by_visit.items():
        seen = [r for r in rows if r["face_present"] == 1]
        assert len(seen) >= 0.8 * len(rows), identity
        named = [r["identity"] for r in seen]
        if identity < ENROLLED:  # named, or at worst unknown; never taken for someone else
            assert named.count(identity) >= 0.5 * len(named), (identity, named)
            assert all(n in (identity, -1) for n in named), (identity, named)
        else:  # the synthetic stranger resembles an enrolled face: rejected in about half the frames
            assert named.count(-1) >= 0.4 * len(named), named
            assert not set(named) & set(range(ENROLLED)), named
        dwell = [r["dwell_s"] for r in seen]
        assert dwell[-1] > 4.0 and dwell == sorted(dwell)  # the time in front grows through a visit


KIOSK = """
[site]
name = "test-kiosk"
[loop]
rate_hz = 15
[devices.cam]
url = "sim://kiosk?seed=1&fps=15"
[estimators.visitor]
camera = "cam"
rate_hz = 15
model_file = "{model}"
"""


def test_live_kiosk_camera_through_the_appliance(model):
    config = config_module.loads(KIOSK.format(model=model), source="test")
    seen = []
    with Appliance(config, tick_hooks=[lambda snap: seen.extend(snap.published.values())]) as app:
        app.devices["cam"].read(timeout=10.0)
        app.run(duration=2.5)
    valid = [r for r in seen if r.status == Status.VALID]
    assert valid, [r.message for r in seen]
    # visitor 0 stands there first: named as person 0 in most frames (the synthetic faces are
    # more alike than people; a frame taken for another enrolled face is a recognition error the
    # bench counts, not a broken live path)
    named = [r.values["identity"] for r in valid if r.values["identity"] >= 0]
    assert named and named.count(0) >= 0.8 * len(named), named
    assert valid[-1].values["people_enrolled"] == ENROLLED + 6


def test_the_built_in_site_and_the_example_config_leave_it_off():
    from pathlib import Path

    root = Path(__file__).resolve().parents[4]
    default = config_module.load(root / "appliance" / "data" / "default.toml")
    assert all(e.type != "visitor" or not e.enabled for e in default.estimators.values())
    example = config_module.load(root / "deploy" / "fieldsense.example.toml", check_devices=False)
    assert all(e.type != "visitor" or not e.enabled for e in example.estimators.values())
    kiosk = config_module.load(root / "deploy" / "kiosk.toml", check_devices=False)
    assert kiosk.estimators["visitor"].enabled
