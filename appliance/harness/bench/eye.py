"""Eye figures: pupil detection rate, centre error and speed, ours beside Pupil Labs' detector.

By default: detection rate (centre within 5 px, misses count), median centre error and frames
per second for each pupil method and for the peer (Pupil Labs ``pupil-detectors``, native and
half size), on the real crops of ``--inp`` and on simulated sequences.

    fieldsense bench eye [--inp DIR] [--methods dt,ac,ac-em,ac-dt] [--sim-frames 150] [--cv]
    fieldsense bench eye --fit-confidence [--scenes 40] [--scene-frames 6]
    fieldsense bench eye --whole-process [--inp DIR | --frames DIR] [--runs 3]

``--cv`` adds leave-one-subject-out cross-validation of the ``dt`` settings (and of the ``ac``
start) on the real crops: for each subject the settings with the most hits on the other subjects
are scored on that subject alone (held-out figures); the best settings on all subjects give the
tuned (training) figures.

``--fit-confidence`` instead fits the confidence model on varied simulated eyes and prints its
coefficients (for ``confidence.COEFFICIENTS``) and their reliability on those fits (training
figures; the real-crop reliability is the default run's). Each calibration scene draws its own
look (size, pupil and iris size, an iris nearly as dark as the pupil, heavy lids, an off-centre
eye, blur, noise) and each frame its own gain, offset and cast shadow, so that the set holds
wrong fits of the kinds real crops show (locked on the iris, a shadow, the lid line). A fit
counts as right when the frame shows a pupil and the centre is within 5 px of the truth.

``--whole-process`` instead times ``fieldsense eye track`` as a whole process against the peer
doing the same job (read each image, detect, write a CSV row), each in its own process, in
turns, ``--runs`` times: CPU ms a frame from the second frame on (start-up, imports and numba's
cache load excluded). The peer's loop runs as ``python -m appliance.harness.bench.eye FOLDER OUT.csv``.
"""

from __future__ import annotations

import argparse
import csv
import itertools
import math
import re
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterable
from dataclasses import replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from appliance.errors import DatasetError
from appliance.estimators.eye import confidence as confidence_model
from appliance.estimators.eye.contour import ContourSettings, ContourTracker
from appliance.estimators.eye.detect import Detection, DTSettings, TemplateDetector
from appliance.estimators.eye.ellipse import Ellipse
from appliance.estimators.eye.tracker import METHODS, make_tracker, warm_up
from appliance.harness.bench import dataset_folder
from appliance.progress import Progress, show
from drivers.frames import list_images, read_image
from simulator.eye import EyeScene
from simulator.scenario import Scenario, load_scenario

INP = "eye-inp"  # the dataset's folder name under --datasets
HIT_PX = 5.0
KEEP_RIGHT = 0.98  # --fit-confidence: the found threshold printed keeps this share of the right fits

