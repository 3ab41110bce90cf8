"""Benches find real data by argument only: a given folder lacking its data is a clear error."""

from __future__ import annotations

import argparse

import pytest

from appliance.cli import main
from appliance.errors import DatasetError
from appliance.harness.bench import dataset_folder


def args(**options):
    return argparse.Namespace(**{"kitti": None, "datasets": None, **options})


def test_a_given_folder_is_used_and_one_without_its_data_is_an_error(tmp_path):
    (tmp_path / "poses.txt").write_text("")
    assert dataset_folder(args(kitti=tmp_path), "kitti", "kitti-06-excerpt", "poses.txt") == (tmp_path, "")
    with pytest.raises(DatasetError, match=r"--kitti .*empty: no poses.txt there"):
        dataset_folder(args(kitti=tmp_path / "empty"), "kitti", "kitti-06-excerpt", "poses.txt")


def test_datasets_folder_gives_the_usual_name_and_nothing_given_skips(tmp_path):
    (tmp_path / "kitti-06-excerpt").mkdir()
    (tmp_path / "kitti-06-excerpt" / "poses.txt").write_text("")
    folder, _ = dataset_folder(args(datasets=tmp_path), "kitti", "kitti-06-excerpt", "poses.txt")
    assert folder == tmp_path / "kitti-06-excerpt"
    folder, note = dataset_folder(args(), "kitti", "kitti-06-excerpt", "poses.txt")
    assert folder is None and "--kitti DIR" in note and "skipped" in note
    folder, note = dataset_folder(args(datasets=tmp_path / "x"), "kitti", "kitti-06-excerpt", "poses.txt")
    assert folder is None and "not found under --datasets" in note


def test_the_bench_command_names_a_missing_dataset(tmp_path, capsys):
    assert main(["bench", "egomotion", "--kitti", str(tmp_path / "nowhere"), "--routes", ""]) == 1
    assert f"--kitti {tmp_path / 'nowhere'}: no poses.txt there" in capsys.readouterr().err
    assert main(["bench", "egomotion", "--datasets", str(tmp_path / "nowhere")]) == 1
    assert f"--datasets {tmp_path / 'nowhere'}: no such folder" in capsys.readouterr().err
