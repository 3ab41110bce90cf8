"""Cast shadows vs moving objects offline: segment frames, score labels, calibrate the camera.

    fieldsense shadow segment --frames DIR_OR_GLOB [--roi MASK.png] --out DIR [--preset best]
        [--overlay DIR] [--light CSV | --sun AZ,EL --ratio R,G,B] [--heading DEG]
    fieldsense shadow evaluate --pred DIR --gt DIR [--roi ROI] [--range FIRST LAST]
    fieldsense shadow calibrate --frames DIR_OR_GLOB [--every N] [--method spread|entropy] [--out angle.json]

Labels are CDnet codes: 0 background, 50 cast shadow, 255 moving object.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from appliance.batch import BadInputs, prefetched, same_size_frames
from appliance.commands.dialect import add_format, output_format, print_json
from appliance.errors import ConfigError, FieldsenseError
from appliance.estimators.shadow import OBJECT, SHADOW
from appliance.estimators.shadow.classify import Ahead, ShadowSegmenter
from appliance.estimators.shadow.evaluate import Counts, format_scores
from appliance.estimators.shadow.invariant import calibrate_angle, calibrate_angle_spread
from appliance.estimators.shadow.labels import frame_number, read_roi, write_png
from appliance.estimators.shadow.light import Light, image_direction, parse_numbers, read_light_csv
from appliance.estimators.shadow.overlay import draw_overlay
from appliance.estimators.shadow.presets import PRESETS, parse_overrides, preset
from appliance.progress import Progress
from drivers.frames import list_images, read_image

DESCRIPTION = """\
Cast shadows against moving objects, offline. `segment` labels every frame (0 background,
50 cast shadow, 255 moving object, CDnet's codes) into one PNG a frame; `evaluate` scores
such labels against CDnet ground truth; `calibrate` finds the camera's invariant-image angle
from frames of one scene under changing daylight.

examples:
  fieldsense shadow segment --frames 'input/*.jpg' --roi ROI.bmp --out labels
  fieldsense shadow evaluate --pred labels --gt groundtruth --range 300 1250 --json
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="shadow_command", metavar="STEP")
    sub.required = True
    seg = sub.add_parser("segment", help="label frames (0 background, 50 shadow, 255 object)")
    seg.add_argument("--frames", required=True, help="folder or glob of frames, taken in name order")
    seg.add_argument("--roi", type=Path, help="mask image: pixels outside (0) are labelled background")
    seg.add_argument("--out", required=True, type=Path, help="folder for one PNG per frame")
    seg.add_argument("--preset", default="best", choices=list(PRESETS), help="configuration")
    seg.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                     help="override a setting, e.g. javed.sigma=10 or post.fill_holes=true")
    seg.add_argument("--overlay", type=Path, metavar="DIR",
                     help="also write each frame with objects (red) and shadows (blue) tinted, boxes drawn")
    _light_arguments(seg)
    seg.set_defaults(step=segment_main)
    ev = sub.add_parser("evaluate", help="score predicted labels against CDnet ground truth")
    ev.add_argument("--pred", required=True, type=Path)
    ev.add_argument("--gt", required=True, type=Path)
    ev.add_argument("--roi", type=Path)
    ev.add_argument("--range", nargs=2, type=int, metavar=("FIRST", "LAST"),
                    help="frame numbers scored (inclusive), e.g. CDnet's temporalROI.txt")
    add_format(ev, ("text", "json"), help_text="text: a table of scores (default); json: the scores, "
               "missing values as null")
    ev.set_defaults(step=evaluate_main)
    cal = sub.add_parser("calibrate", help="projection angle of the invariant image from daylight frames")
    cal.add_argument("--frames", required=True, help="frames of one scene under changing daylight")
    cal.add_argument("--every", type=int, default=1, help="use every N-th frame")
    cal.add_argument("--method", choices=("spread", "entropy"), default="spread",
                     help="spread: orthogonal to the pooled temporal spread of block chromaticities; "
                          "entropy: least entropy of the projected pixels (Finlayson et al.)")
    cal.add_argument("--out", type=Path, help="write {angle_deg, entropy_bits} JSON here")
    cal.set_defaults(step=calibrate_main)


def _light_arguments(seg: argparse.ArgumentParser) -> None:
    seg.add_argument("--light", type=Path, metavar="CSV",
                     help="the `illumination estimate` CSV of these frames (rows matched by file name)")
    seg.add_argument("--sun", metavar="AZ,EL", help="sun azimuth and elevation, deg (with --ratio or alone)")
    seg.add_argument("--ratio", metavar="R,G,B", help="shadow / lit pixel-value ratio per channel")
    seg.add_argument("--heading", type=float, metavar="DEG",
                     help="compass heading the camera looks along (gives the shadow's side from the sun)")


def light_source(args: argparse.Namespace) -> Callable[[Path], Light | None]:
    """Frame path -> what the light says about its shadows, from --light or --sun/--ratio."""
    if args.light is not None:
        if args.sun or args.ratio:
            raise ConfigError("--light: give either --light or --sun/--ratio, not both")
        table = read_light_csv(args.light, args.heading)
        return lambda path: table.get(path.stem)
    ratio = direction = None
    if args.ratio:
        r, g, b = parse_numbers(args.ratio, 3, "--ratio")
        ratio = (b, g, r)
    if args.sun:
        azimuth, _elevation = parse_numbers(args.sun, 2, "--sun")
        if args.heading is not None:
            direction = image_direction(azimuth, args.heading)
    fixed = Light(ratio, direction) if ratio or direction is not None else None
    return lambda path: fixed


def main(args: argparse.Namespace) -> int:
    return int(args.step(args) or 0)


