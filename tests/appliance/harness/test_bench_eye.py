"""The eye benchmark's cross-validation and speed comparison on simulated frames."""

import numpy as np

from appliance.estimators.eye.detect import Detection
from appliance.harness.bench import eye


def _frames():
    """Simulated frames named like eye-inp images of two 'subjects' (1 and 2)."""
    sim = eye.sim_frames(12, 0, "eye")
    return [(f"images/{1 + k % 2}_Left_{k}.png", image, truth) for k, (_, image, truth) in enumerate(sim)
            if truth is not None][:8]


def test_leave_one_subject_out_scores_each_subject_with_settings_chosen_without_it(monkeypatch):
    monkeypatch.setattr(eye, "GRID", {"compression": (0.15,), "coarse_px": (20.0, 100.0)})
    cv = eye.cross_validate(_frames())
    assert cv["grid"] == 2
    assert [subject for subject, _, _ in cv["folds"]] == ["1", "2"]
    assert 0.0 <= cv["held_rate"] <= 1.0 and cv["tuned_rate"] >= cv["held_rate"] - 1e-9
    assert cv["tuned_settings"]["coarse_px"] in (20.0, 100.0)
    assert any("held-out" in line for line in eye.cv_report(cv))


def test_subject_of_reads_the_eye_inp_name():
    assert eye.subject_of("images/40_Right_247.png") == "40"


def test_head_to_head_times_every_detector_on_every_frame():
    calls = {"a": 0, "b": 0}

    def counting(label):
        def detect(image: np.ndarray) -> Detection:
            calls[label] += 1
            return Detection(False, None, 0.0)
        return detect

    frames = _frames()[:3]
    speed = eye.head_to_head(frames, {"a": counting("a"), "b": counting("b")}, passes=2)
    assert calls == {"a": 6, "b": 6}
    assert set(speed) == {"a", "b"} and all(s["ms"] >= 0 and s["cpu_ms"] >= 0 for s in speed.values())
