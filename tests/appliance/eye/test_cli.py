import csv
import math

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
