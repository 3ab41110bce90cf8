"""Write a scenario's frames to a folder: PNG files, a ``file,timestamp`` manifest, ground truth;
or, with ``--mcap FILE``, to one MCAP file in the layout of ``fieldsense record`` (the frames
and calibration on the device's topics) with the ground truth on ``/truth/<device>``.

    fieldsense simulate testcard --out DIR [--scenario testcard] [--frames 30] [--seed 0]
    fieldsense simulate testcard --mcap FILE [--scenario testcard-stereo] [--frames 30]
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import cv2

from appliance.errors import ConfigError, SimulatorError
from simulator.scenario import load_scenario, scene_class

EPOCH = 1_767_225_600.0  # 2026-01-01T00:00:00Z, the first frame's time


def add_simulate_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", type=Path, default=None, help="folder to write")
    parser.add_argument("--mcap", type=Path, default=None, metavar="FILE",
                        help="write one MCAP file instead, laid out as fieldsense record writes it, "
                             "the ground truth on /truth/<device>")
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


def write_mcap(scenario_name: str, out: Path, frames: int, seed: int) -> str:
    """Render ``frames`` frames into one recording; returns the device's name in it."""
    import json
    import re

    from appliance.recording.mcap_file import RecordingWriter, write_sample, write_truth
    from drivers.samples import Frame, StereoFrame

    scenario = load_scenario(scenario_name)
    scene = scene_class(scenario.scene)(scenario, seed)
    device = re.sub(r"[^A-Za-z0-9_]", "_", scenario.name) or "camera"
    kind = "stereo" if hasattr(scene, "calibration") else "camera"
    topics = [f"/{device}/{side}{what}" for side in (("left/", "right/") if kind == "stereo"
                                                      else ("",)) for what in ("image", "calibration")]
    url = f"sim://{scenario_name}?seed={seed}"
    described = {device: {"kind": kind, "url": url, "topics": topics}}
    config = f'# simulated: {frames} frames of {scenario_name}\n[devices.{device}]\nurl = "{url}"\n'
    writer = RecordingWriter(out, {"config": config, "devices": json.dumps(described)})
    try:
        for index in range(frames):
            t = index / scene.fps
            image = scene.render(t, index + 1)
            stamp = EPOCH + t
            sample = StereoFrame(image[0], image[1], stamp, index + 1, scene.calibration) \
                if kind == "stereo" else Frame(image, stamp, index + 1, scene.intrinsics)
            write_sample(writer, device, sample, calibration=index == 0)
            write_truth(writer, device, {"t": t, **scene.truth(t)}, stamp)
    finally:
        writer.close()
    return device


def simulate_main(args: argparse.Namespace) -> int:
    if (args.out is None) == (args.mcap is None):
        raise ConfigError("simulate testcard: give one of --out DIR (frames, manifest, truth) "
                          "or --mcap FILE")
    if args.mcap is not None:
        device = write_mcap(args.scenario, args.mcap, args.frames, args.seed)
        print(f"wrote {args.frames} frames of {device} with their truth to {args.mcap}")
        return 0
    manifest = write_frames(args.scenario, args.out, args.frames, args.seed)
    print(f"wrote {args.frames} frames to {args.out} (manifest {manifest})")
    return 0
