"""Shadow figures: CDnet F, precision, recall, Prati's eta and xi, the paper's AC, and ms per
frame for OpenCV's MOG2 shadow detection (the peer), paper-faithful Javed, the enhanced method
(CS for the reject class) and the best configuration, on a CDnet video at its native size and
upscaled, and on a simulated clip with ground truth.

    fieldsense bench shadow --cdnet ../shared/datasets/cdnet-busStation [--sizes 360x240,640x480]

CDnet scoring: frames of temporalROI.txt only, pixels inside ROI.bmp, 85/170 skipped. Every
method sees every frame from the first (background learning) and is timed on all of them.
"""

from __future__ import annotations

import argparse
import multiprocessing
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from appliance.estimators.shadow.classify import ShadowSegmenter
from appliance.estimators.shadow.evaluate import Counts
from appliance.estimators.shadow.foreground import ForegroundConfig, OpenCVShadowPeer
from appliance.estimators.shadow.presets import preset
from appliance.harness.bench import dataset_folder
from drivers.frames import list_images, read_image

CDNET = "cdnet-busStation"  # the dataset's folder name under --datasets
METHODS = ("mog2-peer", "knn-peer", "javed", "enhanced", "best")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--cdnet", type=Path, default=None,
                        help=f"a CDnet video folder (input/, groundtruth/); default <--datasets>/{CDNET}")
    parser.add_argument("--sizes", default="360x240,640x480", help="frame sizes WxH, comma-separated")
    parser.add_argument("--methods", default=",".join(METHODS), help=f"subset of {','.join(METHODS)}")
    parser.add_argument("--sim-frames", type=int, default=300, help="simulated clip length (0 = skip)")
    parser.add_argument("--sim-seed", type=int, default=11)
    parser.add_argument("--max-frames", type=int, default=0, help="stop after N frames (quick runs)")
    parser.add_argument("--jobs", type=int, default=2, help="clips run in parallel processes")


def make_method(name: str, shadow_direction_deg: float | None = None) -> Any:
    if name == "mog2-peer":
        return OpenCVShadowPeer(ForegroundConfig(subtractor="mog2"))
    if name == "knn-peer":
        return OpenCVShadowPeer(ForegroundConfig(subtractor="knn"))
    if name == "best+sun":
        return ShadowSegmenter(preset("best", {"post.shadow_direction_deg": shadow_direction_deg}))
    return ShadowSegmenter(preset(name))


def parse_size(text: str) -> tuple[int, int]:
    w, _, h = text.lower().partition("x")
    return int(w), int(h)


def run_clip(frames: list[Path], truth: dict[int, Path], roi: np.ndarray | None, scored: range,
             size: tuple[int, int] | None, methods: list[str],
             shadow_direction_deg: float | None = None) -> dict[str, dict[str, float]]:
    """Run each method over ``frames`` (1-based numbers), score the numbers in ``scored``.
    ``best+sun`` (the best configuration told the shadow direction) runs when it is known."""
    if shadow_direction_deg is not None and "best" in methods:
        methods = [*methods, "best+sun"]
    runners = {name: make_method(name, shadow_direction_deg) for name in methods}
    counts = {name: Counts() for name in methods}
    seconds = dict.fromkeys(methods, 0.0)
    roi_sized = roi
    for number, path in enumerate(frames, start=1):
        frame = read_image(path)
        native = frame.shape[1::-1]
        if size is not None and size != native:
            frame = cv2.resize(frame, size, interpolation=cv2.INTER_LINEAR)
        if roi is not None and roi_sized is roi and roi.shape[1::-1] != frame.shape[1::-1]:
            roi_sized = cv2.resize(roi.astype(np.uint8), frame.shape[1::-1],
                                   interpolation=cv2.INTER_NEAREST) > 0
        gt = None
        if number in scored and number in truth:
            gt = read_image(truth[number], "grey")
            if gt.shape != frame.shape[:2]:
                gt = cv2.resize(gt, frame.shape[1::-1], interpolation=cv2.INTER_NEAREST)
        for name, runner in runners.items():
            start = time.process_time()
            labels = runner.segment(frame)
            seconds[name] += time.process_time() - start
            if gt is not None:
                if roi_sized is not None:
                    labels = np.where(roi_sized, labels, 0).astype(np.uint8)
                counts[name].add(labels, gt, roi_sized)
    out = {}
    for name in methods:
        scores = counts[name].scores()
        scores["ms_per_frame"] = 1000.0 * seconds[name] / max(1, len(frames))
        out[name] = scores
    return out


