"""Label check for speed work on the shadow pipeline: run a preset over the first frames of a
CDnet video (resized, ``cv2.setRNGSeed(0)``, one OpenCV thread) and either write every label
image to a reference file or compare them pixel by pixel with one written before.

    fieldsense bench shadow-labels --cdnet DIR --write /tmp/main-labels.npz     # on main's code
    fieldsense bench shadow-labels --cdnet DIR --against /tmp/main-labels.npz   # on the change

A change that claims to keep the labels must report 0 pixels differing.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from appliance.estimators.shadow.classify import ShadowSegmenter
from appliance.estimators.shadow.kernels import warm_up
from appliance.estimators.shadow.presets import preset
from appliance.harness.bench import dataset_folder
from appliance.harness.bench.shadow import CDNET, parse_size
from drivers.frames import list_images, read_image


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--cdnet", help="CDnet video folder (input/, groundtruth/, ...)")
    parser.add_argument("--preset", default="best")
    parser.add_argument("--size", default="320x240")
    parser.add_argument("--frames", type=int, default=600)
    parser.add_argument("--write", help="write the label images to this .npz")
    parser.add_argument("--against", help="compare the label images with this .npz")


def labels_of(folder: Path, preset_name: str, size: tuple[int, int], frames: int) -> np.ndarray:
    """frames x H x W uint8 label images of ``preset_name`` over the video's first frames."""
    cv2.setNumThreads(1)
    cv2.setRNGSeed(0)
    warm_up()
    segmenter = ShadowSegmenter(preset(preset_name))
    paths = list_images(folder / "input")[:frames]
    out = np.zeros((len(paths), size[1], size[0]), np.uint8)
    for index, path in enumerate(paths):
        frame = cv2.resize(read_image(path), size, interpolation=cv2.INTER_LINEAR)
        out[index] = segmenter.segment(frame)
        if sys.stderr.isatty():
            print(f"\rshadow-labels: frame {index + 1}/{len(paths)}", end="", file=sys.stderr)
    if sys.stderr.isatty():
        print(file=sys.stderr)
    return out


def compare(labels: np.ndarray, reference: np.ndarray) -> dict[str, Any]:
    """Pixels and frames that differ, and how the differing pixels moved between classes."""
    if labels.shape != reference.shape:
        return {"same_shape": False, "shape": list(labels.shape), "reference_shape": list(reference.shape)}
    differ = labels != reference
    moves: dict[str, int] = {}
    for was, now in zip(reference[differ].tolist(), labels[differ].tolist(), strict=True):
        moves[f"{was}->{now}"] = moves.get(f"{was}->{now}", 0) + 1
    return {"same_shape": True, "pixels": int(labels.size), "pixels_differ": int(differ.sum()),
            "frames_differ": int(differ.reshape(len(labels), -1).any(axis=1).sum()), "moves": moves}


def run(args: argparse.Namespace) -> dict[str, Any]:
    if not (args.write or args.against):
        return {"report": ["shadow-labels: nothing to do without --write or --against, skipped"]}
    folder, skipped = dataset_folder(args, "cdnet", CDNET, "input")
    if folder is None:
        return {"report": [skipped]}
    size = parse_size(args.size)
    labels = labels_of(folder, args.preset, size, args.frames)
    title = f"{args.preset} on {folder.name} {args.size}: {len(labels)} frames"
    figures: dict[str, Any] = {"report": [title]}
    if args.write:
        np.savez_compressed(args.write, labels=labels)
        figures["report"].append(f"label images written to {args.write}")
    if args.against:
        with np.load(args.against) as stored:
            result = compare(labels, stored["labels"])
        figures["compare"] = result
        if not result["same_shape"]:
            figures["report"].append(f"shapes differ: {result['shape']} vs {result['reference_shape']}")
        else:
            figures["report"].append(f"against {args.against}: {result['pixels_differ']} of "
                                     f"{result['pixels']} pixels differ, in {result['frames_differ']} "
                                     f"frames; moves {result['moves']}")
    return figures
