"""Egomotion figures: end-point drift (% of path), end rotation error (deg) and milliseconds a
frame of paper 10's solver with and without constraint scaling, next to an OpenCV frame-to-frame
peer (FAST with bucketing, forward-backward KLT, stereo KLT, solvePnPRansac then
solvePnPRefineLM), on a real KITTI excerpt and on the simulated routes."""

from __future__ import annotations

import argparse
import ast
import dataclasses
import os
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from appliance.errors import ConfigError
from appliance.estimators.egomotion import features, kitti, robust, solver, twist
from appliance.estimators.egomotion.cli import image_pairs
from appliance.estimators.egomotion.features import FeatureParams
from appliance.estimators.egomotion.odometry import OdometryParams, StereoOdometry
from appliance.estimators.egomotion.parallel import offline_threads
from appliance.estimators.egomotion.rig import StereoRig
from appliance.estimators.egomotion.robust import RansacParams
from appliance.harness.bench import dataset_folder
from drivers.frames import read_image

KITTI = "kitti-06-excerpt"  # the dataset's folder name under --datasets
ROUTES = ("motorway", "road", "lab", "pole")

Pairs = Callable[[], Iterator[tuple[np.ndarray, np.ndarray]]]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--kitti", type=Path, default=None,
                        help=f"KITTI-format folder (calib.txt, poses.txt, image_l, image_r); default "
                             f"<--datasets>/{KITTI}, skipped when neither is given")
    parser.add_argument("--routes", default=",".join(ROUTES),
                        help="simulated routes to run, comma separated ('' for none)")
    parser.add_argument("--frames", type=int, default=0,
                        help="frames of each simulated route (0: the route's own length)")
    parser.add_argument("--seed", type=int, default=0, help="RANSAC seed and simulator seed")
    parser.add_argument("--seeds", default="",
                        help="simulator seeds to run each route with, comma separated (default: "
                             "--seed); the motorway is tuned on 0-1, seeds 2-4 are held out")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="an OdometryParams setting for our methods (not the peer), e.g. "
                             "ransac.gate=False, window.size=5, features.fast_threshold=12")
    parser.add_argument("--live", default="lab,pole,motorway",
                        help="routes rendered at 640x480 through the live estimator, timed per "
                             "pair ('' for none)")
    parser.add_argument("--methods", default="scaled,unscaled,peer",
                        help="methods to run, comma separated: scaled, unscaled (ours with and "
                             "without the 1/distance scaling), peer (OpenCV PnP)")
    parser.add_argument("--diagnose", type=Path, default=None, metavar="DIR",
                        help="write each case's per-frame log (CSV), its trajectory against the "
                             "ground truth and its five worst frames with their inliers drawn (PNG) "
                             "into DIR; skips the peer and the paper's experiment")
    parser.add_argument("--subset-runs", type=int, default=20,
                        help="random computing sets per size in the paper's experiment (0: skip it)")


# The peer's own front end (FAST threshold 12, 4 corners a 48 px bucket, 15 px KLT windows, 4
# pyramid levels, 1 px forward-backward and epipolar checks), spelled out so that tuning our
# FeatureParams defaults does not move the baseline we are measured against.
PEER_FEATURES = FeatureParams(fast_threshold=12, bucket_px=48, per_bucket=4, window_px=15,
                              stereo_window_px=15, levels=4, predicted_levels=2,
                              forward_backward_px=1.0, backward_window_px=0, klt_iterations=30,
                              klt_epsilon_px=0.01, epipolar_px=1.0, min_disparity_px=0.5)