# a frame: (name, grey image, truth (cx, cy) or None when no pupil is visible)
Frame = tuple[str, np.ndarray, tuple[float, float] | None]
Detect = Callable[[np.ndarray], Detection]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--inp", type=Path, default=None,
                        help=f"eye-inp folder (ground_truth.csv); default <--datasets>/{INP}")
    parser.add_argument("--methods", default=None,
                        help=f"comma-separated methods (default {','.join(METHODS)}; with --fit-confidence "
                        f"and --whole-process: dt,ac)")
    parser.add_argument("--particles", type=int, default=100)
    parser.add_argument("--sim-frames", type=int, default=150, help="frames per simulated sequence")
    parser.add_argument("--sim-seeds", type=int, default=1, help="simulated sequences per scenario")
    parser.add_argument("--sim-scenarios", default="eye,eye-hard", help="comma-separated eye scenarios")
    parser.add_argument("--sim-size", default="", metavar="WxH",
                        help="render the simulated eyes at this size (default: the scenario's own)")
    parser.add_argument("--limit", type=int, default=0, help="use only the first N real crops (0: all)")
    parser.add_argument("--no-peer", action="store_true", help="skip pupil-detectors")
    parser.add_argument("--cv", action="store_true",
                        help="also cross-validate the dt (and ac) settings, one subject out (minutes)")
    what = parser.add_mutually_exclusive_group()
    what.add_argument("--fit-confidence", action="store_true",
                      help="fit the confidence model on varied simulated eyes instead")
    what.add_argument("--whole-process", action="store_true",
                      help="time eye track as a whole process against the peer's loop instead")
    parser.add_argument("--scenes", type=int, default=40, help="--fit-confidence: varied simulated scenes")
    parser.add_argument("--scene-frames", type=int, default=6,
                        help="--fit-confidence: independent frames per varied scene")
    parser.add_argument("--scenarios", default="eye,eye-hard",
                        help="--fit-confidence: shipped eye scenarios added as they are")
    parser.add_argument("--scenario-frames", type=int, default=30,
                        help="--fit-confidence: frames per shipped scenario")
    parser.add_argument("--frames", type=Path, default=None,
                        help="--whole-process: folder of eye images (default <--inp>/images)")
    parser.add_argument("--runs", type=int, default=3, help="--whole-process: runs of each, in turns")


def _methods(args: argparse.Namespace, default: str) -> list[str]:
    return [m.strip() for m in (args.methods or default).split(",") if m.strip()]


def real_frames(folder: Path, limit: int = 0) -> list[Frame]:
    rows = list(csv.DictReader((folder / "ground_truth.csv").open()))
    if limit:
        rows = rows[:limit]
    frames = []
    for r in rows:
        image = read_image(folder / r["image"], "grey")
        frames.append((r["image"], image, (float(r["cx"]), float(r["cy"]))))
    return frames


def sim_frames(count: int, seed: int, scenario: str = "eye", size: str = "") -> list[Frame]:
    overrides = {}
    if size:
        width, _, height = size.lower().partition("x")
        overrides = {"width": int(width), "height": int(height)}
    scene = EyeScene(load_scenario(scenario), seed, **overrides)
    frames = []
    for index in range(count):
        t = index / scene.fps
        truth = scene.truth(t)
        visible = (truth["cx"], truth["cy"]) if truth["found"] else None
        frames.append((f"sim{seed}:{index}", scene.render(t, index + 1), visible))
    return frames


def score(frames: list[Frame], detect: Detect) -> dict[str, Any]:
    """Detection rate over frames with a visible pupil (a miss or a far guess fails), median
    error over found frames, false detections on frames without a pupil, frames per second."""
    errors, hits, visible, false_found, confidences, fits = [], 0, 0, 0, [], []
    start, start_cpu = time.perf_counter(), time.process_time()
    results = [detect(image) for _, image, _ in frames]
    elapsed, cpu = time.perf_counter() - start, time.process_time() - start_cpu
    for (_, _, truth), d in zip(frames, results, strict=True):
        if truth is None:
            false_found += int(d.found)
            continue
        visible += 1
        if d.ellipse is not None:  # every fit, found or not, for the reliability table
            error = math.hypot(d.ellipse.cx - truth[0], d.ellipse.cy - truth[1])
            fits.append((d.confidence, error <= HIT_PX))
        else:
            fits.append((0.0, False))
        if d.found and d.ellipse is not None:
            error = math.hypot(d.ellipse.cx - truth[0], d.ellipse.cy - truth[1])
            errors.append(error)
            hits += int(error <= HIT_PX)
            confidences.append((d.confidence, error <= HIT_PX))
    blinks = len(frames) - visible
    return {"rate": hits / max(visible, 1), "median_px": float(np.median(errors)) if errors else math.nan,
            "found": len(errors), "visible": visible, "blink_frames": blinks, "false_found": false_found,
            "fps": len(frames) / elapsed, "ms": 1e3 * elapsed / len(frames),
            "cpu_ms": 1e3 * cpu / len(frames),
            "reliability": reliability(confidences),
            "calibration": calibration(fits, visible)}