def segment_main(args: argparse.Namespace) -> int:
    import cv2

    # one OpenCV thread: a 320x240 frame's operations are too small to gain from a pool, and
    # its workers' hand-offs cost CPU (and wall time on a busy machine)
    cv2.setNumThreads(1)
    files = list_images(args.frames, "--frames")
    segmenter = ShadowSegmenter(preset(args.preset, parse_overrides(args.set)))
    light_of = light_source(args)
    args.out.mkdir(parents=True, exist_ok=True)
    if args.overlay is not None:
        args.overlay.mkdir(parents=True, exist_ok=True)
    roi, summary, bad = None, SegmentSummary(), BadInputs("frames")
    progress = Progress(len(files), "shadow segment")
    start = time.process_time()  # once: a clock read a frame costs ~0.5 ms with many threads
    # worker threads read the next frames and run their stages that need no labels (OpenCV,
    # numpy and compiled kernels, mostly outside the GIL) while this one classifies the current
    for done, path, frame, light, ahead in prefetched(_ahead(files, bad, segmenter, light_of)):
        if roi is None and args.roi is not None:
            roi = read_roi(args.roi, frame.shape[:2])
        labels = segmenter.classify(frame, ahead.fg, ahead.background, light, ahead).labels
        if roi is not None:
            labels[~roi] = 0
        write_png(args.out / f"{path.stem}.png", labels)
        if args.overlay is not None:
            write_png(args.overlay / f"{path.stem}.png", draw_overlay(frame, labels))
        summary.add(labels)
        progress.update(done, path.name)
    progress.close()
    summary.cpu_s = time.process_time() - start
    print(summary.text(args.out), file=sys.stderr)
    bad.check(len(files))
    return 0


Staged = tuple[int, Path, np.ndarray, Light | None, Ahead]


def _ahead(files: list[Path], bad: BadInputs, segmenter: ShadowSegmenter,
           light_of: Callable[[Path], Light | None]) -> Iterator[Staged]:
    """(number, path, frame, its light, its stages found ahead) of each good frame, in order,
    from two threads: one reads the frames and finds their foreground, the other the regions
    and the ratio model's evidence (the operating system spreads the three threads' work over
    the cores)."""
    read = prefetched(_foregrounds(files, bad, segmenter, light_of))
    for done, path, frame, light, fg, background in read:
        yield done, path, frame, light, segmenter.ahead(frame, light, (fg, background))


def _foregrounds(files: list[Path], bad: BadInputs, segmenter: ShadowSegmenter,
                 light_of: Callable[[Path], Light | None]
                 ) -> Iterator[tuple[int, Path, np.ndarray, Light | None, np.ndarray, np.ndarray]]:
    import cv2

    cv2.setRNGSeed(0)  # KNN draws from OpenCV's RNG of the calling thread: the same start every run
    for done, path, frame in same_size_frames(files, bad):
        yield done, path, frame, light_of(path), *segmenter.foreground_of(frame)


@dataclass(slots=True)
class SegmentSummary:
    """What ``segment`` tells at the end: frames, label shares, CPU time per frame."""

    frames: int = 0
    object_px: int = 0
    shadow_px: int = 0
    total_px: int = 0
    cpu_s: float = 0.0

    def add(self, labels: np.ndarray) -> None:
        self.frames += 1
        self.object_px += int(np.count_nonzero(labels == OBJECT))
        self.shadow_px += int(np.count_nonzero(labels == SHADOW))
        self.total_px += labels.size

    def text(self, out: Path) -> str:
        total = max(self.total_px, 1)
        return (f"wrote {self.frames} label images to {out}: object {100.0 * self.object_px / total:.2f} %, "
                f"shadow {100.0 * self.shadow_px / total:.2f} % of pixels; "
                f"{1000.0 * self.cpu_s / max(self.frames, 1):.1f} ms CPU per frame "
                "(reading and writing included)")


def evaluate_main(args: argparse.Namespace) -> int:
    preds = {frame_number(p): p for p in list_images(args.pred, "--pred")}
    gts = {frame_number(p): p for p in list_images(args.gt, "--gt")}
    numbers = sorted(n for n in gts if n is not None and n in preds)
    if args.range:
        first, last = args.range
        numbers = [n for n in numbers if first <= n <= last]
    if not numbers:
        raise FieldsenseError(f"no frame numbers common to {args.pred} and {args.gt} in range")
    counts, roi = Counts(), None
    for n in numbers:
        gt = read_image(gts[n], "grey")
        if roi is None and args.roi is not None:
            roi = read_roi(args.roi, gt.shape)
        pred = read_image(preds[n], "grey")
        if pred.shape != gt.shape:
            raise FieldsenseError(f"{preds[n]}: {pred.shape[1]}x{pred.shape[0]} but {gts[n]} is "
                                  f"{gt.shape[1]}x{gt.shape[0]}")
        counts.add(pred, gt, roi)
    scores = counts.scores()
    if output_format(args) == "json":
        print_json(scores)
    else:
        print(format_scores(scores))
    return 0


def calibrate_main(args: argparse.Namespace) -> int:
    files = list_images(args.frames, "--frames")[:: max(1, args.every)]
    frames = [read_image(p) for p in files]
    if len(frames) < 2:
        raise FieldsenseError(f"--frames {args.frames}: calibration needs at least two frames")
    if args.method == "spread":
        angle, _ = calibrate_angle_spread(frames)
        detail: dict[str, float] = {}
    else:
        angle, curve = calibrate_angle(frames)
        detail = {"entropy_bits": float(curve[curve[:, 0] == angle, 1][0])}
    print(f"projection angle {angle:.1f} deg ({args.method}) from {len(files)} frames")
    if args.out is not None:
        args.out.write_text(json.dumps({"angle_deg": angle, "method": args.method, **detail}) + "\n")
    return 0