class PnpPeer:
    """The OpenCV frame-to-frame baseline: triangulate bucketed FAST corners of frame t with a
    stereo KLT, track them into the left image of t+1 (forward-backward KLT), solvePnPRansac and
    solvePnPRefineLM on the inliers."""

    def __init__(self, rig: StereoRig, params: FeatureParams | None = None,
                 threshold_px: float = 1.5) -> None:
        self.rig = rig
        self.params = params or PEER_FEATURES
        self.threshold_px = threshold_px
        self.camera = rig.p_left[:, :3]
        self.pose = np.eye(4)
        self._previous: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    def process(self, left: np.ndarray, right: np.ndarray) -> np.ndarray:
        if self._previous is not None:
            self.pose = self.pose @ twist.invert(self._motion(left))
        pixels = features.detect(left, self.params)
        matched, ok = features.stereo_match(left, right, pixels, self.params)
        points = self.rig.triangulate(pixels[ok], matched[ok])
        self._previous = (left, pixels[ok], points)
        return self.pose

    def _motion(self, left: np.ndarray) -> np.ndarray:
        image, pixels, points = self._previous  # type: ignore[misc]  # set by the first frame
        tracked, ok = features.track(image, left, pixels, self.params)
        if ok.sum() < 6:
            return np.eye(4)
        objects, observed = points[ok].astype(np.float64), tracked[ok].astype(np.float64)
        found, rvec, tvec, inliers = cv2.solvePnPRansac(
            objects, observed, self.camera, None, iterationsCount=256,
            reprojectionError=self.threshold_px, confidence=0.999, flags=cv2.SOLVEPNP_ITERATIVE)
        if not found or inliers is None or len(inliers) < 6:
            return np.eye(4)
        index = inliers.ravel()
        rvec, tvec = cv2.solvePnPRefineLM(objects[index], observed[index], self.camera, None, rvec, tvec)
        motion = np.eye(4)
        motion[:3, :3] = cv2.Rodrigues(rvec)[0]
        motion[:3, 3] = tvec.ravel()
        return motion


def with_settings(params: Any, settings: list[str]) -> Any:
    """``params`` (a frozen dataclass) with ``KEY=VALUE`` settings applied; keys may be dotted
    (``ransac.gate=False``, ``window.size=5``), values are Python literals."""
    for setting in settings:
        key, _, text = setting.partition("=")
        path = key.strip().split(".")
        try:
            value = ast.literal_eval(text.strip())
        except (ValueError, SyntaxError) as exc:
            raise ConfigError(f"--set {setting!r}: {text!r} is not a Python literal") from exc
        params = _replace(params, path, value, setting)
    return params


def _replace(params: Any, path: list[str], value: Any, setting: str) -> Any:
    names = {f.name for f in dataclasses.fields(params)}
    if path[0] not in names:
        raise ConfigError(f"--set {setting!r}: {type(params).__name__} has no {path[0]!r} "
                          f"(one of {', '.join(sorted(names))})")
    if len(path) > 1:
        value = _replace(getattr(params, path[0]), path[1:], value, setting)
    return dataclasses.replace(params, **{path[0]: value})


def run_method(name: str, rig: StereoRig, pairs: Pairs, gt: np.ndarray, seed: int,
               settings: list[str] | None = None) -> dict[str, Any]:
    if name == "peer":
        method: Any = PnpPeer(rig)
        step = method.process
    else:
        params = with_settings(OdometryParams(seed=seed, threads=offline_threads()), settings or [])
        odometry = StereoOdometry(rig, dataclasses.replace(params, scaling=name == "scaled"))

        def step(left: np.ndarray, right: np.ndarray) -> np.ndarray:
            return odometry.process(left, right).pose

    poses: list[np.ndarray] = []
    times: list[float] = []
    clocks: list[tuple[float, float]] = []
    reading = 0.0
    frames = iter(pairs())
    try:
        while True:
            started_read = time.thread_time()
            pair = next(frames, None)
            if pair is None:
                break
            if poses:  # the first pair only detects: its reading and work are left out
                reading += time.thread_time() - started_read
            start = time.perf_counter()
            poses.append(step(*pair))
            times.append(time.perf_counter() - start)
            clocks.append((time.perf_counter(), time.process_time()))
    finally:
        if name != "peer":
            odometry.close()  # work still running beside the caller counts in the CPU
    end = (time.perf_counter(), time.process_time())
    pairs_timed = len(poses) - 1
    cpu = (end[1] - clocks[0][1] - reading) / pairs_timed if pairs_timed > 0 else float("nan")
    loop = (end[0] - clocks[0][0]) / pairs_timed if pairs_timed > 0 else float("nan")
    evaluation = kitti.evaluate(np.array(poses), gt)
    return {"end_drift_pct": evaluation.end_drift_pct, "end_rotation_deg": evaluation.end_rotation_deg,
            "end_error_m": evaluation.end_error_m, "path_m": evaluation.path_length_m,
            "segment_translation_pct": evaluation.segment_translation_pct,
            "ms_per_frame": 1000.0 * float(np.mean(times[1:])) if len(times) > 1 else float("nan"),
            "cpu_ms_per_frame": 1000.0 * cpu, "loop_ms_per_frame": 1000.0 * loop,
            "frames": len(poses)}