def reliability(pairs: list[tuple[float, bool]]) -> list[tuple[str, int, float]]:
    """Share of hits per confidence band, for the found frames."""
    bands = [(0.5, 0.8), (0.8, 0.95), (0.95, 1.01)]
    out = []
    for lo, hi in bands:
        inside = [hit for c, hit in pairs if lo <= c < hi]
        out.append((f"{lo:.2f}-{min(hi, 1.0):.2f}", len(inside),
                    float(np.mean(inside)) if inside else math.nan))
    return out


CAL_BANDS = ((0.0, 0.2), (0.2, 0.4), (0.4, 0.6), (0.6, 0.8), (0.8, 0.95), (0.95, 1.01))
THRESHOLDS = (0.0, 0.3, 0.5, 0.8, 0.9)  # 0: every fit counts (the rate before confidence gating)


def calibration(fits: list[tuple[float, bool]], visible: int) -> dict[str, Any]:
    """Reliability of every fit on a frame with a pupil (found or not; no fit counts as
    confidence 0 and a miss): per band the count, the share of hits and the mean confidence;
    the expected calibration error (count-weighted mean |hits - confidence|); the detection rate
    when fits below each threshold count as not found."""
    conf = np.array([c for c, _ in fits], float)
    hit = np.array([h for _, h in fits], float)
    bands, ece = [], 0.0
    for lo, hi in CAL_BANDS:
        inside = (conf >= lo) & (conf < hi)
        n = int(inside.sum())
        if n:
            ece += n * abs(hit[inside].mean() - conf[inside].mean())
        bands.append((f"{lo:.2f}-{min(hi, 1.0):.2f}", n, float(hit[inside].mean()) if n else math.nan))
    at = {t: float(((conf >= t) & (hit > 0)).sum()) / max(visible, 1) for t in THRESHOLDS}
    return {"bands": bands, "ece": ece / max(len(conf), 1), "rate_at": at,
            "kept_at": {t: int((conf >= t).sum()) for t in THRESHOLDS}}


def ours(method: str, sequence: bool, particles: int) -> Detect:
    tracker = make_tracker(method, sequence=sequence, particles=particles)
    if sequence:
        return tracker.track

    def independent(image: np.ndarray) -> Detection:
        tracker.reset()
        return tracker.track(image)

    return independent


def halved(detect: Detect) -> Detect:
    """Run ``detect`` on the image halved (area averaging); answer in full-size pixels."""

    def run_half(image: np.ndarray) -> Detection:
        d = detect(cv2.resize(image, None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA))
        return Detection(d.found, d.ellipse.scaled(2.0) if d.ellipse else None, d.confidence, d.features)

    return run_half


def peer(half: bool) -> Detect:
    """Pupil Labs Detector2D, one frame at a time; confidence 0 means it found nothing."""
    from pupil_detectors import Detector2D

    detector = Detector2D()

    def detect(image: np.ndarray) -> Detection:
        scale = 0.5 if half else 1.0
        small = cv2.resize(image, None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA) if half else image
        result = detector.detect(np.ascontiguousarray(small))
        confidence = float(result["confidence"])
        (cx, cy), (w, h) = result["ellipse"]["center"], result["ellipse"]["axes"]
        if confidence <= 0.0:
            return Detection(False, None, 0.0)
        e = Ellipse(cx, cy, w / 2, h / 2, math.radians(result["ellipse"]["angle"])).scaled(1 / scale)
        return Detection(True, e, confidence)

    return detect


