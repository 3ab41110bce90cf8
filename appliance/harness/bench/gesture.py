"""Gesture figures. First the issue 14 table (``gesture_loso.py``: model version 4 against a 1-NN
DTW peer and MiniRocket, leave-one-subject-out, open set by class pairs, threshold curve, confidence
reliability, ms per trial) and the live estimator's step time; then leave-one-subject-out accuracy
on UTD-MHAD arm trials for the key-frame primitive recogniser (version 2 with its settings chosen
by leave-one-subject-out inside each training fold, each of its switches as an ablation, and
version 1) and a 1-nearest-neighbour DTW peer, an unknown-class check (a class left out of
training), a simulated leave-one-person-out check per switch, recognition time per gesture, the
reconstruction-error table for 1-10 primitives (paper 04 figure 6, four variants), and the
records per second the FASTRAK driver sustains from the emulator.

    fieldsense bench gesture --utd ../shared/datasets/gesture-utd-mhad
    fieldsense bench gesture --utd ... --skip-driver --threshold-rules   # only the unknown-threshold
                                                                          # rules (gesture_threshold.py)
    fieldsense bench gesture --utd ... --skip-driver --novelty-scores    # only the novelty scores
                                                                          # (gesture_novelty.py)

The peer (built here): 1-NN by multi-dimensional DTW (dtaidistance, the ``bench`` extra) on
shoulder-relative elbow and wrist positions of the same trimmed segments.
"""

from __future__ import annotations

import argparse
import re
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from appliance.estimators.gesture.exemplars import ExemplarSettings
from appliance.estimators.gesture.model import (
    V1_PARAMS,
    ModelParams,
    calibrate,
    choose_floor,
    choose_settings,
    cross_validate,
    reject_threshold,
    train_resampled,
    trial_segment,
)
from appliance.estimators.gesture.primitives import class_stats, select_primitives
from appliance.estimators.gesture.segment import Segment, resample
from appliance.estimators.gesture.trials import Trial, read_folder
from appliance.harness.bench import dataset_folder

UTD = "gesture-utd-mhad"  # the dataset's folder name under --datasets
KINECT_FRAME = "-z,x,-y"  # body forward, side, down in Kinect camera axes (mirrored skeleton)
VARIANTS = (("none", False), ("inverse", False), ("none", True), ("inverse", True), ("volume", False))


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--utd", type=Path, default=None,
                        help=f"UTD-MHAD arm trials folder; default <--datasets>/{UTD}")
    parser.add_argument("--primitives", type=int, default=6, help="primitives per class for recognition")
    parser.add_argument("--seconds", type=float, default=3.0, help="length of each driver run (s)")
    parser.add_argument("--skip-driver", action="store_true", help="leave out the driver throughput runs")
    parser.add_argument("--known-loss", type=float, default=ExemplarSettings().known_loss,
                        help="the exemplar model's known_loss in the issue 14 table (an operating point "
                             "of the unknown threshold; default as `gesture train`)")
    parser.add_argument("--sweep", action="store_true",
                        help="also: LOSO accuracy (nearest class) at 2-10 primitives, with and without "
                             "density, and with/without optimisation (paper: density helps recognition)")
    parser.add_argument("--novelty-scores", action="store_true",
                        help="only: novelty scores for unknown compared by held-out open-set AUC on "
                             "UTD-MHAD, leave one subject out (gesture_novelty.py)")
    parser.add_argument("--threshold-rules", action="store_true",
                        help="only: the unknown-threshold rules compared on UTD-MHAD, leave one subject "
                             "out (gesture_threshold.py)")