SUBSET_SIZES = (6, 8, 10, 15, 25)
PAIR_STEP = 5  # every 5th frame pair enters the paper's experiment


def correspondences(rig: StereoRig, pairs: Pairs, seed: int) -> list[tuple[np.ndarray, ...]]:
    """Per frame pair (every PAIR_STEP-th): triangulated points at t and their tracked pixels in
    both images at t+1, restricted to the RANSAC inliers (the pool the subsets are drawn from)."""
    params, rng, pools = FeatureParams(), np.random.default_rng(seed), []
    frames = list(pairs())
    for index in range(0, len(frames) - 1, PAIR_STEP):
        (l0, r0), (l1, r1) = frames[index], frames[index + 1]
        l0, r0, l1, r1 = (features.grey(image) for image in (l0, r0, l1, r1))
        pixels = features.detect(l0, params)
        matched, ok = features.stereo_match(l0, r0, pixels, params)
        pixels, matched = pixels[ok], matched[ok]
        points = rig.triangulate(pixels, matched)
        left, ok_l = features.track(l0, l1, pixels, params)
        right, ok_r = features.track(r0, r1, matched, params)
        ok = ok_l & ok_r & (points[:, 2] > 0)
        estimate = robust.estimate(rig, points[ok], left[ok], right[ok], True, RansacParams(), rng)
        if estimate is None or estimate.inlier_count < max(SUBSET_SIZES) + 10:
            continue
        keep = estimate.inliers
        pools.append((points[ok][keep], left[ok][keep], right[ok][keep]))
    return pools


def paper_experiment(rig: StereoRig, pairs: Pairs, runs: int, seed: int) -> dict[str, dict[int, float]]:
    """Paper 10 section 5: the motion solved from k correspondences (the computing set), mean
    left-image distance (px) between the tracked points and the moved points of the test set
    (all other inliers), averaged over ``runs`` random sets per k and over frame pairs."""
    rng = np.random.default_rng(seed)
    pools = correspondences(rig, pairs, seed)
    errors: dict[str, dict[int, list[float]]] = {"scaled": {}, "unscaled": {}}
    for points, left, right in pools:
        for size in SUBSET_SIZES:
            for _ in range(runs):
                order = rng.permutation(len(points))
                use, test = order[:size], order[size:]
                lines = (solver.observation_lines(rig, 0, left[use]),
                         solver.observation_lines(rig, 1, right[use]))
                for name in errors:
                    solution = solver.solve(points[use], lines, scaling=name == "scaled")
                    moved = twist.transform_points(solution.transform, points[test])
                    error = np.linalg.norm(rig.project(0, moved) - left[test], axis=1)
                    errors[name].setdefault(size, []).append(float(np.nanmean(error)))
    return {name: {size: float(np.mean(v)) for size, v in by_size.items()}
            for name, by_size in errors.items()} | {"pairs": len(pools)}  # type: ignore[dict-item]  # one count beside the error tables


def kitti_case(folder: Path) -> tuple[StereoRig, Pairs, np.ndarray]:
    rig = StereoRig(*kitti.read_calib(folder / "calib.txt"))
    files = image_pairs(folder / "image_l", folder / "image_r")
    gt = kitti.read_poses(folder / "poses.txt")
    files = files[:len(gt)]

    def pairs() -> Iterator[tuple[np.ndarray, np.ndarray]]:
        for left, right in files:
            yield read_image(left, "grey"), read_image(right, "grey")

    return rig, pairs, gt


def simulated_case(route: str, frames: int, seed: int) -> tuple[StereoRig, Pairs, np.ndarray]:
    from simulator.stereo_world import StereoWorld

    world = StereoWorld.for_route(route, seed)
    count = frames or world.frames
    rendered = [world.render_index(i) for i in range(count)]
    gt = np.array([world.camera_pose(i) for i in range(count)])
    return StereoRig.from_calibration(world.calibration), lambda: iter(rendered), gt


