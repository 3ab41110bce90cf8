"""Write a scenario's frames to a folder: PNG files, a ``file,timestamp`` manifest, ground truth.

    fieldsense simulate testcard --out DIR [--scenario testcard] [--frames 30] [--seed 0]
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import cv2

from appliance.errors import SimulatorError
from simulator.scenario import load_scenario, scene_class

EPOCH = 1_767_225_600.0  # 2026-01-01T00:00:00Z, the first frame's time


def add_simulate_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, type=Path, help="folder to write")
    parser.add_argument("--scenario", default="testcard", help="shipped scenario name or .toml path")
    parser.add_argument("--frames", type=int, default=30, help="number of frames")
    parser.add_argument("--seed", type=int, default=0)


def write_frames(scenario_name: str, out: Path, frames: int, seed: int) -> Path:
    """Render ``frames`` frames; returns the manifest path. Stereo scenes write left/right folders."""
    scenario = load_scenario(scenario_name)
    scene = scene_class(scenario.scene)(scenario, seed)
    out.mkdir(parents=True, exist_ok=True)
    manifest = out / "manifest.csv"
    truth_path = out / "truth.csv"
    with manifest.open("w", newline="") as m, truth_path.open("w", newline="") as g:
        rows, truths = csv.writer(m), None
        rows.writerow(["file", "timestamp"])
        for index in range(frames):
            t = index / scene.fps
            image = scene.render(t, index + 1)
            name = f"{index:06d}.png"
            if isinstance(image, tuple):
                for side, picture in zip(("left", "right"), image, strict=True):
                    (out / side).mkdir(exist_ok=True)
                    _write(out / side / name, picture)
                rows.writerow([f"left/{name}", f"{EPOCH + t:.6f}"])
            else:
                _write(out / name, image)
                rows.writerow([name, f"{EPOCH + t:.6f}"])
            truth = scene.truth(t)
            if truths is None:
                truths = csv.DictWriter(g, ["file", "t", *truth])
                truths.writeheader()
            truths.writerow({"file": name, "t": f"{t:.6f}", **truth})
    return manifest


def _write(path: Path, image) -> None:
    if not cv2.imwrite(str(path), image):
        raise SimulatorError(f"cannot write {path}")


def simulate_main(args: argparse.Namespace) -> int:
    manifest = write_frames(args.scenario, args.out, args.frames, args.seed)
    print(f"wrote {args.frames} frames to {args.out} (manifest {manifest})")
    return 0
