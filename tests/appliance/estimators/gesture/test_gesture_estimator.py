"""The live ``gesture`` estimator: records in, gestures and arm angles out; and the whole path
``sim://tracker`` (emulator on a pty + the real FASTRAK driver) -> loop -> estimator."""

from __future__ import annotations

import time

import numpy as np
import pytest

from appliance import config as config_module
from appliance.clock import RealClock
from appliance.daemon import Appliance
from appliance.errors import ConfigError, EstimatorError
from appliance.estimator import EstimatorContext, Status
from appliance.estimators.gesture.estimator import GestureEstimator, GestureParams
from drivers import open_device
from drivers.samples import TrackerBatch, TrackerRecord
from simulator.performer import Performer, Person


def _estimator(**params) -> GestureEstimator:
    context = EstimatorContext("gesture", None, RealClock(), 30.0)
    return GestureEstimator(GestureParams(**params), context)


def _batches(take, per_batch: int = 4):
    """The take as tracker records (cm, torso quaternion), ``per_batch`` cycles a batch."""
    records = []
    for k, t in enumerate(take.times):
        for s in range(4):
            records.append(TrackerRecord(s + 1, tuple(take.positions[k, s]), 1000.0 + float(t),
                                         tuple(take.quaternions[k, s])))
    step = 4 * per_batch
    for i in range(0, len(records), step):
        yield TrackerBatch(tuple(records[i:i + step]), timestamp=records[i].timestamp, sequence=i + step)


def test_outputs_declare_the_label_table():
    estimator = _estimator()
    spec = {s.name: s for s in estimator.outputs}
    assert spec["gesture"].labels[:2] == ("none", "unknown")
    assert spec["gesture"].labels == GestureEstimator.outputs[0].labels  # the built-in model: paper order
    assert "raise_hand" in spec["gesture"].labels and spec["gesture"].dtype == "uint16"
    assert {"confidence", "gesture_time", "gesture_count", "shoulder_lift", "shoulder_side",
            "shoulder_twist", "elbow"} <= set(spec)


def test_streamed_gestures_are_recognised_when_they_end():
    estimator = _estimator()
    sequence = ["point_right", "raise_hand", "stop", "move_left"]
    take = Performer(Person.random(11, 0)).take(sequence)
    seen, result = [], None
    for batch in _batches(take):
        result = estimator.step({"tracker": batch}, 0.0)
        if result.values["gesture_count"] > len(seen):
            seen.append(estimator.labels[result.values["gesture"]])
            assert 1000.0 < result.values["gesture_time"] <= result.data_time + 1
    assert seen == sequence
    assert result.status == Status.VALID
    assert result.values["shoulder_lift"] == pytest.approx(-90, abs=15)  # back at rest
    assert 0.0 <= result.values["confidence"] <= 1.0


def test_inches_and_a_missing_station_are_handled():
    estimator = _estimator()
    record = TrackerRecord(2, (0.0, 7.0, -8.0), 5.0, units="in")
    result = estimator.step({"tracker": TrackerBatch((record,), sequence=1)}, 0.0)
    assert result.status == Status.NO_DATA


def test_a_torso_quaternion_without_length_is_an_error_naming_the_station():
    estimator = _estimator()
    records = tuple(TrackerRecord(s, (0.0, 18.0 * (s > 1), 20.0 * s), 5.0,
                                  (0.0, 0.0, 0.0, 0.0) if s == 1 else (1.0, 0.0, 0.0, 0.0))
                    for s in range(1, 5))
    with pytest.raises(EstimatorError, match=r"station 1.*no length"):
        estimator.step({"tracker": TrackerBatch(records, sequence=1)}, 0.0)


def test_bad_model_path_or_frame_is_a_config_error(tmp_path):
    with pytest.raises(ConfigError, match="gesture model"):
        _estimator(model=str(tmp_path / "missing.json"))
    with pytest.raises(ConfigError, match="three axes"):
        _estimator(frame="x,y")


