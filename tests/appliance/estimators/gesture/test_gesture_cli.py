"""``fieldsense simulate gestures`` -> ``gesture train`` -> ``recognize`` / ``primitives``."""

from __future__ import annotations

import json

import numpy as np
import pytest

from appliance.cli import main
from appliance.errors import InputError


def test_simulate_train_recognize_primitives(tmp_path, capsys):
    train, test, model = tmp_path / "train", tmp_path / "test", tmp_path / "model.json"
    gestures = "point_right,raise_hand,stop,move_left"
    assert main(["simulate", "gestures", "--persons", "2", "--reps", "3", "--out", str(train),
                 "--gestures", gestures]) == 0
    assert main(["simulate", "gestures", "--persons", "1", "--reps", "1", "--out", str(test),
                 "--gestures", gestures, "--seed", "5"]) == 0
    header = (train / "stop" / "p1_r1.csv").read_text().splitlines()[0]
    assert header == "time_s,station,x_cm,y_cm,z_cm,azimuth_deg,elevation_deg,roll_deg"
    assert main(["gesture", "train", str(train), "--out", str(model), "--primitives", "5"]) == 0
    capsys.readouterr()
    files = sorted(str(p) for p in test.glob("*/*.csv"))
    assert main(["gesture", "recognize", "--model", str(model), *files]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[0] == "file,start_s,end_s,label,confidence"
    rows = [line.split(",") for line in lines[1:]]
    assert len(rows) == len(files)
    for path, start, end, label, confidence in rows:
        assert f"/{label}/" in path and float(start) < float(end) and 0 <= float(confidence) <= 1
    assert main(["gesture", "recognize", "--model", str(model), "--json", *files]) == 0
    found = json.loads(capsys.readouterr().out)
    assert [[g["file"], f"{g['start_s']:.3f}", g["label"]] for g in found] == \
        [[path, start, label] for path, start, _, label, _ in rows]
    assert main(["gesture", "primitives", "--model", str(model), "--curves", "4"]) == 0
    out = capsys.readouterr().out
    assert "error_5" in out and out.count("raise_hand,") == 6  # 5 primitives + the error row
    curves = {line.split(",")[0]: [float(v) for v in line.split("#")[0].split(",")[1:]]
              for line in out.splitlines() if line.startswith(("no_density", "density"))}
    assert set(curves) == {"no_density", "density", "no_density+optimised", "density+optimised"}
    assert all(len(v) == 4 for v in curves.values())
    assert curves["no_density+optimised"][-1] <= curves["no_density"][-1] + 1e-6


def test_bad_input_names_the_file_and_line(tmp_path, capsys):
    folder = tmp_path / "data" / "wave"
    folder.mkdir(parents=True)
    (folder / "a.csv").write_text("time_s,station,x_cm,y_cm,z_cm\n0.0,1,1,2,3\n0.1,2,x,2,3\n")
    assert main(["gesture", "train", str(tmp_path / "data"), "--out", str(tmp_path / "m.json")]) == 2
    assert f"{folder / 'a.csv'}:3: not a number" in capsys.readouterr().err
    (tmp_path / "m.json").write_text("{}")
    assert main(["gesture", "primitives", "--model", str(tmp_path / "m.json")]) == 2
    assert "not a gesture model" in capsys.readouterr().err
    assert main(["gesture", "train", str(tmp_path / "data"), "--out", str(tmp_path / "m.json"),
                 "--shrink", "1.5"]) == 2
    assert "--shrink: 1.5 is not in [0, 1]" in capsys.readouterr().err
    (tmp_path / "m.json").write_text('{"version": 7}')
    assert main(["gesture", "primitives", "--model", str(tmp_path / "m.json")]) == 2
    assert "version 7 is not supported (1, 2, 3 or 4)" in capsys.readouterr().err


def test_train_with_fixed_settings_writes_them_into_the_model(tmp_path, capsys):
    train, model = tmp_path / "train", tmp_path / "model.json"
    assert main(["simulate", "gestures", "--persons", "3", "--reps", "2", "--out", str(train),
                 "--gestures", "point_right,stop"]) == 0
    assert main(["gesture", "train", str(train), "--out", str(model), "--features", "angles",
                 "--shrink", "0.5", "--no-align", "--at", "primitives", "--reject-quantile", "0.9"]) == 0
    assert "features angles, shrink 0.5" in capsys.readouterr().err
    params = json.loads(model.read_text())["params"]
    assert params["reject_quantile"] == 0.9
    assert (params["features"], params["shrink"], params["align"], params["at"]) == ("angles", 0.5, False,
                                                                                     "primitives")


def test_train_defaults_are_fixed_settings_and_auto_searches_them(tmp_path, capsys):
    train, model = tmp_path / "train", tmp_path / "model.json"
    assert main(["simulate", "gestures", "--persons", "2", "--reps", "2", "--out", str(train),
                 "--gestures", "point_right,stop,raise_hand,move_left"]) == 0
    assert main(["gesture", "train", str(train), "--out", str(model)]) == 0
    assert "velocity 1, window 10, angles 0.5, posture 0.5, nearest 3, tangent 1, contrast 0.5" in \
        capsys.readouterr().err
    assert main(["gesture", "train", str(train), "--out", str(model), "--contrast", "auto",
                 "--tangent", "auto", "--velocity", "auto", "--window", "auto"]) == 0
    settings = json.loads(model.read_text())["exemplars"]["settings"]
    assert settings["contrast"] in (0.0, 0.5, 1.0, 2.0) and settings["tangent"] in (0.0, 0.5, 1.0)
    assert settings["velocity"] in (1.0, 2.0, 4.0) and settings["window"] in (5, 10)
    assert main(["gesture", "train", str(train), "--out", str(model), "--contrast", "5"]) == 2
    assert "--contrast: 5 is not in [0, 4]" in capsys.readouterr().err


def test_train_writes_the_exemplar_settings_and_refuses_bad_ones(tmp_path, capsys):
    train, model = tmp_path / "train", tmp_path / "model.json"
    assert main(["simulate", "gestures", "--persons", "2", "--reps", "2", "--out", str(train),
                 "--gestures", "point_right,stop,raise_hand"]) == 0
    assert main(["gesture", "train", str(train), "--out", str(model), "--velocity", "4", "--window", "7",
                 "--false-reject", "0.1", "--angles", "1", "--nearest", "2", "--tangent", "0.5",
                 "--posture", "0"]) == 0
    assert "decided by exemplars: velocity 4, window 7, angles 1, posture 0, nearest 2, tangent 0.5" in \
        capsys.readouterr().err
    raw = json.loads(model.read_text())
    assert raw["version"] == 4
    calibration = raw["exemplars"]["calibration"]
    assert calibration["false_reject"] == 0.1 and calibration["persons"] == 2
    assert calibration["n"] == len(calibration["scores"]) == 12  # every training gesture, left out
    keys = ("velocity", "window", "false_reject", "angles", "nearest", "tangent")
    assert {k: raw["exemplars"]["settings"][k] for k in keys} == {
        "velocity": 4.0, "window": 7, "false_reject": 0.1, "angles": 1.0, "nearest": 2, "tangent": 0.5}
    assert main(["gesture", "train", str(train), "--out", str(model), "--tangent", "much"]) == 2
    assert "--tangent" in capsys.readouterr().err
    assert main(["gesture", "train", str(train), "--out", str(model), "--window", "0"]) == 2
    assert "--window: 0 is not in [1, 1000]" in capsys.readouterr().err
    assert main(["gesture", "train", str(train), "--out", str(model), "--nearest", "0"]) == 2
    assert "--nearest: 0 is not in [1, 100]" in capsys.readouterr().err
    assert main(["gesture", "train", str(train), "--out", str(model), "--recogniser", "mahalanobis"]) == 0
    assert json.loads(model.read_text())["version"] == 2


def test_a_positions_only_file_reads_the_same_by_either_reader(tmp_path, monkeypatch):
    from appliance.estimators.gesture import trials
    from appliance.estimators.gesture.trials import read_trial, write_trial

    rng = np.random.default_rng(0)
    times = np.arange(20) / 30.0
    positions = rng.normal(0.0, 30.0, (20, 4, 3)).round(2)
    fast = tmp_path / "s1_t1.csv"
    write_trial(fast, times, positions, None)
    a = read_trial(fast)
    monkeypatch.setattr(trials, "_positions_only", lambda path, part_of, has_torso: None)  # line by line
    b = read_trial(fast)
    monkeypatch.undo()
    assert np.array_equal(a.times, b.times) and np.allclose(a.positions, b.positions)
    assert np.allclose(a.positions, positions) and a.torso_quaternion is None
    gap = tmp_path / "s1_t2.csv"  # the wrist's row at 0.1 s missing: that time is left out by both
    gap.write_text("".join(line for line in fast.read_text().splitlines(True)
                           if not line.startswith("0.1000,4,")), encoding="utf-8")
    c = read_trial(gap)
    monkeypatch.setattr(trials, "_positions_only", lambda path, part_of, has_torso: None)
    d = read_trial(gap)
    monkeypatch.undo()
    assert len(c.times) == 19 and 0.1 not in np.round(c.times, 4)
    assert np.array_equal(c.times, d.times) and np.allclose(c.positions, d.positions)
    bad = tmp_path / "s1_t3.csv"
    bad.write_text(fast.read_text().replace("\n0.0333,", "\nnan,", 1), encoding="utf-8")
    with pytest.raises(InputError, match=r"s1_t3\.csv:\d+: not a finite number"):
        read_trial(bad)
