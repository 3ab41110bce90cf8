import csv
import math

import pytest

from appliance import cli
from simulator.eye import write_eye_frames


def test_eye_track_end_to_end_on_simulated_frames(tmp_path):
    frames = tmp_path / "frames"
    write_eye_frames(frames, 12, seed=3)
    out = tmp_path / "track.csv"
    assert cli.main(["eye", "track", "--frames", str(frames), "--out", str(out)]) == 0
    with out.open() as handle:
        reader = csv.DictReader(handle)
        assert reader.fieldnames == ["file", "found", "cx", "cy", "axis1", "axis2", "angle_deg",
                                     "confidence"]
        rows = list(reader)
    truth = list(csv.DictReader((frames / "truth.csv").open()))
    assert [r["file"].rsplit("/", 1)[-1] for r in rows] == [t["file"] for t in truth]
    for got, want in zip(rows, truth, strict=True):
        if want["found"] == "1":
            assert got["found"] == "1"
            error = math.hypot(float(got["cx"]) - float(want["cx"]), float(got["cy"]) - float(want["cy"]))
            assert error < 1.0
            assert float(got["axis1"]) >= float(got["axis2"])
        assert 0.0 <= float(got["confidence"]) <= 1.0


def test_eye_track_with_roi_reports_input_pixels(tmp_path):
    frames = tmp_path / "frames"
    write_eye_frames(frames, 2, seed=1)
    out = tmp_path / "track.csv"
    assert cli.main(["eye", "track", "--frames", str(frames / "*.png"), "--roi", "10,5,140,110",
                     "--out", str(out)]) == 0
    rows = list(csv.DictReader(out.open()))
    truth = list(csv.DictReader((frames / "truth.csv").open()))
    assert math.hypot(float(rows[0]["cx"]) - float(truth[0]["cx"]),
                      float(rows[0]["cy"]) - float(truth[0]["cy"])) < 1.0


def test_eye_track_names_a_bad_frames_argument(tmp_path, capsys):
    code = cli.main(["eye", "track", "--frames", str(tmp_path / "nothing*.png"), "--out",
                     str(tmp_path / "o.csv")])
    assert code == 2
    assert "--frames" in capsys.readouterr().err


def test_learn_prior_then_track_with_it_and_an_active_contour(tmp_path):
    frames = tmp_path / "frames"
    write_eye_frames(frames, 8, seed=5)
    prior = tmp_path / "prior.json"
    assert cli.main(["eye", "learn-prior", "--frames", str(frames), "--out", str(prior)]) == 0
    out = tmp_path / "track.csv"
    assert cli.main(["eye", "track", "--frames", str(frames), "--method", "ac-em", "--sequence",
                     "--particles", "120", "--prior", str(prior), "--out", str(out)]) == 0
    rows = list(csv.DictReader(out.open()))
    truth = list(csv.DictReader((frames / "truth.csv").open()))
    errors = [math.hypot(float(r["cx"]) - float(t["cx"]), float(r["cy"]) - float(t["cy"]))
              for r, t in zip(rows, truth, strict=True) if r["found"] == "1" and t["found"] == "1"]
    assert len(errors) >= 6 and sorted(errors)[len(errors) // 2] < 1.0


def test_calibrate_gaze_from_a_track_and_targets(tmp_path):
    track = tmp_path / "track.csv"
    targets = tmp_path / "targets.csv"
    with track.open("w") as t, targets.open("w") as g:
        t.write("file,found,cx,cy,axis1,axis2,angle_deg,confidence\n")
        g.write("file,x,y\n")
        for i, (x, y) in enumerate([(a, b) for a in (60, 80, 100) for b in (40, 55, 70)]):
            t.write(f"f{i}.png,1,{x},{y},20,18,0,0.99\n")
            g.write(f"f{i}.png,{(x - 80) * 12 + 960},{(y - 55) * 10 + 540}\n")
    out = tmp_path / "gaze.json"
    assert cli.main(["eye", "calibrate-gaze", "--track", str(track), "--targets", str(targets),
                     "--out", str(out)]) == 0
    from appliance.estimators.eye.gaze import GazeMap

    assert GazeMap.load(out).apply(90, 50) == pytest.approx((1080, 490), abs=1e-6)


def test_eye_track_overlay_draws_the_fit_on_every_frame(tmp_path):
    import cv2
    import numpy as np

    frames = tmp_path / "frames"
    write_eye_frames(frames, 3, seed=2)
    out, overlay = tmp_path / "track.csv", tmp_path / "overlay"
    assert cli.main(["eye", "track", "--frames", str(frames), "--out", str(out),
                     "--overlay", str(overlay)]) == 0
    rows = list(csv.DictReader(out.open()))
    drawn = sorted(p.name for p in overlay.iterdir())
    assert drawn == sorted(r["file"].rsplit("/", 1)[-1] for r in rows)
    for r in rows:
        picture = cv2.imread(str(overlay / r["file"].rsplit("/", 1)[-1]), cv2.IMREAD_COLOR)
        b, g, r_ = (picture[..., k].astype(int) for k in range(3))
        green = (g > b + 60) & (g > r_ + 60)
        green[:20, :] = False  # the label
        ys, xs = np.nonzero(green)
        if r["found"] == "1":  # green pixels lie on the fitted ellipse (and its centre mark)
            distance = np.hypot(xs - float(r["cx"]), ys - float(r["cy"]))
            ring = distance[distance > 4]
            assert ring.size > 20
            assert float(r["axis2"]) / 2 - 2 < np.median(ring) < float(r["axis1"]) / 2 + 2


def test_eye_track_prints_a_timed_summary_and_no_progress_line_off_a_terminal(tmp_path, capsys):
    frames = tmp_path / "frames"
    write_eye_frames(frames, 3, seed=2)
    assert cli.main(["eye", "track", "--frames", str(frames), "--out", str(tmp_path / "t.csv")]) == 0
    err = capsys.readouterr().err
    assert "\r" not in err
    assert "3 frames, pupil found in" in err and "ms a frame" in err and "ms CPU" in err