def run(args: argparse.Namespace) -> dict[str, Any]:
    report: list[str] = []
    out: dict[str, Any] = {"report": report}
    utd, skipped = dataset_folder(args, "utd", UTD, ".")
    if utd is not None:
        segments = _utd_segments(utd)
        if args.threshold_rules:
            return {**out, "utd_threshold_rules": _study(segments, args.known_loss, report)}
        if args.novelty_scores:
            return {**out, "utd_novelty_scores": _study(segments, args.known_loss, report,
                                                                  "gesture_novelty")}
        from appliance.harness.bench.gesture_loso import evaluate

        settings = ExemplarSettings(known_loss=args.known_loss)
        out["utd_exemplars"] = evaluate(segments, utd, KINECT_FRAME, report, settings)
        out["utd"] = _loso(segments, args.primitives, report)
        if args.sweep:
            out["utd_sweep"] = _sweep(segments, report)
        angles = {k: [resample(s.times, s.angles[:, :4], 50) for _, s, _ in v] for k, v in segments.items()}
        out["utd_reconstruction"] = _reconstruction(angles, "UTD-MHAD", report)
    else:
        report.append(f"{skipped}: accuracy and UTD table")
    from simulator.training import simulated_training_set

    out["live_step"] = _live_step(report)
    out["sim_loso"] = _simulated_loso(report)
    simulated = simulated_training_set(persons=3, reps=10)
    out["sim_reconstruction"] = _reconstruction({k: list(v[..., :4]) for k, v in simulated.items()},
                                                "simulated (3 persons x 10 reps x 8 gestures)", report)
    if not args.skip_driver:
        out["driver"] = _driver(args.seconds, report)
    return out


def _study(segments, known_loss: float, report: list[str],
          module: str = "gesture_threshold") -> dict[str, Any]:
    """The study of ``module`` (gesture_threshold: the threshold rules; gesture_novelty: the
    novelty scores) on the UTD segments."""
    import importlib

    study = importlib.import_module(f"appliance.harness.bench.{module}").study

    items = [(label, subject, s) for label, rows in segments.items() for subject, s, _ in rows]
    resampled = np.array([resample(s.times, s.angles, 50) for _, _, s in items])
    return study(resampled, np.array([i[0] for i in items]), np.array([i[1] for i in items]), report,
                 ExemplarSettings(known_loss=known_loss))


# -- recognition ------------------------------------------------------------------------------
def _utd_segments(folder: Path) -> dict[str, list[tuple[int, Segment, Trial]]]:
    params = ModelParams(frame=KINECT_FRAME)
    out: dict[str, list[tuple[int, Segment, Trial]]] = {}
    for label, trials in read_folder(folder).items():
        for trial in trials:
            match = re.match(r"s(\d+)_", Path(trial.path).name)
            subject = int(match.group(1)) if match else 0
            out.setdefault(label, []).append((subject, trial_segment(trial, params), trial))
    return out


def _peer_features(trial: Trial, segment: Segment) -> np.ndarray:
    keep = (trial.times >= segment.start_s) & (trial.times <= segment.end_s)
    p = trial.positions[keep]
    features = np.concatenate([p[:, 2] - p[:, 1], p[:, 3] - p[:, 1]], axis=1)
    return np.ascontiguousarray(features, dtype=np.double)


def _data(segments, subjects: set[int], samples: int = 50) -> tuple[dict, dict]:
    """Resampled (m, samples, 10) features and subject groups of the given subjects."""
    data = {label: np.array([resample(s.times, s.angles, samples) for subj, s, _ in items
                             if subj in subjects]) for label, items in segments.items()}
    groups = {label: [str(subj) for subj, _, _ in items if subj in subjects]
              for label, items in segments.items()}
    return data, groups


# (key, description, params replacements, settings grid searched by inner LOSO)
ABLATIONS = (
    ("defaults", "v2 defaults (angles+positions, shrink 0.3), aligned, dense", {}, ()),
    ("no_align", "no time alignment (linear t), dense", {"align": False}, ()),
    ("angles", "angle features only, aligned, dense", {"features": "angles"}, ()),
    ("positions", "position features only, aligned, dense", {"features": "positions"}, ()),
    ("floor", "floor 4 instead of shrinkage, aligned, dense", {"shrink": 0.0, "floor_deg": 4.0}, ()),
)