def head_to_head(frames: list[Frame], detectors: dict[str, Detect], passes: int = 3) -> dict[str, Any]:
    """Per-frame wall and CPU ms of each detector, the detectors taking turns on every frame
    (so a loaded machine slows them alike), OpenCV on one thread."""
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    wall = dict.fromkeys(detectors, 0.0)
    cpu = dict.fromkeys(detectors, 0.0)
    try:
        for _ in range(passes):
            for _, image, _ in frames:
                for label, detect in detectors.items():
                    t0, c0 = time.perf_counter(), time.process_time()
                    detect(image)
                    wall[label] += time.perf_counter() - t0
                    cpu[label] += time.process_time() - c0
    finally:
        cv2.setNumThreads(threads)
    count = passes * len(frames)
    return {label: {"ms": 1e3 * wall[label] / count, "cpu_ms": 1e3 * cpu[label] / count}
            for label in detectors}


def _speed_lines(speed: dict[str, Any]) -> list[str]:
    lines = ["  speed, taking turns frame by frame (3 passes, one OpenCV thread):"]
    base = speed.get("pupil-detectors native")
    for label, s in speed.items():
        ratio = f"  {s['cpu_ms'] / base['cpu_ms']:.2f}x the peer's CPU" if base and label != \
            "pupil-detectors native" else ""
        lines.append(f"    {label:<28} {s['ms']:.2f} ms a frame, {s['cpu_ms']:.2f} ms CPU, "
                     f"{1e3 / max(s['cpu_ms'], 1e-9):.0f} frames/s of CPU{ratio}")
    return lines


def _line(label: str, s: dict[str, Any]) -> str:
    extra = f", false detections on {s['false_found']}/{s['blink_frames']} blink frames" \
        if s["blink_frames"] else ""
    return (f"  {label:<28} rate@5px {100 * s['rate']:5.1f} %  median {s['median_px']:.2f} px  "
            f"found {s['found']}/{s['visible']}{extra}  {s['ms']:.2f} ms a frame ({s['cpu_ms']:.2f} ms CPU)")


def _calibration_lines(method: str, cal: dict[str, Any]) -> list[str]:
    bands = ", ".join(f"{b}: {100 * r:.0f} % of {n}" for b, n, r in cal["bands"] if n)
    rates = ", ".join(f"conf>={t}: {100 * r:.1f} % ({cal['kept_at'][t]} kept)"
                      for t, r in cal["rate_at"].items())
    return [f"  {method:<6} {bands}; ECE {cal['ece']:.3f}", f"  {'':<6} rate@5px with {rates}"]


def _peers(no_peer: bool) -> Iterable[tuple[str, Detect]]:
    if no_peer:
        return []
    try:
        import pupil_detectors  # noqa: F401
    except ImportError:
        return []
    return [("pupil-detectors native", peer(False)), ("pupil-detectors half size", peer(True))]