def test_reset_command_clears_the_count():
    estimator = _estimator()
    take = Performer(Person.random(12, 0)).take(["point_right"])
    for batch in _batches(take):
        result = estimator.step({"tracker": batch}, 0.0)
    assert result.values["gesture_count"] == 1
    estimator.command("reset", 1)
    assert estimator._count == 0 and estimator._label == 0


def test_sim_tracker_runs_the_real_driver_on_a_pty():
    with open_device("sim://tracker?seed=3&faults=garbage@0.3:0.4") as tracker:
        assert type(tracker).__mro__[1].__name__ == "FastrakTracker"
        records, deadline = [], time.monotonic() + 1.5
        while time.monotonic() < deadline:
            tracker.read(timeout=0.3, after=-1)
            batch = tracker.sample_for("test")
            records += batch.records if batch else []
            time.sleep(0.05)
        stats = tracker.framer.stats
        assert tracker.port_path.endswith("/tty")
    assert {r.station for r in records} == {1, 2, 3, 4}
    assert stats.records >= len(records) > 60 and stats.resyncs > 0
    assert all(np.linalg.norm(r.quaternion) == pytest.approx(1.0, abs=0.01) for r in records)


CONFIG = """
[site]
name = "gesture-test"
[loop]
rate_hz = 30.0
[devices.arm]
url = "sim://tracker?seed=1"
[estimators.gesture]
tracker = "arm"
"""


def test_gesture_estimator_in_the_loop_on_sim_tracker():
    config = config_module.loads(CONFIG, source="test")
    snapshots = []
    with Appliance(config, tick_hooks=[snapshots.append]) as appliance:
        appliance.devices["arm"].read(timeout=10.0)
        appliance.run(duration=4.5)
    results = [s.latest["gesture"] for s in snapshots if "gesture" in s.latest]
    valid = [r for r in results if r.status == Status.VALID]
    assert valid, [r.message for r in results[-3:]]
    assert any(r.values["moving"] for r in valid)  # the performer starts a gesture within 4 s
    assert any(r.values["gesture_count"] >= 1 for r in valid)


@pytest.mark.parametrize("version", [1, 2])
def test_a_model_file_of_either_version_runs_live(tmp_path, version):
    import json

    from appliance.estimators.gesture.model import V1_PARAMS, ModelParams, train_resampled
    from appliance.harness.gesture_training import simulated_training_set

    gestures = ("point_right", "stop")
    training = simulated_training_set(persons=2, reps=3, gestures=gestures)
    params = ModelParams(**V1_PARAMS, floor_deg=4.0) if version == 1 else ModelParams()
    raw = train_resampled(training, params).to_dict()
    raw["version"] = version
    (tmp_path / "m.json").write_text(json.dumps(raw))
    estimator = _estimator(model=str(tmp_path / "m.json"))
    take = Performer(Person.random(13, 0)).take(["stop", "point_right"])
    seen = []
    for batch in _batches(take):
        result = estimator.step({"tracker": batch}, 0.0)
        if result.values["gesture_count"] > len(seen):
            seen.append(estimator.labels[result.values["gesture"]])
    assert seen == ["stop", "point_right"]


def test_false_reject_sets_the_threshold_from_the_model_calibration():
    from appliance.estimators.gesture.estimator import builtin_model

    default, looser = _estimator(), _estimator(false_reject=0.2)
    calibration = builtin_model().exemplars.calibration
    assert default.model.exemplars.threshold == pytest.approx(calibration.threshold_at(0.02), rel=1e-4)
    assert looser.model.exemplars.threshold == pytest.approx(calibration.threshold_at(0.2))
    assert looser.model.exemplars.threshold < default.model.exemplars.threshold
    assert builtin_model().exemplars.settings.false_reject == 0.02  # the shared model is not changed
    with pytest.raises(ConfigError, match="false_reject"):
        config_module.loads(CONFIG + "false_reject = 0.9\n", source="test", check_devices=False)
