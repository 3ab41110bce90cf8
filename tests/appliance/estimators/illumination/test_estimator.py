"""The live ``illumination`` estimator, fed frames of the simulated site."""

import json
import re

import numpy as np
import pytest

from appliance.clock import RealClock
from appliance.config import SiteConfig
from appliance.errors import ConfigError
from appliance.estimator import EstimatorContext, Status, estimator_class
from appliance.estimators.illumination.sun import angle_between_deg
from appliance.validate import build
from drivers.samples import Frame


def _make(params: dict, name: str = "illumination"):
    cls = estimator_class("illumination")
    problems: list[str] = []
    built = build(cls.Params, params, f"estimators.{name}", problems)
    assert not problems, problems
    context = EstimatorContext(name, SiteConfig(latitude=57.0488, longitude=9.9217), RealClock(), 5.0)
    return cls(built, context)


def _frame(frames, i, sequence_number=None):
    image, epoch, truth = frames[i]
    return Frame(image, epoch, sequence_number or i + 1), truth


def test_known_sun_outputs_and_light_description(sequence, frames):
    estimator = _make({"scene": str(sequence / "scene.toml"), "samples": 200})
    try:
        frame, truth = _frame(frames, 0)
        result = estimator.step({"camera": frame}, 0.0)
        assert result.status == Status.VALID and result.message == "ok"
        declared = {spec.name for spec in estimator.outputs}
        assert set(result.values) == declared
        np.testing.assert_allclose([result.values[f"direct_{c}"] for c in "rgb"], truth["direct"], rtol=0.06)
        light = result.extra["light"]
        assert light["valid"] and angle_between_deg(np.array(light["sun_direction"]), truth["sun"]) < 0.01
        assert len(light["direct_rgb"]) == 3 and len(light["ambient_rgb"]) == 3
        assert result.data_time == frame.timestamp
        assert estimator.step({"camera": frame}, 0.2) is None  # same frame again: nothing new
    finally:
        estimator.close()


def test_estimate_mode_tracks_and_smooths(sequence, frames):
    estimator = _make({"scene": str(sequence / "scene.toml"), "sun": "estimate", "samples": 200,
                       "search_interval_s": 1e3})
    try:
        errors = []
        for i in range(3):
            frame, truth = _frame(frames, i)
            result = estimator.step({"camera": frame}, float(i))
            errors.append(angle_between_deg(np.array(result.extra["light"]["sun_direction"]), truth["sun"]))
        assert max(errors) < 3.0
    finally:
        estimator.close()


def test_calibrate_albedo_command_captures_and_solves(sequence, frames, tmp_path):
    bare = sequence / "scene_live.toml"
    bare.write_text(re.sub(r"^albedo = .*$\n", "", (sequence / "scene.toml").read_text(), flags=re.M))
    out = tmp_path / "live-cal.json"
    estimator = _make({"scene": str(bare), "samples": 200, "calibration_frames": 4,
                       "calibration_interval_s": 0.0, "calibration_out": str(out),
                       "calibration_gauge": "grey:0.4"})
    try:
        frame, _ = _frame(frames, 0)
        first = estimator.step({"camera": frame}, 0.0)
        assert first.status == Status.NOT_VISIBLE and first.message.startswith("uncalibrated")
        estimator.command("calibrate_albedo", 1)
        for i in range(1, 5):  # the fourth frame completes the capture and solves in its step
            frame, _ = _frame(frames, i)
            estimator.step({"camera": frame}, float(i))
        frame, _ = _frame(frames, 0, 99)
        result = estimator.step({"camera": frame}, 9.0)
        assert estimator.calibrated and out.exists()
        assert result.status == Status.VALID
        body = json.loads(out.read_text())  # the configured gauge, the bounce's fitted gain
        assert body["gauge"] == {"kind": "grey", "reference": 0.4} and len(body["bounce_gain"]) == 3
        albedos = np.array([entry["albedo"] for entry in body["surfaces"]])
        np.testing.assert_allclose(albedos.mean(axis=0), 0.4, rtol=1e-3)
    finally:
        estimator.close()


def test_calibrate_albedo_commands_hammered_during_thread_steps(sequence, frames):
    """Starting and cancelling captures while the worker's thread steps: each command lands
    between steps, so no step sees its capture vanish half-way (before the loop's worker it
    could: ``_capture`` set to None by a cancel between the step's check and its append)."""
    import threading

    from appliance.workers import Worker

    estimator = _make({"scene": str(sequence / "scene.toml"), "samples": 200,
                       "calibration_frames": 500, "calibration_interval_s": 0.0})
    worker = Worker(estimator, "thread")
    stop = threading.Event()
    sent = [0]

    def operator() -> None:
        while not stop.is_set():
            worker.command("calibrate_albedo", sent[0] % 2 == 0)
            sent[0] += 1

    sender = threading.Thread(target=operator, name="test-operator")
    try:
        sender.start()
        results = [worker.submit(worker.step, {"camera": _frame(frames, i % 8, i + 1)[0]},
                                 float(i)).result(timeout=60) for i in range(24)]
    finally:
        stop.set()
        sender.join(30)
        worker.close()
    assert sent[0] > len(results) and all(r.status == Status.VALID for r in results)


def test_bad_params_name_the_key(sequence):
    with pytest.raises(ConfigError, match=r"estimators\.illumination\.scene"):
        _make({})
    with pytest.raises(ConfigError, match=r"estimators\.illumination\.calibration_gauge"):
        _make({"scene": str(sequence / "scene.toml"), "calibration_gauge": "gray"})
    cls = estimator_class("illumination")
    problems: list[str] = []
    build(cls.Params, {"scene": "x", "sun": "guess"}, "estimators.light", problems)
    assert any("estimators.light.sun" in p for p in problems)
