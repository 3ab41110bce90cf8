"""Scenario files, determinism, faults syntax, the pty used by serial emulators, and the writer."""

from __future__ import annotations

import csv
import subprocess
import sys

import numpy as np
import pytest
import serial

from appliance.errors import SimulatorError
from simulator.faults import parse_faults
from simulator.pty import PtyPort
from simulator.scenario import load_scenario, parse_scenario, scene_class, shipped


def test_shipped_scenarios_load():
    names = shipped()
    assert {"testcard", "testcard-stereo"} <= set(names)
    for name in names:
        assert load_scenario(name).name == name


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('kind = "camera"\nscene = "testcard"\n', "spec: expected a version"),
        ('spec = "2.0"\nkind = "camera"\nscene = "testcard"\n', "spec 2.0 is not supported"),
        ('spec = "1.0"\nkind = "radar"\nscene = "testcard"\n', "kind: 'radar' is not one of"),
        ('spec = "1.0"\nkind = "camera"\nscene = "moon"\n', "scene: 'moon' is not one of"),
        ('spec = "1.0"\nkind = "camera"\nscene = "testcard"\ncolour = 1\n', "unknown key(s) colour"),
        ('spec = "1.0\n', "not valid TOML"),
    ],
)
def test_bad_scenario_files_are_named(text, message):
    with pytest.raises(SimulatorError) as info:
        parse_scenario(text, "x", "x.toml")
    assert message in str(info.value) and "x.toml" in str(info.value)


def test_scenes_are_deterministic_for_a_seed():
    scenario = load_scenario("testcard")
    cls = scene_class(scenario.scene)
    a, b, c = cls(scenario, 3), cls(scenario, 3), cls(scenario, 4)
    assert np.array_equal(a.render(1.5, 7), b.render(1.5, 7))
    assert not np.array_equal(a.render(1.5, 7), c.render(1.5, 7))
    truth = a.truth(10.0)  # half a swing period: darkest
    assert truth["gain"] == pytest.approx(0.75)
    assert abs(a.render(10.0, 1)[..., 2].mean() - truth["mean_r"]) < 1.0


def test_fault_syntax():
    faults = parse_faults("stall@5:2,disconnect@10.5:3")
    assert [(f.kind, f.start_s, f.duration_s) for f in faults] == [
        ("stall", 5.0, 2.0), ("disconnect", 10.5, 3.0)]
    for bad in ("melt@1:2", "stall@x:1", "stall@1", "stall@1:0"):
        with pytest.raises(ValueError):
            parse_faults(bad)


def test_pty_port_speaks_to_pyserial():
    with PtyPort() as port:
        link = serial.Serial(port.path, 115200, timeout=2.0)
        try:
            link.write(b"P\r")
            assert port.read(timeout=2.0) == b"P\r"
            data = bytes(range(256)) * 4  # binary-safe, CR LF included
            port.write(data)
            assert link.read(len(data)) == data
        finally:
            link.close()


def test_pty_hangup_is_seen_by_the_driver_side():
    port = PtyPort()
    link = serial.Serial(port.path, 115200, timeout=0.5)
    try:
        port.hangup()
        with pytest.raises(serial.SerialException):
            for _ in range(5):
                link.read(1)
                link.write(b"x")
    finally:
        link.close()
        port.close()


def test_writer_makes_frames_manifest_and_truth(tmp_path):
    from simulator.writer import write_frames

    manifest = write_frames("testcard", tmp_path, 4, seed=1)
    rows = list(csv.DictReader(manifest.open()))
    assert [r["file"] for r in rows] == [f"{i:06d}.png" for i in range(4)]
    truth = list(csv.DictReader((tmp_path / "truth.csv").open()))
    assert len(truth) == 4 and "mean_r" in truth[0]
    stereo = write_frames("testcard-stereo", tmp_path / "st", 2, seed=1)
    assert (tmp_path / "st" / "left" / "000001.png").exists()
    assert (tmp_path / "st" / "right" / "000001.png").exists()
    assert stereo.exists()


def test_opening_sim_cameras_imports_no_estimator_code():
    """The simulator stands below the estimators: a bug in an estimator cannot shift the truth."""
    code = ("import sys; from drivers import open_device\n"
            "for url in ('sim://testcard?seed=1', 'sim://outdoor?seed=1', 'sim://eye', 'sim://stereo'):\n"
            "    open_device(url, name='x')\n"
            "print([m for m in sys.modules if m.startswith('appliance.estimators')])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.stdout.strip() == "[]", out.stderr
