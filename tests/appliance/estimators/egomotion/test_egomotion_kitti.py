import numpy as np
import pytest

from appliance.errors import ConfigError
from appliance.estimators.egomotion import kitti, twist


def poses(n=60, step=2.0):
    out = [np.eye(4)]
    for i in range(1, n):
        out.append(out[-1] @ twist.exp(np.array([0.0, 0.0, step, 0.0, 0.01 * np.sin(i / 5), 0.0])))
    return np.array(out)


def test_pose_file_round_trip(tmp_path):
    truth = poses()
    kitti.write_poses(tmp_path / "p.txt", truth)
    lines = (tmp_path / "p.txt").read_text().splitlines()
    assert len(lines) == len(truth) and all(len(line.split()) == 12 for line in lines)
    np.testing.assert_allclose(kitti.read_poses(tmp_path / "p.txt"), truth, atol=1e-8)


def test_calib_labelled_and_bare(tmp_path):
    p0 = np.array([[700.0, 0, 600, 0], [0, 700, 180, 0], [0, 0, 1, 0]])
    p1 = p0.copy()
    p1[0, 3] = -378.0
    kitti.write_calib(tmp_path / "calib.txt", p0, p1)
    with open(tmp_path / "calib.txt", "a") as handle:
        handle.write("P2: " + " ".join(["1"] * 12) + "\nTr: " + " ".join(["0"] * 12) + "\n")
    for got, want in zip(kitti.read_calib(tmp_path / "calib.txt"), (p0, p1), strict=True):
        np.testing.assert_allclose(got, want)
    (tmp_path / "bare.txt").write_text("\n".join(" ".join(map(str, p.ravel())) for p in (p0, p1)))
    np.testing.assert_allclose(kitti.read_calib(tmp_path / "bare.txt")[1], p1)


def test_bad_files_name_file_and_line(tmp_path):
    (tmp_path / "calib.txt").write_text("P0: 1 2 3\nP1: " + " ".join(["1"] * 12) + "\n")
    with pytest.raises(ConfigError, match=r"calib.txt:1: expected 12"):
        kitti.read_calib(tmp_path / "calib.txt")
    (tmp_path / "p.txt").write_text(" ".join(["1"] * 12) + "\n" + " ".join(["x"] * 12) + "\n")
    with pytest.raises(ConfigError, match=r"p.txt:2: not a list of numbers"):
        kitti.read_poses(tmp_path / "p.txt")


def test_evaluation_figures():
    truth = poses()
    perfect = kitti.evaluate(truth, truth)
    assert perfect.end_drift_pct == pytest.approx(0.0, abs=1e-9)
    assert perfect.segment_translation_pct == pytest.approx(0.0, abs=1e-9)
    shifted = truth.copy()
    shifted[-1, :3, 3] += [1.18, 0.0, 0.0]
    evaluation = kitti.evaluate(shifted, truth)
    assert evaluation.path_length_m == pytest.approx(118.0, rel=1e-4)
    assert evaluation.end_drift_pct == pytest.approx(1.0, rel=1e-4)
    assert evaluation.segments > 0
    assert evaluation.segment_lengths_m == (100,)
    longer = truth[:40].copy()
    longer[:, :3, 3] *= 1.01  # 1 % too long everywhere
    short = kitti.evaluate(longer, truth[:40])  # 78 m, under 100 m: a tenth of the lengths
    assert short.segment_lengths_m == (10, 20, 30, 40, 50, 60, 70)
    assert 1.0 < short.segment_translation_pct < 1.25  # over the nominal length, as the devkit
    assert "10, 20" in short.report()[-1]
    tiny = kitti.evaluate(truth[:2], truth[:2])
    assert tiny.segment_translation_pct is None and "none" in tiny.report()[-1]
