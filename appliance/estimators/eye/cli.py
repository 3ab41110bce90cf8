"""Eye tracking offline: ``fieldsense eye track`` (pupil per frame to CSV), ``eye learn-prior``
(shape prior from a training sequence), ``eye calibrate-gaze`` (pupil -> screen polynomial).

    fieldsense eye track --frames DIR_OR_GLOB_OR_VIDEO [--method dt|ac|ac-em|ac-dt]
                         [--roi x,y,w,h] [--sequence] [--prior PRIOR.json] [--overlay DIR]
                         --out OUT.csv
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import time
from pathlib import Path
from typing import TextIO

import cv2
import numpy as np

from appliance.batch import BadInputs, open_output, positive_int
from appliance.errors import ConfigError, FieldsenseError, OutputError
from appliance.estimators.eye import overlay
from appliance.estimators.eye.detect import Detection
from appliance.estimators.eye.region import crop, parse_roi
from appliance.estimators.eye.template import ShapePrior
from appliance.estimators.eye.tracker import METHODS, make_tracker, warm_up
from appliance.progress import Progress
from drivers.frames import is_video, list_images, read_frames

COLUMNS = ("file", "found", "cx", "cy", "axis1", "axis2", "angle_deg", "confidence")


DESCRIPTION = """\
The pupil offline. `track` finds the pupil ellipse in every frame (a folder, glob or video)
and writes a CSV (centre, axes, angle, confidence); `learn-prior` learns the pupil-shape
prior from a training sequence; `calibrate-gaze` fits pupil position to screen position.

examples:
  fieldsense eye track --frames eye.mp4 --sequence --out pupils.csv
  fieldsense eye track --frames 'frames/*.png' --roi 100,80,320,240 --overlay check --out pupils.csv
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="eye_command", metavar="ACTION")
    sub.required = True
    track = sub.add_parser("track", help="find the pupil in every frame, write a CSV")
    track.add_argument("--frames", required=True, help="folder of images, glob pattern, or video file")
    track.add_argument("--method", choices=METHODS, default="dt")
    track.add_argument("--roi", help="eye region x,y,w,h in input pixels (default: whole frame)")
    track.add_argument("--sequence", action="store_true",
                       help="frames are a video sequence: carry the state from frame to frame")
    track.add_argument("--prior", type=Path, help="shape prior JSON from 'eye learn-prior'")
    track.add_argument("--particles", type=positive_int, default=100,
                       help="particles for the ac methods")
    track.add_argument("--out", required=True, type=Path, help="CSV to write")
    track.add_argument("--overlay", type=Path,
                       help="folder to write each frame into with the fitted ellipse, confidence and glints")
    track.set_defaults(eye_main=track_main)
    learn = sub.add_parser("learn-prior", help="learn the Gaussian shape prior from a training sequence")
    learn.add_argument("--frames", required=True, help="training frames (folder, glob or video)")
    learn.add_argument("--roi")
    learn.add_argument("--gain", type=float, default=0.5, help="K relative to the template contrast")
    learn.add_argument("--out", required=True, type=Path, help="prior JSON to write")
    learn.set_defaults(eye_main=learn_main)
    from appliance.estimators.eye import gaze

    gaze.add_arguments(sub)


def main(args: argparse.Namespace) -> int:
    return int(args.eye_main(args) or 0)


def load_prior(path: Path | None) -> ShapePrior | None:
    if path is None:
        return None
    try:
        return ShapePrior.from_dict(json.loads(path.read_text("utf-8")))
    except OSError as exc:
        raise ConfigError(f"--prior {path}: {exc.strerror}") from exc
    except (ValueError, KeyError, TypeError) as exc:
        raise ConfigError(f"--prior {path}: not a shape prior file ({exc})") from exc


def row(name: str, detection: Detection, offset: tuple[int, int]) -> dict[str, str]:
    e = detection.ellipse
    if e is None or not detection.found:
        return {"file": name, "found": "0", "cx": "", "cy": "", "axis1": "", "axis2": "",
                "angle_deg": "", "confidence": f"{detection.confidence:.3f}"}
    axis1, axis2 = e.axes_full
    return {"file": name, "found": "1", "cx": f"{e.cx + offset[0]:.3f}", "cy": f"{e.cy + offset[1]:.3f}",
            "axis1": f"{axis1:.3f}", "axis2": f"{axis2:.3f}", "angle_deg": f"{e.angle_deg:.2f}",
            "confidence": f"{detection.confidence:.3f}"}