def _fold_models(data, groups, primitives: int) -> tuple[dict[str, Any], list]:
    """Every model of one outer fold, each trained and calibrated on the training subjects only,
    and the inner left-out distances of the chosen settings."""
    base = ModelParams(frame=KINECT_FRAME, primitives=primitives)
    v1 = replace(base, **V1_PARAMS)
    models = {"v1": train_resampled(data, replace(v1, floor_deg=choose_floor(data, groups, v1)))}
    chosen, held = choose_settings(data, groups, base)  # features and shrinkage by inner LOSO
    models["ours"] = calibrate(train_resampled(data, chosen), held)
    at_primitives = replace(chosen, at="primitives")
    models["primitives"] = calibrate(train_resampled(data, at_primitives),
                                     cross_validate(data, groups, at_primitives))
    for key, _, change, _ in ABLATIONS:
        models[key] = train_resampled(data, replace(base, **change), select=False)
    return models, held


def _loso(segments, primitives: int, report: list[str]) -> dict[str, Any]:
    from dtaidistance import dtw_ndim

    subjects = sorted({subj for items in segments.values() for subj, _, _ in items})
    keys = ("ours", "primitives", "v1", *(k for k, *_ in ABLATIONS))
    right = {k: [0, 0] for k in (*keys, "peer")}  # [with rejection, nearest]
    unknown = {k: 0 for k in keys}
    times = {"ours": [], "primitives": [], "peer": []}
    chosen, confidences, novel = [], [], [0, 0]
    quantiles = (0.9, 0.95, 0.99)
    rejected = {"known": np.zeros(len(quantiles)), "novel": np.zeros(len(quantiles)), "novel_n": 0}
    labels = sorted(segments)
    for fold, held in enumerate(subjects):
        data, groups = _data(segments, set(subjects) - {held})
        models, held_ours = _fold_models(data, groups, primitives)
        p = models["ours"].params
        limits = np.array([reject_threshold(held_ours, q) for q in quantiles])
        for left_out in labels[fold::len(subjects)]:  # each class left out of training once
            known = [k for k in labels if k != left_out]
            inner = cross_validate({k: data[k] for k in known}, {k: groups[k] for k in known}, p)
            model = calibrate(train_resampled({k: data[k] for k in known}, p, select=False), inner)
            results = [model.classify_segment(s) for subj, s, _ in segments[left_out] if subj == held]
            novel[0] += sum(r.label == "unknown" for r in results)
            novel[1] += len(results)
            own_limits = np.array([reject_threshold(inner, q) for q in quantiles])
            rejected["novel"] += [sum(r.distance > lim for r in results) for lim in own_limits]
            rejected["novel_n"] += len(results)
        chosen.append(f"{p.features}/shrink {p.shrink:g}/T {p.temperature:.2g}")
        library = [(label, _peer_features(t, s)) for label, items in segments.items()
                   for subj, s, t in items if subj != held]
        for label, items in segments.items():
            for subj, segment, trial in items:
                if subj != held:
                    continue
                for key in keys:
                    t0 = time.perf_counter()
                    result = models[key].classify_segment(segment)
                    if key in times:
                        times[key].append(time.perf_counter() - t0)
                    unknown[key] += result.label == "unknown"
                    right[key][0] += result.label == label
                    right[key][1] += _nearest(result) == label
                    if key == "ours":
                        confidences.append((result.confidence, _nearest(result) == label))
                        rejected["known"] += result.distance > limits
                t0 = time.perf_counter()
                query = _peer_features(trial, segment)
                peer = min(library, key=lambda item: dtw_ndim.distance(query, item[1], use_c=True))[0]
                times["peer"].append(time.perf_counter() - t0)
                right["peer"][0] += peer == label
                right["peer"][1] += peer == label
    n = sum(1 for items in segments.values() for _ in items)
    acc = {k: right[k][0] / n for k in right}
    nearest = {k: right[k][1] / n for k in right}
    ms = {k: 1e3 * float(np.mean(v)) for k, v in times.items()}
    conf = np.array(confidences)
    report += [
        f"UTD-MHAD leave-one-subject-out, {len(segments)} classes, subjects {subjects}, {n} trials "
        "(accuracy with unknown counted wrong / nearest class):",
        f"  ours: DTW-aligned, every t sample, features+shrinkage by inner LOSO {chosen}, calibrated "
        f"unknown: {acc['ours']:.3f} ({unknown['ours']} unknown) / {nearest['ours']:.3f}",
        f"  ours at the {primitives} primitives only (same settings): {acc['primitives']:.3f} "
        f"({unknown['primitives']} unknown) / {nearest['primitives']:.3f}",
        *(f"  ablation, {desc}: {nearest[key]:.3f}" for key, desc, _, _ in ABLATIONS),
        f"  version 1 (paper: angles, linear t, {primitives} primitives, floor by inner LOSO): "
        f"{acc['v1']:.3f} ({unknown['v1']} unknown) / {nearest['v1']:.3f}",
        f"  peer 1-NN DTW (shoulder-relative elbow+wrist): {acc['peer']:.3f}",
        f"  unknown check: a class left out of training (each once) comes out unknown in {novel[0]} "
        f"of {novel[1]} of its test trials; known classes in {unknown['ours']} of {n}",
        "  unknown threshold at other quantiles of the inner left-out own-class distances: "
        + ", ".join(f"q {q:g}: known {int(k)}/{n}, novel {int(v)}/{rejected['novel_n']}"
                    for q, k, v in zip(quantiles, rejected["known"], rejected["novel"], strict=True)),
        f"  confidence (ours): mean {conf[:, 0].mean():.2f} over all (nearest-class accuracy "
        f"{conf[:, 1].mean():.3f}), {conf[conf[:, 1] == 1, 0].mean():.2f} when right, "
        f"{conf[conf[:, 1] == 0, 0].mean() if (conf[:, 1] == 0).any() else float('nan'):.2f} when wrong",
        f"  recognition time per gesture: ours {ms['ours']:.2f} ms, at primitives {ms['primitives']:.2f} ms, "
        f"peer {ms['peer']:.2f} ms (mean, this machine)",
    ]
    return {"accuracy": acc, "nearest": nearest, "unknown": unknown, "trials": n, "chosen": chosen,
            "novel_unknown": novel,
            "ms": ms}


