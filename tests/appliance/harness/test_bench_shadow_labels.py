import argparse

import numpy as np

from appliance.harness.bench import BENCHES, shadow_labels
from simulator.surveillance import write_clip


def _args(**given):
    parser = argparse.ArgumentParser()
    shadow_labels.add_arguments(parser)
    args = parser.parse_args([])
    args.datasets = None
    for key, value in given.items():
        setattr(args, key, value)
    return args


def test_label_check_finds_its_own_labels_equal_and_reports_a_changed_pixel(tmp_path):
    assert BENCHES["shadow-labels"] == "appliance.harness.bench.shadow_labels"
    clip = write_clip(tmp_path / "clip", frames=12, seed=3, width=96, height=64)
    reference = tmp_path / "labels.npz"
    common = {"cdnet": str(clip), "size": "96x64", "frames": 12}
    shadow_labels.run(_args(write=str(reference), **common))
    assert shadow_labels.run(_args(against=str(reference), **common))["compare"]["pixels_differ"] == 0
    with np.load(reference) as stored:
        labels = stored["labels"].copy()
    labels[5, 10, 20] = 50 if labels[5, 10, 20] != 50 else 255
    np.savez_compressed(reference, labels=labels)
    result = shadow_labels.run(_args(against=str(reference), **common))["compare"]
    assert result["pixels_differ"] == 1 and result["frames_differ"] == 1
    assert sum(result["moves"].values()) == 1


def test_label_check_without_a_file_to_write_or_read_does_nothing():
    assert "skipped" in shadow_labels.run(_args())["report"][0]
