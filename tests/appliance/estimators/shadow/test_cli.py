from pathlib import Path

import cv2
import numpy as np

from appliance.cli import main
from simulator.surveillance import write_clip


def test_segment_then_evaluate_a_simulated_clip(tmp_path: Path, capsys):
    clip = write_clip(tmp_path / "clip", frames=60, seed=2, width=160, height=120, fps=10.0)
    roi = np.full((120, 160), 255, np.uint8)
    roi[:, :8] = 0
    cv2.imwrite(str(tmp_path / "roi.png"), roi)
    out = tmp_path / "labels"
    assert main(["shadow", "segment", "--frames", str(clip / "input" / "*.png"),
                 "--roi", str(tmp_path / "roi.png"), "--out", str(out), "--preset", "enhanced"]) == 0
    written = sorted(p.name for p in out.iterdir())
    assert written == sorted(p.name for p in (clip / "input").iterdir())
    labels = cv2.imread(str(out / written[-1]), cv2.IMREAD_UNCHANGED)
    assert labels.dtype == np.uint8 and labels.ndim == 2
    assert set(np.unique(labels)) <= {0, 50, 255}
    assert not labels[:, :8].any()
    capsys.readouterr()
    first, last = (int(v) for v in (clip / "temporalROI.txt").read_text().split())
    assert main(["shadow", "evaluate", "--pred", str(out), "--gt", str(clip / "groundtruth"),
                 "--roi", str(tmp_path / "roi.png"), "--range", str(first), str(last), "--json"]) == 0
    report = capsys.readouterr().out
    assert '"F"' in report and '"eta"' in report


def test_segment_reports_a_missing_folder(tmp_path: Path, capsys):
    assert main(["shadow", "segment", "--frames", str(tmp_path / "nothing"), "--out",
                 str(tmp_path / "o")]) == 2
    assert "--frames" in (err := capsys.readouterr().err) and "nothing" in err
    assert "no such file or folder" in err  # reported as missing, not as an empty folder
    assert not (tmp_path / "o").exists()


def test_calibrate_writes_an_angle(tmp_path: Path, capsys):
    clip = write_clip(tmp_path / "clip", frames=4, seed=1, width=96, height=64)
    assert main(["shadow", "calibrate", "--frames", str(clip / "input"),
                 "--out", str(tmp_path / "angle.json")]) == 0
    assert "angle_deg" in (tmp_path / "angle.json").read_text()


def test_segment_writes_overlays_and_a_summary_on_stderr(tmp_path: Path, capsys):
    clip = write_clip(tmp_path / "clip", frames=50, seed=3, width=160, height=120, fps=10.0)
    out, overlay = tmp_path / "labels", tmp_path / "overlay"
    assert main(["shadow", "segment", "--frames", str(clip / "input"), "--out", str(out),
                 "--overlay", str(overlay), "--light", str(clip / "light.csv")]) == 0
    captured = capsys.readouterr()
    assert "wrote 50 label images" in captured.err and "ms CPU per frame" in captured.err
    assert captured.out == ""
    names = sorted(p.name for p in overlay.iterdir())
    assert names == sorted(p.name for p in out.iterdir())
    frame = cv2.imread(str(clip / "input" / names[-1]))
    labels = cv2.imread(str(out / names[-1]), cv2.IMREAD_UNCHANGED)
    picture = cv2.imread(str(overlay / names[-1]))
    assert picture.shape == frame.shape
    obj = labels == 255
    assert obj.any()
    # object pixels tinted red: red up, blue down against the frame
    assert picture[obj][:, 2].mean() > frame[obj][:, 2].mean()
    assert picture[labels == 0][:, 1].mean() >= frame[labels == 0][:, 1].mean() - 1  # boxes only


def test_segment_rejects_a_bad_ratio_and_light_with_ratio(tmp_path: Path, capsys):
    clip = write_clip(tmp_path / "clip", frames=2, seed=3, width=96, height=64)
    args = ["shadow", "segment", "--frames", str(clip / "input"), "--out", str(tmp_path / "o")]
    assert main([*args, "--ratio", "0.5,0.6"]) == 2
    assert "--ratio" in capsys.readouterr().err
    assert main([*args, "--light", str(clip / "light.csv"), "--ratio", "0.5,0.6,0.7"]) == 2
    assert "--light" in capsys.readouterr().err
    (tmp_path / "bad.csv").write_text("file,time\nx.png,0\n")
    assert main([*args, "--light", str(tmp_path / "bad.csv")]) == 2
    assert "illumination estimate" in capsys.readouterr().err
