"""The offline CLI end to end on a short simulated route written in KITTI layout."""

import numpy as np
import pytest

from appliance.cli import main
from appliance.estimators.egomotion import kitti


@pytest.fixture(scope="module")
def route(tmp_path_factory):
    out = tmp_path_factory.mktemp("lab")
    assert main(["simulate", "stereo", "--route", "lab", "--out", str(out), "--frames", "12"]) == 0
    return out


def test_simulated_route_is_written_in_kitti_layout(route):
    assert len(list((route / "image_l").glob("*.png"))) == 12
    assert len(list((route / "image_r").glob("*.png"))) == 12
    p0, p1 = kitti.read_calib(route / "calib.txt")
    assert p1[0, 3] < 0 and p0[0, 3] == 0
    assert len(kitti.read_poses(route / "poses.txt")) == 12


@pytest.mark.parametrize("flags", [[], ["--no-scaling"], ["--learn-disparity-offset"],
                                   ["--calibrated-disparity"]])
def test_cli_poses_follow_ground_truth(route, tmp_path, capsys, flags):
    out = tmp_path / "poses.txt"
    code = main(["egomotion", "--calib", str(route / "calib.txt"), "--left", str(route / "image_l"),
                 "--right", str(route / "image_r"), "--out", str(out), *flags])
    assert code == 0
    pred, gt = kitti.read_poses(out), kitti.read_poses(route / "poses.txt")
    assert len(pred) == len(gt)
    np.testing.assert_allclose(pred[0], np.eye(4), atol=1e-12)
    evaluation = kitti.evaluate(pred, gt)
    assert evaluation.end_error_m < 0.02 and evaluation.end_rotation_deg < 0.3
    capsys.readouterr()
    assert main(["egomotion", "evaluate", "--pred", str(out), "--gt", str(route / "poses.txt")]) == 0
    report = capsys.readouterr().out
    assert "drift" in report and "end rotation error" in report


def test_cli_errors_name_what_is_wrong(route, tmp_path, capsys):
    assert main(["egomotion", "--calib", str(route / "calib.txt"), "--left", str(route / "image_l")]) == 2
    assert "--right" in capsys.readouterr().err
    bad = tmp_path / "calib.txt"
    bad.write_text("P0: 1 2\n")
    code = main(["egomotion", "--calib", str(bad), "--left", str(route / "image_l"),
                 "--right", str(route / "image_r"), "--out", str(tmp_path / "p.txt")])
    assert code == 2
    assert "calib.txt:1" in capsys.readouterr().err
    empty = tmp_path / "empty"
    empty.mkdir()
    code = main(["egomotion", "--calib", str(route / "calib.txt"), "--left", str(empty),
                 "--right", str(route / "image_r"), "--out", str(tmp_path / "p.txt")])
    assert code == 2 and "no images" in capsys.readouterr().err


def test_cli_evaluates_and_plots_against_ground_truth(route, tmp_path, capsys):
    out, plot = tmp_path / "poses.txt", tmp_path / "path.png"
    code = main(["egomotion", "--calib", str(route / "calib.txt"), "--left", str(route / "image_l"),
                 "--right", str(route / "image_r"), "--out", str(out), "--gt", str(route / "poses.txt"),
                 "--plot", str(plot)])
    assert code == 0
    assert "APE translation RMSE" in capsys.readouterr().out
    import cv2

    picture = cv2.imread(str(plot))
    assert picture is not None and picture.shape == (800, 800, 3)
    red = (picture[..., 2] > 180) & (picture[..., 1] < 90)
    green = (picture[..., 1] > 140) & (picture[..., 2] < 100)
    assert red.sum() > 50 and green.sum() > 50  # both paths drawn


def test_poses_are_written_as_they_are_computed(route, tmp_path):
    """A run that dies half-way keeps the poses computed before."""
    from appliance.estimators.egomotion import cli

    def dying(count):
        for index, step in enumerate(cli.run_sequence(rig, pairs, params)):
            if index == count:
                raise RuntimeError("power cut")
            yield step

    rig = cli.StereoRig(*kitti.read_calib(route / "calib.txt"))
    pairs = cli.image_pairs(route / "image_l", route / "image_r")
    params = cli.OdometryParams()
    out = tmp_path / "poses.txt"
    with pytest.raises(RuntimeError):
        cli.write_streaming(out, dying(7), len(pairs))
    assert len(kitti.read_poses(out)) == 7


def test_threads_and_prefetch_do_not_change_the_poses(route, tmp_path, capsys):
    outs = []
    for threads in ("1", "2", "3"):  # 3: the next pair read ahead too
        outs.append(tmp_path / f"poses{threads}.txt")
        assert main(["egomotion", "run", "--calib", str(route / "calib.txt"), "--left",
                     str(route / "image_l"), "--right", str(route / "image_r"), "--out", str(outs[-1]),
                     "--threads", threads]) == 0
        err = capsys.readouterr().err
        assert "ms wall in the estimator" in err
        assert f"ms CPU with the images read, {threads} thread(s)" in err
    assert outs[0].read_text() == outs[1].read_text() == outs[2].read_text()


def test_prefetched_pairs_of_another_size_are_an_error(route, tmp_path):
    import cv2

    from appliance.errors import ConfigError
    from appliance.estimators.egomotion.cli import image_pairs, read_pairs

    pairs = image_pairs(route / "image_l", route / "image_r")[:3]
    small = tmp_path / "small.png"
    cv2.imwrite(str(small), np.zeros((10, 10), np.uint8))
    pairs[2] = (small, pairs[2][1])
    with pytest.raises(ConfigError, match=r"small\.png"):
        list(read_pairs(pairs, prefetch=True))