def run(args: argparse.Namespace) -> dict[str, Any]:
    if args.fit_confidence:
        return fit_confidence(args)
    if args.whole_process:
        return whole_process(args)
    methods = _methods(args, ",".join(METHODS))
    report, results = [], {}
    peers = list(_peers(args.no_peer))
    if args.no_peer is False and not peers:
        report.append("peer skipped: pupil-detectors is not installed (make bench installs it: "
                      "pip install --no-deps pupil-detectors==2.0.2 cysignals)")
    for method in methods:  # compile (or load numba's cache) outside the timing
        warm_up(make_tracker(method, particles=args.particles))
    inp, skipped = dataset_folder(args, "inp", INP, "ground_truth.csv")
    if inp is not None:
        frames = real_frames(inp, args.limit)
        report.append(f"real crops: {inp} ({len(frames)} frames, {frames[0][1].shape[1]}x"
                      f"{frames[0][1].shape[0]}, each frame on its own; our settings were chosen on "
                      f"these crops, so these rates are tuned: --cv gives the held-out ones)")
        for method in methods:
            results[f"real/{method}"] = s = score(frames, ours(method, False, args.particles))
            report.append(_line(method, s))
        if "dt" in methods:
            results["real/dt half size"] = s = score(frames, halved(ours("dt", False, args.particles)))
            report.append(_line("dt half size", s))
        for label, detect in peers:
            results[f"real/{label}"] = s = score(frames, detect)
            report.append(_line(label, s))
        contenders = {m: ours(m, False, args.particles) for m in methods}
        contenders.update({label: detect for label, detect in peers if label.endswith("native")})
        results["real/speed"] = speed = head_to_head(frames, contenders)
        report.extend(_speed_lines(speed))
        if args.cv:
            results["real/cv"] = cv = cross_validate(frames)
            report.extend(cv_report(cv))
            if "ac" in methods:
                results["real/cv ac"] = cv = cross_validate(frames, method="ac")
                report.extend(cv_report(cv))
        report.append("  reliability on the real crops (every fit, found or not): hits per confidence band")
        for method in methods:
            report.extend(_calibration_lines(method, results[f"real/{method}"]["calibration"]))
    else:
        report.append(skipped)
    for scenario in [name.strip() for name in args.sim_scenarios.split(",") if name.strip()]:
        for seed in range(args.sim_seeds):
            frames = sim_frames(args.sim_frames, seed, scenario, args.sim_size)
            key = f"sim:{scenario}:{seed}"
            report.append(f"simulated {scenario} seed {seed}: {len(frames)} frames {frames[0][1].shape[1]}x"
                          f"{frames[0][1].shape[0]} at 30 Hz (tracked as a sequence)")
            for method in methods:
                results[f"{key}/{method}"] = s = score(frames, ours(method, True, args.particles))
                report.append(_line(method, s))
            for label, detect in peers:
                results[f"{key}/{label}"] = s = score(frames, detect)
                report.append(_line(label, s))
    return {"results": results, "report": report}


# ---- cross-validation (--cv)

GRID = {"compression": (0.1, 0.15, 0.2), "coarse_px": (80.0, 100.0), "final_compression": (0.3, 0.5),
        "candidates": (3, 4)}


# the active contour's start (contour.ContourSettings), 100 particles
AC_GRID = {"start_share": (0.5, 1.0), "start_spread_frac": (0.05, 0.1, 0.25)}


def subject_of(name: str) -> str:
    """The subject of an eye-inp image name (``images/<subject>_<eye>_<frame>.png``)."""
    match = re.search(r"(\d+)_(Left|Right)_", name)
    return match.group(1) if match else name


def errors_for(frames: list, settings: DTSettings | ContourSettings) -> np.ndarray:
    """Centre error per frame (px; inf when not found) of dt, or of ac with these contour settings."""
    if isinstance(settings, ContourSettings):
        tracker = ContourTracker(particles=100, contour=settings)

        def detect(image: np.ndarray) -> Detection:
            tracker.reset()
            return tracker.track(image)
    else:
        detect = TemplateDetector(settings).detect
    out = []
    for _, image, truth in frames:
        d = detect(image)
        e = d.ellipse
        out.append(math.hypot(e.cx - truth[0], e.cy - truth[1]) if d.found and e is not None else math.inf)
    return np.array(out)


