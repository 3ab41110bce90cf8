"""Bad input to the offline commands: one-line errors (exit 2), never a traceback; a bad frame
or file in a batch is reported, skipped and counted, the good ones are all written."""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from appliance.cli import main
from simulator.eye import write_eye_frames


def run(*argv: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "appliance.cli", *argv], capture_output=True,
                          text=True, timeout=300)


@pytest.mark.parametrize("argv, expected", [
    (["eye", "track", "--frames", "x", "--method", "ac", "--particles", "-5", "--out", "o.csv"],
     "--particles: -5 is not a positive number"),
    (["illumination", "estimate", "--scene", "s", "--frames", "m", "--samples", "0", "--out", "o"],
     "--samples: 0 is not a positive number"),
    (["illumination", "estimate", "--scene", "s", "--frames", "m", "--samples", "-3", "--out", "o"],
     "--samples: -3 is not a positive number"),
])
def test_bad_arguments_are_one_line_errors(argv, expected, tmp_path):
    done = subprocess.run([sys.executable, "-m", "appliance.cli", *argv], capture_output=True,
                          text=True, timeout=120, cwd=tmp_path)
    assert done.returncode == 2 and "Traceback" not in done.stderr, done.stderr
    assert expected in done.stderr


def test_a_setting_of_the_wrong_kind_is_named(tmp_path, capsys):
    frames = tmp_path / "frames"
    frames.mkdir()
    cv2.imwrite(str(frames / "a.png"), np.zeros((16, 16, 3), np.uint8))
    assert main(["shadow", "segment", "--frames", str(frames), "--set", "javed.sigma=abc",
                 "--out", str(tmp_path / "o")]) == 2
    assert "--set javed.sigma='abc': expected float" in capsys.readouterr().err


def corrupt(folder: Path, name: str) -> None:
    (folder / name).write_bytes(b"\x89PNG not really")


def test_eye_track_skips_a_corrupt_frame_and_writes_the_rest(tmp_path, capsys):
    frames = tmp_path / "frames"
    write_eye_frames(frames, 5, seed=2)
    names = sorted(p.name for p in frames.glob("*.png"))
    corrupt(frames, names[2])
    out = tmp_path / "track.csv"
    assert main(["eye", "track", "--frames", str(frames), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"skipped {frames / names[2]}: not a readable image" in err
    assert "1 of 5 frames skipped" in err
    rows = list(csv.DictReader(out.open()))
    assert [Path(r["file"]).name for r in rows] == names[:2] + names[3:]


def test_no_output_when_the_input_does_not_exist(tmp_path, capsys):
    out = tmp_path / "track.csv"
    assert main(["eye", "track", "--frames", str(tmp_path / "missing"), "--out", str(out)]) == 2
    assert not out.exists()
    assert main(["shadow", "segment", "--frames", str(tmp_path / "missing"), "--out",
                 str(tmp_path / "labels")]) == 2
    assert "no such file or folder" in capsys.readouterr().err
    assert not (tmp_path / "labels").exists()


def test_shadow_segment_skips_bad_frames_and_writes_the_rest(tmp_path, capsys):
    frames = tmp_path / "frames"
    frames.mkdir()
    rng = np.random.default_rng(1)
    for index in range(5):
        cv2.imwrite(str(frames / f"in{index:06d}.png"), rng.integers(0, 255, (48, 64, 3), np.uint8))
    corrupt(frames, "in000001.png")
    cv2.imwrite(str(frames / "in000003.png"), np.zeros((20, 20, 3), np.uint8))  # another size
    out = tmp_path / "labels"
    assert main(["shadow", "segment", "--frames", str(frames), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "in000001.png: not a readable image" in err and "20x20, the first frame is 64x48" in err
    assert "2 of 5 frames skipped" in err
    assert sorted(p.name for p in out.iterdir()) == ["in000000.png", "in000002.png", "in000004.png"]


def test_gesture_recognize_goes_on_after_bad_files(tmp_path, capsys):
    train, model = tmp_path / "train", tmp_path / "model.json"
    assert main(["simulate", "gestures", "--persons", "2", "--reps", "2", "--out", str(train),
                 "--gestures", "stop,point_right"]) == 0
    assert main(["gesture", "train", str(train), "--out", str(model), "--features", "angles",
                 "--shrink", "0.3", "--floor-deg", "1"]) == 0
    good = sorted(str(p) for p in train.glob("*/*.csv"))[:2]
    binary = tmp_path / "binary.csv"
    binary.write_bytes(bytes(range(256)) * 8)
    nan = tmp_path / "nan.csv"
    lines = Path(good[0]).read_text().splitlines()
    cells = lines[5].split(",")
    cells[2] = "nan"
    nan.write_text("\n".join([*lines[:5], ",".join(cells), *lines[6:]]) + "\n")
    capsys.readouterr()
    assert main(["gesture", "recognize", "--model", str(model), str(binary), good[0], str(nan),
                 good[1]]) == 2
    captured = capsys.readouterr()
    assert f"skipped {binary}: not a CSV text file" in captured.err
    assert f"skipped {nan}:6: not a finite number" in captured.err
    assert "2 of 4 files skipped" in captured.err
    printed = {line.split(",")[0] for line in captured.out.splitlines()[1:]}
    assert printed == set(good)
