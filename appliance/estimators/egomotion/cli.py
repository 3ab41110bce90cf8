"""Stereo egomotion offline: poses of a rectified image sequence, and their evaluation.

    fieldsense egomotion --calib calib.txt --left image_l --right image_r --out poses.txt [--no-scaling]
                         [--calibrated-disparity]
    fieldsense egomotion evaluate --pred poses.txt --gt ground_truth.txt

CALIB is a KITTI calib.txt (``P0:``/``P1:`` lines, or two bare lines of 12 numbers); the pose
file has one line per input frame: the row-major 3x4 pose of the left camera in the first
frame's camera frame (KITTI convention).
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Generator, Iterator
from pathlib import Path

import cv2
import numpy as np

from appliance.batch import prefetched
from appliance.errors import ConfigError, OutputError
from appliance.estimators.egomotion import kitti
from appliance.estimators.egomotion.disparity import DisparityParams
from appliance.estimators.egomotion.odometry import OdometryParams, StereoOdometry
from appliance.estimators.egomotion.parallel import MAX_THREADS, offline_threads
from appliance.estimators.egomotion.rig import StereoRig
from appliance.progress import Progress
from drivers.frames import list_images, read_image

DESCRIPTION = """\
Stereo camera motion offline. `run` estimates the pose of every image pair of a rectified
stereo sequence and writes a KITTI pose file (one line a frame: the left camera's 3x4 pose in
the first frame's camera frame); `evaluate` compares a pose file with ground truth (KITTI
translation and rotation errors).

examples:
  fieldsense egomotion run --calib calib.txt --left image_l --right image_r --out poses.txt
  fieldsense egomotion evaluate --pred poses.txt --gt ground_truth.txt
