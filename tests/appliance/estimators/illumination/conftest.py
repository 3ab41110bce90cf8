"""Shared fixtures: one small simulated outdoor sequence per test session (written once)."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from simulator.outdoor import write_sequence

START = "2026-06-21T10:00:00+02:00"


@pytest.fixture(scope="session")
def sequence(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """8 frames at 320x240, 10 minutes apart, albedos in scene.toml."""
    out = tmp_path_factory.mktemp("outdoor")
    write_sequence(out, 8, seed=2, start=START, interval=600.0, scale=0.5)
    return out


def truth_rows(folder: Path) -> list[dict[str, np.ndarray | float | str]]:
    rows = []
    for row in csv.DictReader((folder / "truth.csv").open()):
        rows.append({"file": row["file"], "cloud": float(row["cloud"]),
                     "sun": np.array([float(row[f"sun_{c}"]) for c in "xyz"]),
                     "direct": np.array([float(row[f"direct_{c}"]) for c in "rgb"]),
                     "ambient": np.array([float(row[f"ambient_{c}"]) for c in "rgb"])})
    return rows


@pytest.fixture(scope="session")
def frames(sequence: Path) -> list:
    """(BGR image, epoch s, truth row) of every frame of the sequence."""
    import cv2

    from drivers.frames import read_manifest

    manifest = read_manifest(sequence / "manifest.csv")
    return [(cv2.imread(str(p)), epoch, truth)
            for (p, _, epoch), truth in zip(manifest, truth_rows(sequence), strict=True)]


@pytest.fixture(scope="session")
def illumination(sequence: Path):
    from appliance.estimators.illumination.pipeline import Illumination
    from appliance.estimators.illumination.scene import load_scene

    return Illumination(load_scene(sequence / "scene.toml"))
