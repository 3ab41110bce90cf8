import csv
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from appliance.cli import main
from appliance.estimators.illumination.cli import COLUMNS


def test_estimate_writes_the_issue_columns(sequence, tmp_path, capsys):
    out = tmp_path / "light.csv"
    assert main(["illumination", "estimate", "--scene", str(sequence / "scene.toml"), "--frames",
                 str(sequence / "manifest.csv"), "--out", str(out)]) == 0
    assert "ray engine" in capsys.readouterr().out
    rows = list(csv.reader(out.open()))
    assert rows[0] == COLUMNS
    assert len(rows) == 9
    truth = list(csv.DictReader((sequence / "truth.csv").open()))
    first = dict(zip(rows[0], rows[1], strict=True))
    assert first["file"] == "frames/000000.png" and first["mode"] == "known"
    assert float(first["sun_azimuth_deg"]) == pytest.approx(float(truth[0]["sun_azimuth_deg"]), abs=1e-6)
    assert float(first["direct_g"]) == pytest.approx(float(truth[0]["direct_g"]), rel=0.06)


def test_estimate_mode_on_two_frames(sequence, tmp_path):
    manifest = tmp_path / "m.csv"
    lines = (sequence / "manifest.csv").read_text().splitlines()
    manifest.write_text("\n".join(lines[0:1] + [f"{sequence}/{line}" for line in lines[1:3]]) + "\n")
    out = tmp_path / "light.csv"
    assert main(["illumination", "estimate", "--scene", str(sequence / "scene.toml"), "--frames",
                 str(manifest), "--sun", "estimate", "--out", str(out)]) == 0
    rows = list(csv.DictReader(out.open()))
    truth = list(csv.DictReader((sequence / "truth.csv").open()))
    for row, true in zip(rows, truth, strict=False):
        assert row["mode"] == "estimate"
        assert abs(float(row["sun_elevation_deg"]) - float(true["sun_elevation_deg"])) < 2.0
        assert np.isfinite(float(row["ambient_r"]))


def test_bad_scene_gives_exit_code_and_key(sequence, tmp_path, capsys):
    bad = tmp_path / "scene.toml"
    bad.write_text((sequence / "scene.toml").read_text().replace("fx =", "fz ="))
    code = main(["illumination", "estimate", "--scene", str(bad), "--frames", str(sequence / "manifest.csv"),
                 "--out", str(tmp_path / "x.csv")])
    assert code == 2
    assert "camera.fz" in capsys.readouterr().err


def test_estimate_reads_a_manifest_with_the_drivers_header(sequence, tmp_path):
    """One manifest format: ``file,timestamp`` (the file:// driver's name) works like ``file,time``."""
    lines = (sequence / "manifest.csv").read_text().splitlines()
    manifest = tmp_path / "m.csv"
    manifest.write_text("\n".join(["file,timestamp", f"{sequence}/{lines[1]}"]) + "\n")
    out = tmp_path / "light.csv"
    assert main(["illumination", "estimate", "--scene", str(sequence / "scene.toml"), "--frames",
                 str(manifest), "--out", str(out)]) == 0
    rows = list(csv.DictReader(out.open()))
    assert [r["time"] for r in rows] == [lines[1].split(",")[1]]


def test_missing_manifest_is_named(sequence, tmp_path, capsys):
    code = main(["illumination", "estimate", "--scene", str(sequence / "scene.toml"), "--frames",
                 str(tmp_path / "none.csv"), "--out", str(tmp_path / "x.csv")])
    assert code == 2
    assert "none.csv" in (err := capsys.readouterr().err) and "cannot read" in err
    assert not (tmp_path / "x.csv").exists()


def test_illumination_estimate_checks_the_frame_size(sequence, tmp_path, capsys):
    copy = tmp_path / "seq"
    shutil.copytree(sequence, copy)
    frame = sorted((copy / "frames").glob("*.png"))[3]
    image = cv2.imread(str(frame))
    cv2.imwrite(str(frame), cv2.resize(image, (image.shape[1] // 2, image.shape[0] // 2)))
    out = tmp_path / "light.csv"
    assert main(["illumination", "estimate", "--scene", str(copy / "scene.toml"), "--frames",
                 str(copy / "manifest.csv"), "--samples", "60", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"skipped {frame}: 160x120, the scene's camera is 320x240" in err
    rows = list(csv.DictReader(out.open()))
    assert len(rows) == 7 and frame.name not in {Path(r["file"]).name for r in rows}