def cross_validate(frames: list, progress=show, method: str = "dt") -> dict[str, Any]:
    """Held-out and tuned detection rate and median error over the settings grid of ``method``
    (dt: GRID over DTSettings; ac: AC_GRID over ContourSettings)."""
    table, base = (GRID, DTSettings()) if method == "dt" else (AC_GRID, ContourSettings())
    grid = [dict(zip(table, values, strict=True)) for values in itertools.product(*table.values())]
    errors = {}
    for k, values in enumerate(grid):
        errors[k] = errors_for(frames, replace(base, **values))
        if progress is not None:
            progress(f"eye cross-validation ({method}): settings {k + 1}/{len(grid)}")
    if progress is not None:
        progress("")
    subjects = np.array([subject_of(name) for name, _, _ in frames])
    held, folds = np.empty(len(frames)), []
    for subject in np.unique(subjects):
        train = subjects != subject
        best = max(errors, key=lambda k: ((errors[k][train] <= HIT_PX).sum(),
                                          -np.median(errors[k][train])))
        held[~train] = errors[best][~train]
        folds.append((str(subject), grid[best], float((errors[best][~train] <= HIT_PX).mean())))
    tuned = max(errors, key=lambda k: ((errors[k] <= HIT_PX).sum(), -np.median(errors[k])))
    found = held[np.isfinite(held)]
    return {"held_rate": float((held <= HIT_PX).mean()), "held_median_px": float(np.median(found)),
            "tuned_settings": grid[tuned], "tuned_rate": float((errors[tuned] <= HIT_PX).mean()),
            "tuned_median_px": float(np.median(errors[tuned][np.isfinite(errors[tuned])])),
            "folds": folds, "grid": len(grid), "method": method}


def cv_report(cv: dict[str, Any]) -> list[str]:
    method = cv.get("method", "dt")
    lines = [f"  cross-validation, leave one subject out over {cv['grid']} {method} settings:",
             f"    held-out: rate@5px {100 * cv['held_rate']:.1f} %  median {cv['held_median_px']:.2f} px",
             f"    tuned (best on all subjects, a training figure): rate@5px {100 * cv['tuned_rate']:.1f} %  "
             f"median {cv['tuned_median_px']:.2f} px  with {cv['tuned_settings']}"]
    lines += [f"    subject {s}: chose {settings}, held-out rate {100 * rate:.1f} %"
              for s, settings, rate in cv["folds"]]
    return lines


# ---- confidence fit (--fit-confidence)

SIZES = ((96, 72), (160, 120), (200, 200), (240, 180))


def varied_scene(seed: int):
    """An eye scene with its look drawn at random (seeded)."""
    rng = np.random.default_rng(seed)
    base = load_scenario("eye")
    pupil = float(rng.uniform(12, 55))
    width, height = SIZES[int(rng.integers(len(SIZES)))]
    u = rng.uniform
    iris_step = float(rng.choice([u(6, 20), u(20, 80)]))  # half the scenes: iris nearly as dark as the pupil
    params = {**base.scene_params,
              "pupil_dn": pupil, "iris_dn": pupil + iris_step,
              "sclera_dn": float(rng.uniform(110, 210)), "skin_dn": float(rng.uniform(80, 180)),
              "iris_radius_frac": float(u(0.2, 0.36)), "pupil_radius_frac": float(u(0.25, 0.6)),
              "noise_dn": float(rng.uniform(0.5, 8)), "blur_px": float(rng.uniform(0.4, 2.0)),
              "glints": int(rng.integers(0, 3)), "lashes": int(rng.integers(5, 45)),
              "lid_top_frac": float(u(0.15, 0.45)), "lid_bottom_frac": float(u(0.15, 0.4)),
              "centre_x_frac": float(u(0.35, 0.65)), "centre_y_frac": float(u(0.35, 0.65)),
              "blink_every_s": 1.0, "blink_s": 0.3}
    scenario = Scenario("eye-calibration", base.kind, "eye", "varied calibration eye", base.device, params)
    return EyeScene(scenario, seed, width=width, height=height), rng