def track_main(args: argparse.Namespace) -> int:
    roi = parse_roi(args.roi)
    offset = (roi[0], roi[1]) if roi else (0, 0)
    tracker = make_tracker(args.method, load_prior(args.prior), args.sequence, args.particles)
    warm_up(tracker)  # numba's compiled kernels loaded before the first frame
    # eye crops are small: OpenCV's worker threads would cost more CPU than they save
    cv2.setNumThreads(1)
    # a missing input is an error before any output is made
    total = None if is_video(args.frames) else len(list_images(args.frames, "--frames"))
    bad = BadInputs("frames")
    overlay_dir = _overlay_folder(args.overlay)
    progress = TrackRun(total, sys.stderr)
    with open_output(args.out) as handle:
        writer = csv.DictWriter(handle, COLUMNS)
        writer.writeheader()
        for name, image in read_frames(args.frames, "grey", "--frames", bad=bad.skip):
            try:
                detection = tracker.track(crop(image, roi, name))
            except (FieldsenseError, ValueError, cv2.error) as exc:
                bad.skip(name, exc)
                continue
            writer.writerow(row(name, detection, offset))
            if overlay_dir is not None:
                overlay.write(overlay_dir, name, overlay.draw(image, detection, offset))
            progress.frame(detection.found, handle)
    progress.close()
    print(f"{progress.count} frames, pupil found in {progress.found}; {progress.summary()}; wrote {args.out}",
          file=sys.stderr)
    bad.check(progress.count + len(bad.skipped))
    return 0


def _overlay_folder(folder: Path | None) -> Path | None:
    if folder is None:
        return None
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"--overlay {folder}: {exc.strerror}") from exc
    return folder


class TrackRun:
    """Frame count and share found, the progress line on a terminal, the CSV flushed as it goes,
    and a summary timed from the first frame on (start-up excluded)."""

    FLUSH_S = 0.5

    def __init__(self, total: int | None, stream: TextIO) -> None:
        self.progress = Progress(total, "eye track", stream)
        self.count = self.found = 0
        self.start_wall = self.start_cpu = self.flushed = 0.0

    def frame(self, found: bool, handle: TextIO) -> None:
        now = time.perf_counter()
        if self.count == 0:
            self.start_wall, self.start_cpu, self.flushed = now, time.process_time(), now
        self.count += 1
        self.found += int(found)
        if now - self.flushed >= self.FLUSH_S:
            self.flushed = now
            handle.flush()
        self.progress.update(self.count, f"pupil found in {self.found}")

    def summary(self) -> str:
        """Wall and CPU ms a frame from the first frame to the last (start-up excluded)."""
        if self.count < 2:
            return "too few frames to time"
        wall = (time.perf_counter() - self.start_wall) / self.count * 1e3
        cpu = (time.process_time() - self.start_cpu) / self.count * 1e3
        return f"{wall:.2f} ms a frame ({cpu:.2f} ms CPU) after start-up"

    def close(self) -> None:
        self.progress.close()


def learn_main(args: argparse.Namespace) -> int:
    """Fit the template without a learned prior on each training frame; the confident fits give
    the mean and covariance of the semi-axes."""
    roi = parse_roi(args.roi)
    tracker = make_tracker("dt")
    axes = []
    for name, image in read_frames(args.frames, "grey", "--frames"):
        detection = tracker.track(crop(image, roi, name))
        if detection.found and detection.ellipse is not None:
            axes.append((detection.ellipse.a, detection.ellipse.b))
    if len(axes) < 3:
        raise ConfigError(f"--frames {args.frames}: only {len(axes)} frames with a pupil; need 3")
    prior = ShapePrior.learn(np.array(axes), gain=args.gain)
    args.out.write_text(json.dumps({**prior.to_dict(), "frames": len(axes)}, indent=1) + "\n", "utf-8")
    print(f"prior from {len(axes)} frames: mean semi-axes {prior.mean.round(2).tolist()} px; "
          f"wrote {args.out}", file=sys.stderr)
    return 0