def _sweep(segments, report: list[str]) -> dict[str, list[float]]:
    """Nearest-class LOSO accuracy at the primitives by their count and selection variant
    (default settings: aligned, angles+positions, shrinkage 0.3)."""
    subjects = sorted({subj for items in segments.values() for subj, _, _ in items})
    counts = (2, 4, 6, 8, 10)
    table: dict[str, list[float]] = {}
    for density, optimise in (("none", False), ("inverse", False), ("none", True), ("inverse", True)):
        row = []
        for count in counts:
            right = total = 0
            for held in subjects:
                data, _ = _data(segments, set(subjects) - {held})
                params = ModelParams(frame=KINECT_FRAME, primitives=count, at="primitives",
                                     density=density, optimise=optimise)
                model = train_resampled(data, params)
                for label, items in segments.items():
                    for subj, segment, _ in items:
                        if subj == held:
                            right += _nearest(model.classify_segment(segment)) == label
                            total += 1
            row.append(right / total)
        table[f"{density}{'+opt' if optimise else ''}"] = row
    report.append("UTD-MHAD LOSO accuracy (nearest class) by number of primitives and selection:")
    report.append("  primitives      " + "".join(f"{k:>7d}" for k in counts))
    for key, row in table.items():
        report.append(f"  {key:<15s} " + "".join(f"{a:7.3f}" for a in row))
    return table