def shade(image: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A random gain and offset and a soft cast shadow (a darkened half-plane) over the frame."""
    h, w = image.shape
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    angle = rng.uniform(0, 2 * np.pi)
    d = (xx - w * rng.uniform(0.2, 0.8)) * np.cos(angle) + (yy - h * rng.uniform(0.2, 0.8)) * np.sin(angle)
    shadow = 1.0 - rng.uniform(0.0, 0.6) / (1.0 + np.exp(-d / (0.05 * max(h, w))))
    out = image.astype(np.float32) * shadow * rng.uniform(0.5, 1.4) + rng.uniform(-15, 30)
    return np.clip(out, 0, 255).astype(np.uint8)


def shipped_scene(name: str, seed: int):
    return EyeScene(load_scenario(name), seed), np.random.default_rng(seed)


def collect(seed: int, frames: int, method: str, scenario: str = "") -> tuple[list[list[float]], list[int]]:
    """Feature rows and right/wrong labels of ``frames`` independent frames of a varied scene
    (shaded), or of the shipped ``scenario`` as it is."""
    scene, rng = shipped_scene(scenario, seed) if scenario else varied_scene(seed)
    tracker = make_tracker(method, found_threshold=0.0, seed=seed)
    rows, labels = [], []
    for index in range(frames):
        t = float(rng.uniform(0, 30))
        truth = scene.truth(t)
        tracker.reset()
        image = scene.render(t, index + 1)
        d = tracker.track(image if scenario else shade(image, rng))
        if d.ellipse is None or not d.features:
            continue
        right = bool(truth["found"]) and math.hypot(d.ellipse.cx - truth["cx"],
                                                    d.ellipse.cy - truth["cy"]) <= HIT_PX
        rows.append([d.features[name] for name in confidence_model.FEATURES])
        labels.append(int(right))
    return rows, labels


def fit_confidence(args: argparse.Namespace) -> dict[str, Any]:
    """Logistic coefficients of the confidence model and their reliability on the training fits."""
    methods = _methods(args, "dt,ac")
    scenarios = [name.strip() for name in args.scenarios.split(",") if name.strip()]
    jobs = [(1000 + seed, args.scene_frames, method, "") for seed in range(args.scenes) for method in methods]
    jobs += [(100, args.scenario_frames, method, name) for name in scenarios for method in methods]
    x, y = [], []
    progress = Progress(len(jobs), "eye confidence")
    for done, (seed, frames, method, scenario) in enumerate(jobs, 1):
        rows, labels = collect(seed, frames, method, scenario)
        x += rows
        y += labels
        progress.update(done, f"{len(y)} fits")
    progress.close()
    x_arr, y_arr = np.array(x), np.array(y, float)
    coefficients = confidence_model.fit_logistic(x_arr, y_arr)
    p = np.array([confidence_model.confidence(dict(zip(confidence_model.FEATURES, r, strict=True)),
                                              coefficients) for r in x_arr])
    report = [f"{len(y_arr)} fits, {int(y_arr.sum())} right; features {confidence_model.FEATURES}",
              "reliability on these simulated fits (training figures):"]
    for lo, hi in ((0.0, 0.2), (0.2, 0.5), (0.5, 0.8), (0.8, 0.95), (0.95, 1.01)):
        inside = (p >= lo) & (p < hi)
        if inside.any():
            report.append(f"  confidence {lo:.2f}-{min(hi, 1):.2f}: {inside.sum()} fits, "
                          f"{100 * y_arr[inside].mean():.0f} % right")
    keep = float(np.percentile(p[y_arr > 0], 100 * (1 - KEEP_RIGHT))) if y_arr.any() else 0.5
    wrong = int(((p >= keep) & (y_arr == 0)).sum())
    report.append(f"found threshold keeping {100 * KEEP_RIGHT:.0f} % of right fits: {keep:.3f} "
                  f"({wrong} of {int((y_arr == 0).sum())} wrong fits kept)")
    report.append(f"COEFFICIENTS = {coefficients}  (into appliance/estimators/eye/confidence.py)")
    return {"report": report, "coefficients": list(coefficients), "fits": len(y_arr),
            "right": int(y_arr.sum()), "found_threshold": keep}


# ---- whole process (--whole-process)

SUMMARY = re.compile(r"([\d.]+) ms a frame \(([\d.]+) ms CPU\)")


def _eye_track(method: str, frames: Path, out: Path) -> dict[str, float]:
    command = [sys.executable, "-m", "appliance.cli", "eye", "track", "--method", method,
               "--frames", str(frames), "--out", str(out)]
    done = subprocess.run(command, capture_output=True, text=True, check=False)
    match = SUMMARY.search(done.stderr)
    if done.returncode != 0 or match is None:
        raise DatasetError(f"eye track --method {method} on {frames} failed: {done.stderr.strip()[-300:]}")
    return {"ms": float(match.group(1)), "cpu_ms": float(match.group(2))}


def _peer(frames: Path, out: Path) -> dict[str, float]:
    command = [sys.executable, "-m", "appliance.harness.bench.eye", str(frames), str(out)]
    done = subprocess.run(command, capture_output=True, text=True, check=False)
    match = SUMMARY.search(done.stdout)
    if done.returncode != 0 or match is None:
        raise DatasetError(f"peer loop on {frames} failed: {done.stderr.strip()[-300:]}")
    return {"ms": float(match.group(1)), "cpu_ms": float(match.group(2))}


def whole_process(args: argparse.Namespace) -> dict[str, Any]:
    """CPU ms a frame of eye track (per method) and of the peer's loop, each a process of its own."""
    frames = args.frames
    if frames is None:
        inp, skipped = dataset_folder(args, "inp", "eye-inp", "images")
        if inp is None:
            return {"report": [skipped.replace("inp:", "whole process:")], "results": {}}
        frames = inp / "images"
    methods = _methods(args, "dt,ac")
    labels = methods + (["pupil-detectors"] if list(_peers(args.no_peer)) else [])
    runs: dict[str, list[dict[str, float]]] = {label: [] for label in labels}
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "track.csv"
        for k in range(args.runs):
            for label in labels:
                show(f"eye whole process: run {k + 1}/{args.runs}, {label}")
                runs[label].append(_peer(frames, out) if label == "pupil-detectors"
                                   else _eye_track(label, frames, out))
    show("")
    report = [f"whole process on {frames}, {args.runs} runs in turns (CPU ms a frame after start-up):"]
    peer = runs.get("pupil-detectors")
    for label, measured in runs.items():
        cpu = ", ".join(f"{m['cpu_ms']:.2f}" for m in measured)
        rate = ", ".join(f"{1e3 / m['cpu_ms']:.0f}" for m in measured)
        ratio = ""
        if peer and label != "pupil-detectors":
            ratio = "; x the peer: " + ", ".join(f"{m['cpu_ms'] / p['cpu_ms']:.2f}"
                                                 for m, p in zip(measured, peer, strict=True))
        report.append(f"  {label:<16} {cpu} ms CPU ({rate} frames/s of CPU){ratio}")
    return {"report": report, "results": runs}


def peer_loop(frames: Path, out: Path) -> str:
    """Pupil Labs' Detector2D over the images of ``frames``: read (grey), detect, write a row."""
    from pupil_detectors import Detector2D

    cv2.setNumThreads(1)  # as eye track
    paths = list_images(str(frames), "frames")
    detector = Detector2D()
    start_wall = start_cpu = 0.0
    with out.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["file", "found", "cx", "cy", "confidence"])
        for index, path in enumerate(paths):
            if index == 1:
                start_wall, start_cpu = time.perf_counter(), time.process_time()
            result = detector.detect(read_image(path, "grey"))
            cx, cy = result["ellipse"]["center"]
            writer.writerow([path, int(result["confidence"] > 0), f"{cx:.3f}", f"{cy:.3f}",
                             f"{result['confidence']:.3f}"])
    count = max(len(paths) - 1, 1)
    wall = (time.perf_counter() - start_wall) / count * 1e3
    cpu = (time.process_time() - start_cpu) / count * 1e3
    return f"{len(paths)} frames; {wall:.2f} ms a frame ({cpu:.2f} ms CPU) after start-up"


if __name__ == "__main__":
    print(peer_loop(Path(sys.argv[1]), Path(sys.argv[2])))
