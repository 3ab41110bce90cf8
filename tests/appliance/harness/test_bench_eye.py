"""``fieldsense bench eye``: the cross-validation and speed comparison on simulated frames, the
confidence fit (``--fit-confidence``) and the whole-process timing (``--whole-process``)."""

import argparse
import csv

import numpy as np
import pytest

from appliance.estimators.eye import confidence as confidence_model
from appliance.estimators.eye.detect import Detection
from appliance.harness.bench import BENCHES, eye
from simulator.eye import write_eye_frames


def _args(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    eye.add_arguments(parser)
    args = parser.parse_args(list(argv))
    args.datasets = None
    return args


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


def test_eye_track_bench_reads_the_closing_line_of_each_run(tmp_path):
    assert BENCHES["eye"] == "appliance.harness.bench.eye"
    frames = tmp_path / "frames"
    write_eye_frames(frames, 4, seed=1)
    result = eye.run(_args("--whole-process", "--frames", str(frames), "--methods", "dt", "--runs", "2",
                           "--no-peer"))
    assert list(result["results"]) == ["dt"]
    assert len(result["results"]["dt"]) == 2 and all(m["cpu_ms"] > 0 for m in result["results"]["dt"])
    assert result["report"][1].strip().startswith("dt")


def test_eye_track_bench_without_frames_is_skipped():
    assert "skipped" in eye.run(_args("--whole-process", "--runs", "1"))["report"][0]


def test_peer_loop_writes_a_row_a_frame(tmp_path):
    pytest.importorskip("pupil_detectors")
    frames = tmp_path / "frames"
    write_eye_frames(frames, 3, seed=2)
    line = eye.peer_loop(frames, tmp_path / "peer.csv")
    assert eye.SUMMARY.search(line)
    assert len(list(csv.DictReader((tmp_path / "peer.csv").open()))) == 3


def test_eye_confidence_bench_fits_one_coefficient_per_feature():
    result = eye.run(_args("--fit-confidence", "--scenes", "3", "--scene-frames", "3",
                           "--scenarios", "eye", "--scenario-frames", "4", "--methods", "dt"))
    assert len(result["coefficients"]) == len(confidence_model.FEATURES) + 1
    assert 0 < result["right"] <= result["fits"] <= 3 * 3 + 4
    assert any(line.startswith("COEFFICIENTS = ") for line in result["report"])
    assert 0.0 <= result["found_threshold"] <= 1.0
