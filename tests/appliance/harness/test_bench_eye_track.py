"""``fieldsense bench eye --whole-process`` times ``eye track`` as a whole process and the peer doing the
same job in its own loop."""

import argparse
import csv

import pytest

from appliance.harness.bench import BENCHES, eye
from simulator.eye import write_eye_frames


def _args(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    eye.add_arguments(parser)
    args = parser.parse_args(list(argv))
    args.datasets = None
    return args


def test_eye_track_bench_reads_the_closing_line_of_each_run(tmp_path):
    assert BENCHES["eye"] == "appliance.harness.bench.eye"
    frames = tmp_path / "frames"
    write_eye_frames(frames, 4, seed=1)
    result = eye.run(_args("--whole-process", "--frames", str(frames), "--methods", "dt", "--runs", "2",
                           "--no-peer"))
    assert list(result["results"]) == ["dt"]
    assert len(result["results"]["dt"]) == 2 and all(m["cpu_ms"] > 0 for m in result["results"]["dt"])
    assert result["report"][1].strip().startswith("dt")


def test_eye_track_bench_without_frames_is_skipped():
    assert "skipped" in eye.run(_args("--whole-process", "--runs", "1"))["report"][0]


def test_peer_loop_writes_a_row_a_frame(tmp_path):
    pytest.importorskip("pupil_detectors")
    frames = tmp_path / "frames"
    write_eye_frames(frames, 3, seed=2)
    line = eye.peer_loop(frames, tmp_path / "peer.csv")
    assert eye.SUMMARY.search(line)
    assert len(list(csv.DictReader((tmp_path / "peer.csv").open()))) == 3
