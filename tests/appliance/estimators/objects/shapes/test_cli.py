"""`fieldsense shapes classify / retrieve / train` on files in users' layout."""

from __future__ import annotations

import csv
import os

import cv2

from appliance.cli import main

from .conftest import draw


def _write(folder, name, mask):
    folder.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(folder / name), mask.astype("uint8") * 255)


def _rows(path):
    with open(path) as stream:
        return list(csv.DictReader(stream))


def test_classify_by_a_training_folder_writes_paths_as_given(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    _write(tmp_path / "train" / "hand", "a.png", draw("hand"))
    _write(tmp_path / "train" / "star", "a.png", draw("star"))
    _write(tmp_path / "new", "h.png", draw("hand", turn_deg=45))
    _write(tmp_path / "new", "s.png", draw("star", scale=0.6, mirror=True))
    (tmp_path / "new" / "broken.png").write_text("no image")
    code = main(
        [
            "shapes",
            "classify",
            "--train",
            "train",
            "--shapes",
            "new/h.png",
            "new/broken.png",
            "new/s.png",
            "--out",
            "out.csv",
        ]
    )
    assert code == 2  # the broken file, after writing the others
    assert "new/broken.png: not an image" in capsys.readouterr().err
    rows = _rows(tmp_path / "out.csv")
    assert [(r["file"], r["label"]) for r in rows] == [("new/h.png", "hand"), ("new/s.png", "star")]
    assert all(float(r["distance"]) >= 0 for r in rows)


def test_train_then_classify_with_the_model(tmp_path):
    _write(tmp_path / "train" / "hand", "a.png", draw("hand"))
    _write(tmp_path / "train" / "blob", "a.png", draw("blob"))
    _write(tmp_path, "q.png", draw("blob", turn_deg=80))
    assert main(["shapes", "train", str(tmp_path / "train"), "--out", str(tmp_path / "m.npz")]) == 0
    assert (
        main(
            [
                "shapes",
                "classify",
                "--model",
                str(tmp_path / "m.npz"),
                "--shapes",
                str(tmp_path / "q.png"),
                "--out",
                str(tmp_path / "o.csv"),
            ]
        )
        == 0
    )
    assert _rows(tmp_path / "o.csv")[0]["label"] == "blob"


def test_retrieve_ranks_every_shape_against_the_others(tmp_path):
    shapes = tmp_path / "shapes"
    for kind in ("hand", "star"):
        for k, turn in enumerate((0, 40, 90)):
            _write(shapes / kind, f"{k}.png", draw(kind, turn_deg=turn))
    given = str(shapes) + os.sep  # a trailing separator stays as given
    assert (
        main(["shapes", "retrieve", "--shapes", given, "--top", "2", "--out", str(tmp_path / "r.csv")]) == 0
    )
    rows = _rows(tmp_path / "r.csv")
    assert len(rows) == 6 * 2
    assert rows[0]["query"] == given + os.path.join("hand", "0.png")
    for row in rows:
        assert row["query"] != row["match"] and row["rank"] in ("1", "2")
        assert row["query"].split(os.sep)[-2] == row["match"].split(os.sep)[-2]  # its class-mates first
    distances = [float(r["distance"]) for r in rows[:2]]
    assert distances == sorted(distances)


def test_a_missing_folder_is_a_clear_error(tmp_path, capsys):
    assert (
        main(["shapes", "retrieve", "--shapes", str(tmp_path / "none"), "--out", str(tmp_path / "r.csv")])
        == 2
    )
    assert "no such folder" in capsys.readouterr().err
    assert (
        main(
            [
                "shapes",
                "classify",
                "--train",
                str(tmp_path),
                "--shapes",
                "x.png",
                "--out",
                str(tmp_path / "o.csv"),
            ]
        )
        == 2
    )
    assert "no class folders" in capsys.readouterr().err
