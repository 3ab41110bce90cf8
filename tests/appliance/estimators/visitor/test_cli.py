import csv
import json
import stat

import numpy as np
import pytest

from appliance.cli import main
from appliance.estimators.visitor import store

from .kiosk_faces import write_people


@pytest.fixture(scope="module")
def people(tmp_path_factory):
    return write_people(tmp_path_factory.mktemp("people"), list(range(8)))


@pytest.fixture(scope="module")
def tests_faces(tmp_path_factory):
    return write_people(tmp_path_factory.mktemp("probe"), [0, 1, 2, 3, 20, 21, 22], count=3, seed=1)


def read_rows(path):
    with path.open() as handle:
        return list(csv.DictReader(handle))


def test_enroll_writes_only_the_model_with_mode_0600(people, tmp_path, capsys):
    out = tmp_path / "models" / "visitors.npz"
    out.parent.mkdir()
    assert main(["visitor", "enroll", "--people", str(people), "--out", str(out), "--format", "json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["people"] == [f"person{i}" for i in range(8)]
    assert [p.name for p in out.parent.iterdir()] == ["visitors.npz"]
    assert stat.S_IMODE(out.stat().st_mode) == 0o600
    enrolment = store.load(out)
    assert enrolment.names == tuple(summary["people"])
    # features, not images: one row per enrolment variant, of the LTP feature's length
    assert enrolment.features.ndim == 2 and enrolment.features.dtype == np.float32
    assert enrolment.features.shape[1] not in (92 * 112, 64 * 72)


def test_recognize_names_enrolled_people_and_rejects_strangers(people, tests_faces, tmp_path):
    model = tmp_path / "v.npz"
    assert main(["visitor", "enroll", "--people", str(people), "--out", str(model)]) == 0
    faces = f"{tests_faces}/person*/*.png"
    out = tmp_path / "who.csv"
    assert main(["visitor", "recognize", "--model", str(model), "--faces", faces, "--out", str(out)]) == 0
    rows = read_rows(out)
    assert list(rows[0]) == ["file", "label", "confidence"]
    assert all(row["file"].startswith(str(tests_faces)) for row in rows)
    enrolled = [r for r in rows if int(r["file"].split("/")[-2][6:]) < 8]
    strangers = [r for r in rows if r not in enrolled]
    right = sum(r["label"] == r["file"].split("/")[-2] for r in enrolled)
    rejected = sum(r["label"] == "unknown" for r in strangers)
    # an enrolled face is named right or (at worst) unknown, never taken for someone else
    assert all(r["label"] in (r["file"].split("/")[-2], "unknown") for r in enrolled), rows
    assert right >= 0.5 * len(enrolled), rows
    assert rejected >= 0.5 * len(strangers), rows
    assert all(0.0 <= float(r["confidence"]) <= 1.0 for r in rows)


def test_remove_erases_the_person_and_recognition_stops_naming_them(people, tests_faces, tmp_path):
    model = tmp_path / "v.npz"
    main(["visitor", "enroll", "--people", str(people), "--out", str(model)])
    before = store.load(model)
    assert main(["visitor", "remove", "--model", str(model), "--person", "person1"]) == 0
    after = store.load(model)
    assert after.names == tuple(f"person{i}" for i in range(8) if i != 1)
    assert len(after.features) == len(before.features) - int(np.sum(before.labels == 1))
    assert stat.S_IMODE(model.stat().st_mode) == 0o600
    assert [p.name for p in tmp_path.iterdir()] == ["v.npz"]  # no temporary left behind
    out = tmp_path / "who.csv"
    main(["visitor", "recognize", "--model", str(model), "--faces", str(tests_faces / "person1"),
          "--out", str(out)])
    assert all(r["label"] != "person1" for r in read_rows(out))
    out.unlink()
    # removing someone not enrolled is an error naming them; the file is untouched
    assert main(["visitor", "remove", "--model", str(model), "--person", "nobody"]) == 2
    assert store.load(model).names == after.names


def test_recognize_frames_finds_the_face_first(people, tmp_path):
    import cv2

    from simulator.kiosk import face_frame

    model = tmp_path / "v.npz"
    main(["visitor", "enroll", "--people", str(people), "--out", str(model)])
    frames = tmp_path / "frames"
    frames.mkdir()
    rng = np.random.default_rng(9)
    for n in range(3):
        cv2.imwrite(str(frames / f"{n}.png"), face_frame(2, rng))
    cv2.imwrite(str(frames / "empty.png"), np.full((240, 320), 90, np.uint8))
    out = tmp_path / "who.csv"
    assert main(["visitor", "recognize", "--model", str(model), "--frames", str(frames),
                 "--out", str(out)]) == 0
    labels = {r["file"].split("/")[-1]: r["label"] for r in read_rows(out)}
    assert labels["empty.png"] == "unknown"
    assert sum(labels[f"{n}.png"] == "person2" for n in range(3)) >= 2


def test_bad_inputs_are_clear_errors(tmp_path, capsys):
    assert main(["visitor", "recognize", "--model", str(tmp_path / "none.npz"), "--faces", str(tmp_path),
                 "--out", str(tmp_path / "o.csv")]) == 2
    assert "none.npz: no such file" in capsys.readouterr().err
    (tmp_path / "junk.npz").write_bytes(b"not a model")
    assert main(["visitor", "remove", "--model", str(tmp_path / "junk.npz"), "--person", "x"]) == 2
    assert "not a visitor enrolment file" in capsys.readouterr().err
    lonely = tmp_path / "one"
    (lonely / "alice").mkdir(parents=True)
    write_people(tmp_path / "one", [0], count=2)
    assert main(["visitor", "enroll", "--people", str(lonely), "--out", str(tmp_path / "m.npz")]) == 2
    assert not (tmp_path / "m.npz").exists()


def test_erase_deletes_the_model_and_the_estimator_then_knows_nobody(people, tmp_path):
    from appliance.clock import RealClock
    from appliance.estimator import EstimatorContext
    from appliance.estimators.visitor.estimator import VisitorEstimator, VisitorParams

    model = tmp_path / "v.npz"
    main(["visitor", "enroll", "--people", str(people), "--out", str(model)])
    context = EstimatorContext("visitor", None, RealClock(), 15.0)
    estimator = VisitorEstimator(VisitorParams(model_file=str(model)), context)
    assert estimator.recognizer is not None and len(estimator.recognizer.names) == 8
    assert main(["visitor", "erase", "--model", str(model)]) == 0
    assert list(tmp_path.iterdir()) == []
    estimator.command("reload_model", 1)
    assert estimator.recognizer is None


def test_config_names_the_model_and_the_rate(people, tmp_path):
    model = tmp_path / "v.npz"
    main(["visitor", "enroll", "--people", str(people), "--out", str(model)])
    config = tmp_path / "kiosk.toml"
    config.write_text(f"""
[devices.cam]
url = "sim://kiosk"
[estimators.visitor]
camera = "cam"
model_file = "{model}"
far = 0.5
""")
    out = tmp_path / "who.csv"
    assert main(["visitor", "recognize", "--config", str(config), "--faces", str(people / "person0"),
                 "--out", str(out)]) == 0
    assert all(r["label"] == "person0" for r in read_rows(out))
    assert main(["visitor", "recognize", "--faces", str(people), "--out", str(out)]) == 2  # no model