"""
DEFAULT_ACTION = "run"  # `fieldsense egomotion --calib ...` (no action) still runs, with a warning


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", metavar="ACTION")
    sub.required = True
    run = sub.add_parser("run", help="estimate the poses of a stereo sequence, write a KITTI pose file")
    run.add_argument("--calib", type=Path, help="KITTI calib.txt with the P0 and P1 projection "
                     "matrices (or two lines of 12 numbers)")
    run.add_argument("--left", type=Path, help="folder of left images (sorted by name)")
    run.add_argument("--right", type=Path, help="folder of right images (same names or count)")
    run.add_argument("--out", type=Path, help="KITTI pose file to write")
    run.add_argument("--no-scaling", action="store_true",
                     help="switch off the scaling of each constraint by 1/distance (on by default)")
    run.add_argument("--learn-disparity-offset", action="store_true",
                     help="estimate the disparity offset online (the default; for older command lines)")
    run.add_argument("--calibrated-disparity", action="store_true",
                     help="trust the calibration's disparities: do not learn an offset online")
    run.add_argument("--seed", type=int, default=0, help="RANSAC seed")
    run.add_argument("--threads", type=int, default=0,
                     help="threads for feature work and image reading (0: the cores, at most "
                          f"{MAX_THREADS}; the poses do not depend on it)")
    run.add_argument("--plot", type=Path, metavar="PNG",
                     help="draw the trajectory seen from above (against --gt when given) into this PNG")
    run.add_argument("--gt", type=Path, help="ground-truth KITTI pose file: evaluated and plotted against")
    evaluate = sub.add_parser("evaluate", help="compare a KITTI pose file with ground truth")
    evaluate.add_argument("--pred", type=Path, help="predicted KITTI pose file")
    evaluate.add_argument("--gt", type=Path, help="ground-truth KITTI pose file")


def image_pairs(left: Path, right: Path) -> list[tuple[Path, Path]]:
    """Image pairs of two folders in name order; the folders must hold the same number of images."""
    lists = [list_images(left, "--left"), list_images(right, "--right")]
    if len(lists[0]) != len(lists[1]):
        raise ConfigError(f"image folders {left} and {right}: {len(lists[0])} left but "
                          f"{len(lists[1])} right images")
    return list(zip(*lists, strict=True))


def read_pairs(pairs: list[tuple[Path, Path]], prefetch: bool = True
               ) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """The grey images of each pair, all of the first pair's size; with ``prefetch`` the next
    pair is read and decoded on a thread of its own while the caller works on this one."""
    images: Generator[tuple[np.ndarray, np.ndarray]] = (
        (read_image(left, "grey"), read_image(right, "grey")) for left, right in pairs)
    if prefetch:
        images = prefetched(images, depth=1)
    shape = None
    try:
        for (left_path, right_path), (left, right) in zip(pairs, images, strict=True):
            if shape is None:
                shape = left.shape
            if left.shape != shape or right.shape != shape:
                raise ConfigError(f"image {left_path} / {right_path}: size {left.shape} / "
                                  f"{right.shape} differs from the first pair's {shape}")
            yield left, right
    finally:
        images.close()  # a prefetching reader's thread ends here


def run_sequence(rig: StereoRig, pairs: list[tuple[Path, Path]], params: OdometryParams,
                 call_seconds: list[float] | None = None) -> Iterator:
    """The odometry steps of an image sequence, one per pair; the wall time of each pair's
    call (s) is appended to ``call_seconds``."""
    with StereoOdometry(rig, params) as odometry:
        # with one helper its key frame overlaps the reading already; a reader beside them only
        # competes for the cores (same loop time, the estimator's calls slower)
        for left, right in read_pairs(pairs, prefetch=params.threads > 2):
            start = time.perf_counter()
            step = odometry.process(left, right)
            if call_seconds is not None:
                call_seconds.append(time.perf_counter() - start)
            yield step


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
    params = OdometryParams(scaling=not args.no_scaling, seed=args.seed,
                            disparity=DisparityParams(estimate=not args.calibrated_disparity),
                            threads=args.threads or offline_threads())
    calls: list[float] = []
    start, start_cpu = time.perf_counter(), time.process_time()
    poses, lost = write_streaming(args.out, run_sequence(rig, pairs, params, calls), len(pairs))
    wall, cpu, count = time.perf_counter() - start, time.process_time() - start_cpu, max(len(poses), 1)
    print(f"{len(poses)} poses written to {args.out} ({lost} frames lost)", file=sys.stderr)
    print(f"a pair: {1000 * float(np.mean(calls[1:] or calls or [0.0])):.1f} ms wall in the estimator "
          f"(the first pair, which only detects, left out), {1000 * wall / count:.1f} ms wall and "
          f"{1000 * cpu / count:.1f} ms CPU with the images read, {params.threads} thread(s)",
          file=sys.stderr)
    truth = kitti.read_poses(args.gt) if args.gt is not None else None
    if truth is not None:
        count = min(len(truth), len(poses))
        print("\n".join(kitti.evaluate(np.array(poses[:count]), truth[:count]).report()))
    if args.plot is not None:
        plot_trajectory(args.plot, np.array(poses), truth)
        print(f"trajectory drawn to {args.plot}", file=sys.stderr)
    return 0


def write_streaming(path: Path, steps: Iterator, total: int) -> tuple[list[np.ndarray], int]:
    """Write each pose to ``path`` as it is computed (flushed: a crash keeps what was done), with a
    progress line on a terminal; the poses and the count of frames lost."""
    progress = Progress(total, "egomotion")
    poses, lost = [], 0
    try:
        with open(path, "w", encoding="utf-8") as handle:
            for step in steps:
                handle.write(kitti.format_pose(step.pose) + "\n")
                handle.flush()
                poses.append(step.pose)
                lost += step.motion == "lost"
                progress.update(len(poses), f"{lost} lost")
    except OSError as exc:
        raise OutputError(f"pose file {path}: {exc.strerror}") from exc
    finally:
        progress.close()
    return poses, lost


def plot_trajectory(path: Path, poses: np.ndarray, truth: np.ndarray | None, size: int = 800) -> None:
    """A PNG of the camera path from above (x right, z forward: KITTI's ground plane), ours in red
    and the ground truth in green, with a 10 m scale bar."""
    paths = [("estimate", poses[:, :3, 3][:, [0, 2]], (40, 40, 220))]
    if truth is not None:
        paths.insert(0, ("ground truth", truth[:, :3, 3][:, [0, 2]], (60, 170, 60)))
    every = np.vstack([p for _, p, _ in paths])
    low, high = every.min(axis=0), every.max(axis=0)
    span = max(float(np.max(high - low)), 1.0)
    margin = 60
    scale = (size - 2 * margin) / span
    canvas = np.full((size, size, 3), 255, np.uint8)

    def to_pixels(xz: np.ndarray) -> np.ndarray:
        u = margin + (xz[:, 0] - low[0]) * scale
        v = size - margin - (xz[:, 1] - low[1]) * scale
        return np.stack([u, v], axis=1).round().astype(np.int32)

    for row, (name, xz, colour) in enumerate(paths):
        cv2.polylines(canvas, [to_pixels(xz).reshape(-1, 1, 2)], False, colour, 2, cv2.LINE_AA)
        cv2.putText(canvas, name, (margin, 25 + 22 * row), cv2.FONT_HERSHEY_SIMPLEX, 0.6, colour, 2)
    bar = round(10.0 * scale)
    cv2.line(canvas, (size - margin - bar, size - 25), (size - margin, size - 25), (0, 0, 0), 2)
    cv2.putText(canvas, "10 m", (size - margin - bar, size - 32), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1)
    if not cv2.imwrite(str(path), canvas):
        raise OutputError(f"plot {path}: cannot be written")
