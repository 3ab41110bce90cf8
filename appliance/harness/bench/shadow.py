"""Shadow figures: CDnet F, precision, recall, Prati's eta and xi, the paper's AC, and CPU ms per
frame for OpenCV's MOG2 shadow detection (the peer), paper-faithful Javed, the enhanced method
and the `best` configuration, on a CDnet video at its own size (what `shadow segment` gives a
user) and at 320x240 (and any other ``--sizes``), on one simulated clip per
way eta and xi are lost (``CASES``: without and with the true light the illumination estimator
would report), the live estimator at 640x480, and (``--cv``) settings chosen by cross-validation
across the two sources (``shadow_cv.py``).

    fieldsense bench shadow --cdnet ../shared/datasets/cdnet-busStation [--sizes native,320x240] [--cv]

CDnet scoring: frames of temporalROI.txt only, pixels inside ROI.bmp, 85/170 skipped. Every
method sees every frame from the first (background learning) and is timed on all of them.
ms/frame is the CPU time (user + sys of the process) per frame with one OpenCV thread.
"""

from __future__ import annotations

import argparse
import multiprocessing
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from appliance.estimators.shadow.classify import ShadowSegmenter
from appliance.estimators.shadow.evaluate import Counts
from appliance.estimators.shadow.foreground import ForegroundConfig, OpenCVShadowPeer
from appliance.estimators.shadow.kernels import warm_up
from appliance.estimators.shadow.light import read_light_csv
from appliance.estimators.shadow.presets import preset
from appliance.harness.bench import dataset_folder, shadow_cv
from drivers.frames import list_images, read_image

CDNET = "cdnet-busStation"  # the dataset's folder name under --datasets
METHODS = ("mog2-peer", "knn-peer", "javed", "enhanced", "best")
DEFAULT_METHODS = ("mog2-peer", "knn-peer", "javed", "best")
SIM_METHODS = ("mog2-peer", "best", "best+light")
SIM_SIZE = (320, 240)
# simulated case -> what it tests (simulator/scenarios/<case>.toml)
CASES = {
    "surveillance": "people and a car on pavement, sun at 48 deg",
    "surveillance-penumbra": "soft shadow edges",
    "surveillance-dark": "dark objects on dark ground",
    "surveillance-road": "cars on strongly textured road",
    "surveillance-stopping": "people who stop for 5 s",
    "surveillance-lowsun": "low sun (18 deg): long shadows",
    "surveillance-overcast": "overcast: faint, soft shadows",
    "surveillance-walkway": "a walkway: many people",
    "surveillance-busstop": "a bus stop: people wait 12-20 s, shifting; a parked car leaves",
    "surveillance-shade": "people walking into a building's shade (faint or no cast shadow there)",
    "surveillance-indoor": "indoor: neutral ambient, soft shadows on a smooth floor",
    "surveillance-lawn": "strong shadows on grass",
}
NATIVE = "native"  # --sizes entry: the video's own frame size


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--cdnet", type=Path, default=None,
                        help=f"a CDnet video folder (input/, groundtruth/); default <--datasets>/{CDNET}")
    parser.add_argument("--sizes", default=f"{NATIVE},320x240",
                        help=f"CDnet frame sizes WxH or '{NATIVE}' (the video's own), comma-separated")
    parser.add_argument("--methods", default=",".join(DEFAULT_METHODS), help=f"subset of {','.join(METHODS)}")
    parser.add_argument("--cases", default=",".join(CASES), help="simulated cases (empty = none)")
    parser.add_argument("--sim-frames", type=int, default=250, help="simulated clip length")
    parser.add_argument("--sim-seed", type=int, default=11)
    parser.add_argument("--max-frames", type=int, default=0, help="stop after N frames (quick runs)")
    parser.add_argument("--cv", action="store_true", help="cross-validate settings across the sources")
    parser.add_argument("--cv-candidates", default=",".join(shadow_cv.DEFAULT_CANDIDATES),
                        help=f"candidates of --cv, from: {', '.join(shadow_cv.GRID)}")
    parser.add_argument("--jobs", type=int, default=2, help="clips run in parallel processes")


def make_method(name: str, overrides: dict[str, Any] | None = None) -> Any:
    if name == "mog2-peer":
        return OpenCVShadowPeer(ForegroundConfig(subtractor="mog2"))
    if name == "knn-peer":
        return OpenCVShadowPeer(ForegroundConfig(subtractor="knn"))
    return ShadowSegmenter(preset(name.removesuffix("+light"), overrides))