def _simulated_loso(report: list[str], persons: int = 4, reps: int = 3,
                    powers: tuple[float, ...] = (1.5, 3.0)) -> dict[str, list[float]]:
    """Leave-one-person-out nearest-class accuracy on the simulated performer, version 1 against
    version 2 defaults and each of version 2's switches, as recorded and on copies of each test
    gesture with a slow-start speed profile (sampled at t^power: a person with another rhythm)."""
    from simulator.training import simulated_instances

    sets = [simulated_instances(p, reps, seed=1) for p in range(persons)]
    variants = {"v1": {**V1_PARAMS, "floor_deg": 4.0}, "v2": {}, "v2 no align": {"align": False},
                "v2 angles": {"features": "angles"}, "v2 at primitives": {"at": "primitives"}}
    scores: dict[str, list[float]] = {}
    for name, change in variants.items():
        right = np.zeros(1 + len(powers))
        total = 0
        for held in range(persons):
            train = {g: np.concatenate([s[g] for k, s in enumerate(sets) if k != held]) for g in sets[0]}
            model = train_resampled(train, replace(ModelParams(), **change))
            for g, xs in sets[held].items():
                for x in xs:
                    versions = [x, *(_speed_warp(x, p) for p in powers)]
                    right += [_nearest(model.classify(v)) == g for v in versions]
                    total += 1
        scores[name] = list(right / total)
    columns = " / ".join(["as recorded", *(f"t^{p:g}" for p in powers)])
    report.append(f"simulated performer, leave-one-person-out ({persons} persons x {reps} reps x 8 "
                  f"gestures), nearest class, {columns}:")
    report += [f"  {name:<18s} " + " / ".join(f"{a:.3f}" for a in row) for name, row in scores.items()]
    return scores


def _live_step(report: list[str], repeats: int = 3) -> dict[str, float]:
    """The live estimator (built-in model) fed one 30 Hz tracker cycle per step by the simulated
    performer making all eight gestures: step time per cycle, and at the cycles a gesture ends."""
    from appliance.clock import RealClock
    from appliance.estimator import EstimatorContext
    from appliance.estimators.gesture import PAPER_GESTURES
    from appliance.estimators.gesture.estimator import GestureEstimator, GestureParams
    from drivers.samples import TrackerBatch, TrackerRecord
    from simulator.performer import Performer, Person

    steps, ends, recognised = [], [], 0
    for k in range(repeats):
        estimator = GestureEstimator(GestureParams(), EstimatorContext("gesture", None, RealClock(), 30.0))
        take = Performer(Person.random(20 + k, 0)).take(list(PAPER_GESTURES))
        for i, t in enumerate(take.times):
            records = tuple(TrackerRecord(s + 1, tuple(take.positions[i, s]), 1000.0 + float(t),
                                          tuple(take.quaternions[i, s])) for s in range(4))
            batch = TrackerBatch(records, timestamp=1000.0 + float(t), sequence=i + 1)
            before = estimator._count
            t0, c0 = time.perf_counter(), time.thread_time()
            result = estimator.step({"tracker": batch}, 0.0)
            elapsed = (time.perf_counter() - t0, time.thread_time() - c0)
            (ends if estimator._count > before else steps).append(elapsed)
            if estimator._count > before:
                label = estimator.labels[result.values["gesture"]]
                recognised += label == PAPER_GESTURES[estimator._count - 1]
    plain, ending = 1e3 * np.array(steps), 1e3 * np.array(ends)  # ms, columns wall and CPU
    ms = {"mean": float(plain[:, 0].mean()), "cpu_mean": float(plain[:, 1].mean()),
          "p99": float(np.percentile(plain[:, 0], 99)), "cpu_p99": float(np.percentile(plain[:, 1], 99)),
          "end_mean": float(ending[:, 0].mean()), "end_cpu_mean": float(ending[:, 1].mean()),
          "end_max": float(ending[:, 0].max())}
    report.append(
        f"live gesture estimator, built-in model, one 30 Hz tracker cycle per step, simulated performer "
        f"({len(steps)} steps), wall (CPU) ms: mean {ms['mean']:.3f} ({ms['cpu_mean']:.3f}), p99 "
        f"{ms['p99']:.3f} ({ms['cpu_p99']:.3f}); the {len(ends)} steps where a gesture ends and is "
        f"classified: mean {ms['end_mean']:.2f} ({ms['end_cpu_mean']:.2f}), max {ms['end_max']:.2f}; "
        f"{recognised} of {len(ends)} recognised")
    return ms


