"""Stereo egomotion offline: poses of a rectified image sequence, and their evaluation.

    fieldsense egomotion --calib calib.txt --left image_l --right image_r --out poses.txt [--no-scaling]
    fieldsense egomotion evaluate --pred poses.txt --gt ground_truth.txt

CALIB is a KITTI calib.txt (``P0:``/``P1:`` lines, or two bare lines of 12 numbers); the pose
file has one line per input frame: the row-major 3x4 pose of the left camera in the first
frame's camera frame (KITTI convention).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from appliance.errors import ConfigError, OutputError
from appliance.estimators.egomotion import kitti
from appliance.estimators.egomotion.odometry import OdometryParams, StereoOdometry
from appliance.estimators.egomotion.rig import StereoRig
from drivers.frames import list_images, read_image


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("action", nargs="?", choices=("run", "evaluate"), default="run",
                        help="run (default): estimate poses; evaluate: compare a pose file to ground truth")
    run = parser.add_argument_group("run")
    run.add_argument("--calib", type=Path, help="KITTI calib.txt with P0 and P1")
    run.add_argument("--left", type=Path, help="folder of left images (sorted by name)")
    run.add_argument("--right", type=Path, help="folder of right images (same names or count)")
    run.add_argument("--out", type=Path, help="KITTI pose file to write")
    run.add_argument("--no-scaling", action="store_true",
                     help="switch off the 1/distance constraint scaling (paper 10 eq. 7-8)")
    run.add_argument("--seed", type=int, default=0, help="RANSAC seed")
    evaluate = parser.add_argument_group("evaluate")
    evaluate.add_argument("--pred", type=Path, help="predicted KITTI pose file")
    evaluate.add_argument("--gt", type=Path, help="ground-truth KITTI pose file")


def image_pairs(left: Path, right: Path) -> list[tuple[Path, Path]]:
    """Image pairs of two folders in name order; the folders must hold the same number of images."""
    lists = [list_images(left, "--left"), list_images(right, "--right")]
    if len(lists[0]) != len(lists[1]):
        raise ConfigError(f"image folders {left} and {right}: {len(lists[0])} left but "
                          f"{len(lists[1])} right images")
    return list(zip(*lists, strict=True))


def run_sequence(rig: StereoRig, pairs: list[tuple[Path, Path]], params: OdometryParams) -> Iterator:
    """The odometry steps of an image sequence, one per pair."""
    odometry = StereoOdometry(rig, params)
    shape = None
    for left_path, right_path in pairs:
        left, right = read_image(left_path, "grey"), read_image(right_path, "grey")
        if shape is None:
            shape = left.shape
        if left.shape != shape or right.shape != shape:
            raise ConfigError(f"image {left_path} / {right_path}: size {left.shape} / {right.shape} "
                              f"differs from the first pair's {shape}")
        yield odometry.process(left, right)


def _require(args: argparse.Namespace, names: tuple[str, ...], action: str) -> None:
    missing = [f"--{n.replace('_', '-')}" for n in names if getattr(args, n) is None]
    if missing:
        raise ConfigError(f"missing {', '.join(missing)}")


def main(args: argparse.Namespace) -> int:
    try:
        return _main(args)
    except ConfigError as exc:
        if exc.source:
            raise
        raise ConfigError(exc.problems, source=f"egomotion {args.action}") from exc


def _main(args: argparse.Namespace) -> int:
    if args.action == "evaluate":
        _require(args, ("pred", "gt"), "evaluate")
        evaluation = kitti.evaluate(kitti.read_poses(args.pred), kitti.read_poses(args.gt))
        print("\n".join(evaluation.report()))
        return 0
    _require(args, ("calib", "left", "right", "out"), "run")
    rig = StereoRig(*kitti.read_calib(args.calib))
    pairs = image_pairs(args.left, args.right)
    params = OdometryParams(scaling=not args.no_scaling, seed=args.seed)
    steps = list(run_sequence(rig, pairs, params))
    try:
        kitti.write_poses(args.out, np.array([s.pose for s in steps]))
    except OSError as exc:
        raise OutputError(f"pose file {args.out}: {exc.strerror}") from exc
    lost = sum(s.motion == "lost" for s in steps)
    print(f"{len(steps)} poses written to {args.out} ({lost} frames lost)", file=sys.stderr)
    return 0