def run(args: argparse.Namespace) -> dict[str, Any]:
    cases: dict[str, Callable[[], tuple[StereoRig, Pairs, np.ndarray]]] = {}
    report: list[str] = []
    folder, skipped = dataset_folder(args, "kitti", KITTI, "poses.txt")
    if folder is not None:
        cases[f"kitti:{folder.name}"] = lambda: kitti_case(folder)
    else:
        report.append(skipped)
    seeds = [int(s) for s in args.seeds.split(",") if s.strip()] or [args.seed]
    for route in filter(None, (r.strip() for r in args.routes.split(","))):
        for seed in seeds:
            cases[f"sim:{route}" + (f"#{seed}" if args.seeds else "")] = (
                lambda route=route, seed=seed: simulated_case(route, args.frames, seed))
    results: dict[str, Any] = {}
    threads = with_settings(OdometryParams(threads=offline_threads()), args.set).threads
    report.append(f"ours on {threads} thread(s), the peer on OpenCV's {cv2.getNumThreads()}; load "
                  f"average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores. ms/frame: wall time "
                  f"of a pair's call; loop ms: wall a pair with the images read; cpu ms: the "
                  f"process's CPU a pair, reading left out")
    report.append(f"{'case':<24} {'method':<9} {'drift %':>8} {'rot deg':>8} {'end m':>7} "
                  f"{'path m':>7} {'ms/frame':>9} {'loop ms':>8} {'cpu ms':>7}")
    for case, build in cases.items():
        rig, pairs, gt = build()
        if args.diagnose is not None:
            results[case] = diagnose(case, rig, pairs, gt, args)
            report += results[case]["report"]
            continue
        results[case] = {}
        for method in filter(None, (m.strip() for m in args.methods.split(","))):
            figures = run_method(method, rig, pairs, gt, args.seed, args.set)
            results[case][method] = figures
            report.append(f"{case:<24} {method:<9} {figures['end_drift_pct']:8.3f} "
                          f"{figures['end_rotation_deg']:8.3f} {figures['end_error_m']:7.3f} "
                          f"{figures['path_m']:7.2f} {figures['ms_per_frame']:9.1f} "
                          f"{figures['loop_ms_per_frame']:8.1f} {figures['cpu_ms_per_frame']:7.1f}")
        if args.subset_runs <= 0:
            continue
        experiment = paper_experiment(rig, pairs, args.subset_runs, args.seed)
        results[case]["paper_experiment_px"] = experiment
        for name in ("scaled", "unscaled"):
            report.append(f"{case:<24} paper test-set error, {name:<8} (px) for k = "
                          + ", ".join(f"{k}: {v:.3f}" for k, v in experiment[name].items())
                          + f"  ({experiment['pairs']} frame pairs x {args.subset_runs} sets)")
    report += [] if args.diagnose is not None else _means(results)
    for route in filter(None, (r.strip() for r in args.live.split(","))):
        results[f"live:{route}"] = figures = live_timing(route, args.seed)
        report.append(f"{'live 640x480 ' + route:<24} estimator ms/pair wall mean {figures['wall_ms']:.1f} "
                      f"(p95 {figures['wall_p95_ms']:.1f}), CPU mean {figures['cpu_ms']:.1f} "
                      f"(p95 {figures['cpu_p95_ms']:.1f}) over {figures['pairs']} pairs")
    results["report"] = report
    return results