def _speed_warp(trajectory: np.ndarray, power: float) -> np.ndarray:
    from scipy.interpolate import CubicSpline

    grid = np.linspace(0.0, 1.0, len(trajectory))
    return CubicSpline(grid, trajectory, axis=0)(grid**power)


def _nearest(result) -> str:
    return min(result.distances, key=result.distances.get)


# -- reconstruction (figure 6) ----------------------------------------------------------------
def _reconstruction(data: dict[str, list[np.ndarray]], name: str,
                    report: list[str]) -> dict[str, list[float]]:
    table: dict[str, list[float]] = {}
    for density, optimise in VARIANTS:
        per_class = [select_primitives(class_stats(np.array(v)), 10, density=density,
                                       optimise=optimise).errors for v in data.values()]
        table[f"{density}{'+opt' if optimise else ''}"] = list(np.mean(per_class, axis=0))
    report.append(f"reconstruction error, {name}: mean over classes of sum_t sum_i delta^2 / n (deg^2)")
    report.append("  primitives      " + "".join(f"{k:>9d}" for k in range(1, 11)))
    for key, errors in table.items():
        report.append(f"  {key:<15s} " + "".join(f"{e:9.1f}" for e in errors))
    return table


# -- driver throughput ------------------------------------------------------------------------
def _driver(seconds: float, report: list[str]) -> dict[str, float]:
    import tempfile

    from drivers import open_device
    from drivers.base import Supervision
    from drivers.fastrak_protocol import OutputList
    from simulator.fastrak import FastrakEmulator
    from simulator.tracker import performer_source

    source = performer_source(0, 0, cycles=1)
    results: dict[str, float] = {}
    report.append("FASTRAK driver from the emulator on a pty, 4 stations, position + quaternion + CR LF:")
    for fmt in ("binary", "ascii"):
        length = OutputList((2, 11, 1)).length(fmt)
        wire = 115200 / 10 / length
        for rate, baud in ((120.0, 115200), (0.0, 115200), (0.0, 0)):
            with tempfile.TemporaryDirectory() as folder:
                emulator = FastrakEmulator(source, link=f"{folder}/tty", rate_hz=rate,
                                           baud=baud or 100_000_000).start()
                try:
                    with open_device(f"fastrak://{emulator.path}?format={fmt}",
                                     supervision=Supervision(reconnect_after_s=0)) as tracker:
                        tracker.read(timeout=5.0)
                        tracker.sample_for("bench")
                        t0, count, sent0 = time.perf_counter(), 0, emulator.records_sent
                        while time.perf_counter() - t0 < seconds:
                            time.sleep(0.05)
                            batch = tracker.sample_for("bench")
                            count += len(batch.records) if batch else 0
                        elapsed = time.perf_counter() - t0
                        sent = emulator.records_sent - sent0
                        sent_check = tracker.framer.stats
                finally:
                    emulator.close()
            key = f"{fmt}_{'120hz' if rate else 'saturated' if baud else 'unpaced'}"
            results[key] = count / elapsed
            label = ("at 115200 baud, 120 records/s offered" if rate else
                     f"at 115200 baud, wire saturated (max {wire:.0f}/s)" if baud else
                     "no wire limit (pty speed)")
            report.append(f"  {fmt:6s} {length} B/record {label}: {count / elapsed:.1f} records/s received "
                          f"of {sent / elapsed:.1f}/s sent, {sent_check.skipped_bytes} bytes skipped")
    return results