def parse_size(text: str) -> tuple[int, int] | None:
    """``"320x240"`` -> (320, 240); ``"native"`` -> None (the video's own size)."""
    if text.strip().lower() == NATIVE:
        return None
    w, _, h = text.lower().partition("x")
    try:
        return int(w), int(h)
    except ValueError:
        raise SystemExit(f"bench shadow: --sizes {text!r} is not WxH or {NATIVE!r}") from None


class Clip:
    """A CDnet-layout folder: frames, ground truth by number, ROI, scored range, and the light
    of each frame when the folder has a ``light.csv`` (the simulator writes the true one)."""

    def __init__(self, folder: Path, max_frames: int = 0, heading_deg: float | None = None) -> None:
        self.name = folder.name
        self.frames = list_images(folder / "input")[: max_frames or None]
        self.truth = {int(p.stem[2:]): p for p in list_images(folder / "groundtruth")}
        first, last = (int(v) for v in (folder / "temporalROI.txt").read_text().split()[:2])
        self.scored = range(first, last + 1)
        roi_path = folder / "ROI.bmp"
        self.roi = read_image(roi_path, "grey") > 0 if roi_path.exists() else None
        light_path = folder / "light.csv"
        self.lights = read_light_csv(light_path, heading_deg) if light_path.exists() else {}


def run_clip(clip: Clip, size: tuple[int, int] | None, methods: list[str],
             overrides: dict[str, Any] | None = None) -> dict[str, dict[str, float]]:
    """Run each method over the clip's frames (resized to ``size``), score the scored range.
    A ``+light`` method is told each frame's light. numba's clustering kernel is loaded before
    the timing starts (a one-time 0.3 s, as the live estimator does when it is built)."""
    warm_up()
    runners = {name: make_method(name, overrides) for name in methods}
    counts = {name: Counts() for name in methods}
    seconds = dict.fromkeys(methods, 0.0)
    roi = None
    for number, path in enumerate(clip.frames, start=1):
        frame = read_image(path)
        if size is not None and size != frame.shape[1::-1]:
            frame = cv2.resize(frame, size, interpolation=cv2.INTER_LINEAR)
        if roi is None and clip.roi is not None:
            roi = cv2.resize(clip.roi.astype(np.uint8), frame.shape[1::-1],
                             interpolation=cv2.INTER_NEAREST) > 0
        gt = None
        if number in clip.scored and number in clip.truth:
            gt = read_image(clip.truth[number], "grey")
            if gt.shape != frame.shape[:2]:
                gt = cv2.resize(gt, frame.shape[1::-1], interpolation=cv2.INTER_NEAREST)
        light = clip.lights.get(path.stem)
        for name, runner in runners.items():
            start = time.process_time()
            labels = runner.segment(frame, light) if name.endswith("+light") else runner.segment(frame)
            seconds[name] += time.process_time() - start
            if gt is not None:
                if roi is not None:
                    labels = np.where(roi, labels, 0).astype(np.uint8)
                counts[name].add(labels, gt, roi)
    out = {}
    for name in methods:
        scores = counts[name].scores()
        scores["ms_per_frame"] = 1000.0 * seconds[name] / max(1, len(clip.frames))
        scores["counts"] = counts[name]  # type: ignore[assignment]  # the counts beside the scores
        out[name] = scores
    return out


def lines(title: str, results: dict[str, dict[str, Any]]) -> list[str]:
    out = [title, f"  {'method':<11} {'F':>6} {'prec':>6} {'recall':>6} {'eta':>6} {'xi':>6} "
                  f"{'AC':>6} {'ms/frame':>9}"]
    for name, s in results.items():
        out.append(f"  {name:<11} {s['F']:6.3f} {s['precision']:6.3f} {s['recall']:6.3f} "
                   f"{s['eta']:6.3f} {s['xi']:6.3f} {s['AC']:6.3f} {s['ms_per_frame']:9.1f}")
    return out


def cdnet_job(folder: Path, size: tuple[int, int] | None, methods: list[str], max_frames: int,
              overrides: dict[str, Any] | None = None) -> tuple[str, list[str], Any]:
    """Every method on a CDnet video resized to ``size`` (None: at its own size)."""
    cv2.setNumThreads(1)
    clip = Clip(folder, max_frames)
    width, height = size or read_image(clip.frames[0]).shape[1::-1]
    key = f"cdnet {folder.name} {width}x{height}" + (f" ({NATIVE})" if size is None else "")
    results = run_clip(clip, size, methods, overrides)
    title = f"{key}: frames {clip.scored.start}-{clip.scored.stop - 1} in ROI ({len(clip.frames)} processed)"
    return key, lines(title, results), results


