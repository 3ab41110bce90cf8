"""``simulate testcard --mcap``: a simulated scene in the recording's layout, its truth on
/truth/..., read back frame for frame and played through the loop."""

from __future__ import annotations

import json

import numpy as np

from appliance.cli import main as cli_main
from appliance.recording.mcap_file import Recording, decode_image, decode_intrinsics
from appliance.recording.replay import replay
from simulator.scenario import load_scenario, scene_class


def test_a_simulated_stereo_scene_reads_back_with_its_truth(tmp_path):
    out = tmp_path / "stereo.mcap"
    assert cli_main(["simulate", "testcard", "--scenario", "testcard-stereo", "--mcap", str(out),
                     "--frames", "6", "--seed", "3"]) == 0
    recording = Recording(out)
    assert recording.devices["testcard_stereo"]["kind"] == "stereo" and not recording.truncated
    truth = [json.loads(m.data) for m in recording.messages({"/truth/testcard_stereo"})]
    lefts = [m for m in recording.messages({"/testcard_stereo/left/image"})]
    assert len(truth) == len(lefts) == 6
    scenario = load_scenario("testcard-stereo")
    scene = scene_class(scenario.scene)(scenario, 3)
    for index, (message, true) in enumerate(zip(lefts, truth, strict=True)):
        t = index / scene.fps
        assert true["t"] == t and true == {"t": t, **scene.truth(t)}
        assert np.array_equal(decode_image(message), scene.render(t, index + 1)[0])  # lossless
    (right, baseline), = [decode_intrinsics(m) for m in
                          recording.messages({"/testcard_stereo/right/calibration"})]
    assert right == scene.calibration.intrinsics and baseline == scene.calibration.baseline_m


def test_a_simulated_camera_scene_replays_through_the_loop(tmp_path):
    out = tmp_path / "card.mcap"
    assert cli_main(["simulate", "testcard", "--mcap", str(out), "--frames", "15"]) == 0
    config = tmp_path / "stats.toml"
    config.write_text('[estimators.scene_stats]\ncamera = "testcard"\nrate_hz = 30.0\n')
    lines = tmp_path / "stats.jsonl"
    replay(out, config_path=str(config), jsonl=str(lines), speed=0)
    results = [json.loads(line) for line in lines.read_text().splitlines()]
    assert len(results) == 15 and {r["status"] for r in results} == {"valid"}
