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
