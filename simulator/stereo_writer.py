"""Write a simulated stereo route in KITTI odometry layout: ``calib.txt`` (P0/P1), ``poses.txt``
(ground truth, left camera in the first frame's camera frame), ``image_l/`` and ``image_r/``.

    fieldsense simulate stereo --route motorway|lab|pole --out DIR [--frames N] [--seed 0]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2
import numpy as np

from appliance.errors import SimulatorError
from drivers import kitti_files as kitti
from simulator.stereo_world import ROUTES, StereoWorld


def add_simulate_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--route", required=True, choices=sorted(ROUTES), help="which route")
    parser.add_argument("--out", required=True, type=Path, help="folder to write")
    parser.add_argument("--frames", type=int, default=0, help="frames to write (0: the route's length)")
    parser.add_argument("--seed", type=int, default=0, help="world seed")


def write_route(route: str, out: Path, frames: int = 0, seed: int = 0) -> int:
    """Render and write ``frames`` frames of ``route`` into ``out``; returns the frame count."""
    world = StereoWorld(route, seed, **({"frames": frames} if frames > 0 else {}))
    try:
        for side in ("image_l", "image_r"):
            (out / side).mkdir(parents=True, exist_ok=True)
        p0, p1 = world.calibration.projection_matrices()
        kitti.write_calib(out / "calib.txt", p0, p1)
        poses = []
        for index in range(world.frames):
            left, right = world.render_index(index)
            for side, image in (("image_l", left), ("image_r", right)):
                path = out / side / f"{index:06d}.png"
                if not cv2.imwrite(str(path), image):
                    raise SimulatorError(f"cannot write {path}")
            poses.append(world.camera_pose(index))
        kitti.write_poses(out / "poses.txt", np.array(poses))
    except OSError as exc:
        raise SimulatorError(f"cannot write the route into {out}: {exc.strerror}") from exc
    return world.frames


def simulate_main(args: argparse.Namespace) -> int:
    count = write_route(args.route, args.out, args.frames, args.seed)
    print(f"{count} stereo frames of route {args.route} written to {args.out}", file=sys.stderr)
    return 0