def diagnose(case: str, rig: StereoRig, pairs: Pairs, gt: np.ndarray, args: argparse.Namespace
             ) -> dict[str, Any]:
    """Per-frame log, trajectory and worst-frame pictures of our method on one case."""
    from appliance.estimators.egomotion.cli import plot_trajectory
    from appliance.harness import egomotion_diagnosis as diagnosis

    odometry = StereoOdometry(rig, with_settings(OdometryParams(seed=args.seed, threads=offline_threads()),
                                                 args.set))
    frames = [(features.grey(left), features.grey(right)) for left, right in pairs()][:len(gt)]
    with odometry:
        steps = [odometry.process(left, right) for left, right in frames]
    logs = diagnosis.frame_logs(rig, frames, steps, gt)
    out = args.diagnose / case.replace(":", "_").replace("#", "_")
    out.mkdir(parents=True, exist_ok=True)
    diagnosis.write_csv(out / "frames.csv", logs)
    poses = np.array([s.pose for s in steps])
    plot_trajectory(out / "trajectory.png", poses, gt)
    evaluation = kitti.evaluate(poses, gt)
    report = [f"{case}: drift {evaluation.end_drift_pct:.3f} % ({evaluation.end_error_m:.3f} m of "
              f"{evaluation.path_length_m:.1f} m), end rotation {evaluation.end_rotation_deg:.3f} deg; "
              f"log {out / 'frames.csv'}"]
    report.append("  means: inliers {:.0f}, spread {:.2f}, far {:.2f}, repeated {:.2f}, off truth {:.3f}"
                  .format(*(np.mean([getattr(log, k) for log in logs[1:]]) for k in
                            ("inliers", "spread", "far_share", "repeated_share", "off_truth_share"))))
    for log in diagnosis.worst(logs):
        diagnosis.draw_inliers(out / f"frame_{log.frame:04d}.png", rig, frames, steps[log.frame], gt,
                               log.frame)
        report.append(f"  frame {log.frame:4d} carries {log.carried_m:+.3f} m, step error "
                      f"{log.translation_error_m:.3f} m ({log.translation_error_pct:.2f} %), "
                      f"{log.inliers} inliers: {diagnosis.cause(log)}")
    return {"end_drift_pct": evaluation.end_drift_pct, "report": report,
            "worst": [dataclasses.asdict(log) for log in diagnosis.worst(logs)]}


LIVE_SIZE = (640, 480)
LIVE_FX = {"motorway": 370.0}  # KITTI's field of view at 640 px; other routes keep their own


def live_timing(route: str, seed: int, count: int = 40) -> dict[str, float]:
    """Wall and CPU time (ms) of the live estimator's step on ``route`` rendered at 640x480."""
    from appliance.clock import RealClock
    from appliance.estimator import EstimatorContext
    from appliance.estimators.egomotion.estimator import Egomotion, EgomotionParams
    from drivers.samples import StereoFrame
    from simulator.stereo_world import StereoWorld

    extra = {"fx": LIVE_FX[route]} if route in LIVE_FX else {}
    world = StereoWorld(route, seed, width=LIVE_SIZE[0], height=LIVE_SIZE[1], **extra)
    pairs = [world.render_index(i) for i in range(min(count, world.frames))]
    estimator = Egomotion(EgomotionParams(), EstimatorContext("ego", None, RealClock(), world.fps))
    wall, cpu = [], []
    for index, (left, right) in enumerate(pairs):
        frame = StereoFrame(left, right, index / world.fps, index + 1, world.calibration, "bench")
        start, start_cpu = time.perf_counter(), time.process_time()
        estimator.step({"stereo": frame}, frame.timestamp)
        wall.append(1000.0 * (time.perf_counter() - start))
        cpu.append(1000.0 * (time.process_time() - start_cpu))
    wall, cpu = wall[1:], cpu[1:]  # the first pair only detects
    return {"wall_ms": float(np.mean(wall)), "wall_p95_ms": float(np.percentile(wall, 95)),
            "cpu_ms": float(np.mean(cpu)), "cpu_p95_ms": float(np.percentile(cpu, 95)),
            "pairs": len(wall)}


def _means(results: dict[str, Any]) -> list[str]:
    """Mean drift and end rotation over the seeds of each route run with several seeds."""
    lines, routes = [], sorted({case.split("#")[0] for case in results if "#" in case})
    for route in routes:
        runs = [results[case] for case in results if case.split("#")[0] == route]
        for method in sorted({m for run in runs for m in run if m in ("scaled", "unscaled", "peer")}):
            drift = [run[method]["end_drift_pct"] for run in runs]
            rotation = [run[method]["end_rotation_deg"] for run in runs]
            lines.append(f"{route + ' mean':<24} {method:<9} {np.mean(drift):8.3f} {np.mean(rotation):8.3f}"
                         f"  (max {max(drift):.3f} %, {max(rotation):.3f} deg over {len(runs)} seeds)")
    return lines