def write_cases(root: Path, cases: list[str], frames: int, seed: int) -> dict[str, tuple[Path, float]]:
    """Write each simulated case once at ``SIM_SIZE``: case -> (folder, camera heading deg)."""
    from simulator.surveillance import open_scene, write_clip

    out = {}
    for case in cases:
        scene = open_scene(case, seed)
        heading = float(scene.params.get("camera_heading_deg", 0.0))
        # a case whose story is longer than the clip (``clip_s``: people waiting) gets its length
        length = max(frames, round(float(scene.params.get("clip_s", 0.0)) * scene.fps))
        out[case] = (write_clip(root / case, length, seed, case, width=SIM_SIZE[0], height=SIM_SIZE[1]),
                     heading)
    return out


def sim_job(case: str, folder: Path, heading: float, methods: list[str],
            overrides: dict[str, Any] | None = None) -> tuple[str, list[str], Any]:
    cv2.setNumThreads(1)
    clip = Clip(folder, 0, heading)
    results = run_clip(clip, None, methods, overrides)
    key = f"sim {case} {SIM_SIZE[0]}x{SIM_SIZE[1]}"
    return key, lines(f"{key} ({CASES.get(case, '')}): frames {clip.scored.start}-{clip.scored.stop - 1}",
                      results), results


def live_job(frames: int = 120) -> tuple[str, list[str], Any]:
    """CPU ms per step of the live estimator (default parameters) at 640x480 beside MOG2's."""
    from appliance.clock import RealClock
    from appliance.estimator import EstimatorContext, estimator_class
    from drivers.samples import Frame
    from simulator.surveillance import open_scene

    cv2.setNumThreads(1)
    scene = open_scene("surveillance", 3, width=640, height=480)
    cls = estimator_class("shadow")
    estimator = cls(cls.Params(), EstimatorContext("shadow", None, RealClock(), 15.0))
    peer = OpenCVShadowPeer(ForegroundConfig(subtractor="mog2"))
    spent = {"live estimator": 0.0, "mog2-peer": 0.0}
    for index in range(1, frames + 1):
        t = 3.0 + index / 15.0
        frame = Frame(scene.render(t, index), 1000.0 + t, index)
        start = time.process_time()
        estimator.step({"camera": frame}, t)
        spent["live estimator"] += time.process_time() - start
        start = time.process_time()
        peer.segment(frame.image)
        spent["mog2-peer"] += time.process_time() - start
    ms = {k: 1000.0 * v / frames for k, v in spent.items()}
    text = [f"live 640x480 (sim surveillance, {frames} frames, default parameters, work_width 320): "
            + ", ".join(f"{k} {v:.1f} ms CPU/frame" for k, v in ms.items())]
    return "live 640x480", text, ms


def run(args: argparse.Namespace) -> dict[str, Any]:
    methods = [m for m in args.methods.split(",") if m]
    unknown = sorted(set(methods) - set(METHODS))
    if unknown:
        raise SystemExit(f"bench shadow: unknown methods {unknown}; known {METHODS}")
    cases = [c for c in args.cases.split(",") if c]
    sizes = [parse_size(s) for s in args.sizes.split(",") if s]
    figures: dict[str, Any] = {"report": []}
    jobs: list[tuple[Any, ...]] = [(live_job,)]
    cdnet, skipped = dataset_folder(args, "cdnet", CDNET, "input")
    if cdnet is not None:
        args.cdnet = cdnet  # the cross-validation below reads it too
        jobs += [(cdnet_job, cdnet, size, methods, args.max_frames) for size in sizes]
    else:
        figures["report"].append(skipped)
    # spawn, not fork: benchmarks run before this one (``bench all``) leave native threads
    # (OpenCV, BLAS, servers) whose locks a forked child would inherit held, and hang
    spawn = multiprocessing.get_context("spawn")
    with tempfile.TemporaryDirectory() as tmp, \
            ProcessPoolExecutor(max_workers=max(1, args.jobs), mp_context=spawn) as pool:
        futures = [pool.submit(job[0], *job[1:]) for job in jobs]  # run while the clips are written
        clips = write_cases(Path(tmp), cases, args.sim_frames, args.sim_seed)
        futures += [pool.submit(sim_job, case, folder, heading, list(SIM_METHODS))
                    for case, (folder, heading) in clips.items()]
        if args.cv:
            pending = shadow_cv.submit(pool, args, clips, cdnet_job, sim_job)
        for future in futures:
            key, text, results = future.result()
            figures[key] = _plain(results)
            figures["report"] += text
        if args.cv:
            figures["cv"], text = shadow_cv.collect(pending)
            figures["report"] += text
    figures["report"].append("ms/frame: CPU time of the method's process per frame (one OpenCV thread)")
    return figures


def _plain(results: Any) -> Any:
    """Results without the Counts objects (for the JSON figures)."""
    if isinstance(results, dict):
        return {k: _plain(v) for k, v in results.items() if k != "counts"}
    return results