def cdnet_clip(folder: Path, max_frames: int) -> tuple[list[Path], dict[int, Path], np.ndarray | None, range]:
    frames = list_images(folder / "input")
    if max_frames:
        frames = frames[:max_frames]
    truth = {int(p.stem[2:]): p for p in list_images(folder / "groundtruth")}
    first, last = (int(v) for v in (folder / "temporalROI.txt").read_text().split()[:2])
    roi_path = folder / "ROI.bmp"
    roi = read_image(roi_path, "grey") > 0 if roi_path.exists() else None
    return frames, truth, roi, range(first, last + 1)


def _lines(title: str, results: dict[str, dict[str, float]]) -> list[str]:
    lines = [title, f"  {'method':<10} {'F':>6} {'prec':>6} {'recall':>6} {'eta':>6} {'xi':>6} "
                    f"{'AC':>6} {'ms/frame':>9}"]
    for name, s in results.items():
        lines.append(f"  {name:<10} {s['F']:6.3f} {s['precision']:6.3f} {s['recall']:6.3f} "
                     f"{s['eta']:6.3f} {s['xi']:6.3f} {s['AC']:6.3f} {s['ms_per_frame']:9.1f}")
    return lines


def _cdnet_job(folder: Path, size: tuple[int, int], methods: list[str],
               max_frames: int) -> tuple[str, list[str], Any]:
    cv2.setNumThreads(1)
    frames, truth, roi, scored = cdnet_clip(folder, max_frames)
    key = f"cdnet {folder.name} {size[0]}x{size[1]}"
    results = run_clip(frames, truth, roi, scored, size, methods)
    title = f"{key}: frames {scored.start}-{scored.stop - 1} in ROI ({len(frames)} processed)"
    return key, _lines(title, results), results


def _sim_job(frames_count: int, seed: int, size: tuple[int, int],
             methods: list[str]) -> tuple[str, list[str], Any]:
    import tempfile

    from simulator.surveillance import open_scene, write_clip

    cv2.setNumThreads(1)
    direction = float(open_scene("surveillance", seed).params["shadow_direction_deg"])
    with tempfile.TemporaryDirectory() as tmp:
        clip = write_clip(Path(tmp), frames_count, seed, width=size[0], height=size[1])
        frames, truth, roi, scored = cdnet_clip(clip, 0)
        results = run_clip(frames, truth, roi, scored, None, methods, direction)
    key = f"sim surveillance seed {seed} {size[0]}x{size[1]}"
    return key, _lines(f"{key}: frames {scored.start}-{scored.stop - 1}", results), results


def run(args: argparse.Namespace) -> dict[str, Any]:
    methods = [m for m in args.methods.split(",") if m]
    unknown = sorted(set(methods) - set(METHODS))
    if unknown:
        raise SystemExit(f"bench shadow: unknown methods {unknown}; known {METHODS}")
    sizes = [parse_size(s) for s in args.sizes.split(",") if s]
    figures: dict[str, Any] = {"report": []}
    jobs: list[tuple[Any, ...]] = []
    cdnet, skipped = dataset_folder(args, "cdnet", CDNET, "input")
    if cdnet is not None:
        jobs += [(_cdnet_job, cdnet, size, methods, args.max_frames) for size in sizes]
    else:
        figures["report"].append(skipped)
    if args.sim_frames > 0:
        jobs += [(_sim_job, args.sim_frames, args.sim_seed, size, methods) for size in sizes]
    # spawn, not fork: benchmarks run before this one (``bench all``) leave native threads
    # (OpenCV, BLAS, servers) whose locks a forked child would inherit held, and hang
    spawn = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=max(1, args.jobs), mp_context=spawn) as pool:
        futures = [pool.submit(job[0], *job[1:]) for job in jobs]
        for future in futures:
            key, lines, results = future.result()
            figures[key] = results
            figures["report"] += lines
    figures["report"].append("ms/frame: CPU time of the method's process per frame (one OpenCV thread)")
    return figures
