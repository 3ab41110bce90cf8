"""Gesture figures, on every real set given and on the simulator.

Default run: leave-one-subject-out over UTD-MHAD (subjects 1-4) and MSR Action3D (the odd
subjects) in one loop (``gesture_figures``): each subject in turn is held out and its set's model
is trained on that set's other subjects exactly as ``gesture train`` does at its defaults
(settings, temperature and the conformal ``unknown`` threshold all from leave-one-subject-out
inside the training subjects); the held-out subject's trials are scored. Per subject: accuracy
with ``unknown`` counted wrong, nearest class, the achieved false-rejection rate against the
target, the open set (UTD-MHAD: knock and draw_x left out of training; MSR Action3D: the non-arm
actions in ``other/``), and the peers (1-NN DTW on raw positions, MiniRocket + ridge from sktime)
on the same folds. Then ms per trial through ``fieldsense gesture recognize``, the live estimator's
step time, and the FASTRAK driver's record rate from the emulator.

    fieldsense bench gesture --utd DIR --msr DIR [--false-reject RATE] [--skip-driver]
    fieldsense bench gesture --utd DIR --msr DIR --stream     # the continuous-stream score
    fieldsense bench gesture --utd DIR --msr DIR --stream --offline   # every subject, no emulator
    fieldsense bench gesture --utd DIR --msr DIR --alternatives   # each alternative to the defaults
    fieldsense bench gesture --reconstruction                 # paper 04 figure 6 on both sets
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from appliance.estimators.gesture.exemplars import POSITIONS, ExemplarSettings, fit_exemplars
from appliance.estimators.gesture.primitives import class_stats, select_primitives
from appliance.harness.bench import dataset_folder
from appliance.harness.gesture_training import KINECT_FRAME, NON_ARM, load_set, open_set_counts, recognise
from appliance.progress import show as show_progress

UTD, MSR = "gesture-utd-mhad", "gesture-msr-action3d"  # folder names under --datasets
VARIANTS = (("none", False), ("inverse", False), ("none", True), ("inverse", True), ("volume", False))


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--utd", type=Path, default=None,
                        help=f"UTD-MHAD folder; default <--datasets>/{UTD}")
    parser.add_argument("--msr", type=Path, default=None,
                        help=f"MSR Action3D folder; default <--datasets>/{MSR}")
    parser.add_argument("--false-reject", type=float, default=ExemplarSettings().false_reject,
                        metavar="RATE", help="target false-rejection rate the models are trained at "
                                             "(default as `gesture train`)")
    parser.add_argument("--seconds", type=float, default=3.0, help="length of each driver run (s)")
    parser.add_argument("--skip-driver", action="store_true", help="leave out the driver throughput runs")
    parser.add_argument("--stream", action="store_true",
                        help="only: splice held-out trials and non-gesture motions into one 120 Hz "
                             "FASTRAK emulator stream and score the live estimator's detections")
    parser.add_argument("--offline", action="store_true",
                        help="with --stream: hold out every subject in turn and step the splices "
                             "straight into the estimator (no emulator, no real time)")
    parser.add_argument("--alternatives", action="store_true",
                        help="only: leave-one-subject-out of each alternative to the defaults "
                             "(appliance/harness/gesture_alternatives.py) beside the defaults")
    parser.add_argument("--reconstruction", action="store_true",
                        help="only: reconstruction error by number of primitives (paper 04 figure 6)")


def run(args: argparse.Namespace) -> dict[str, Any]:
    report: list[str] = []
    out: dict[str, Any] = {"report": report}
    sets = {}
    for option, name, label in (("utd", UTD, "UTD-MHAD"), ("msr", MSR, "MSR Action3D")):
        folder, skipped = dataset_folder(args, option, name, ".")
        if folder is None:
            report.append(skipped)
        else:
            sets[label] = (folder, load_set(folder))
    if args.stream:
        from appliance.harness.gesture_stream import stream_figures

        return {**out, "stream": stream_figures(sets, args.false_reject, report, args.offline)}
    if args.alternatives:
        from appliance.harness.gesture_alternatives import alternative_figures

        chosen = {name: items for name, (_, items) in sets.items()}
        return {**out, "alternatives": alternative_figures(chosen, args.false_reject, report)}
    if args.reconstruction:
        return {**out, "reconstruction": _reconstruction(sets, report)}
    settings = ExemplarSettings(false_reject=args.false_reject)
    out["loso"] = {}
    for name, (folder, items) in sets.items():
        out["loso"][name] = gesture_figures(name, items, settings)
        out["loso"][name]["process"] = _recognize_process(folder, items, settings)
        show_progress("")
        _report_set(name, out["loso"][name], settings.false_reject, report)
    if out["loso"]:
        out["pooled"] = _pooled(out["loso"], settings.false_reject, report)
    out["live_step"] = _live_step(report)
    if not args.skip_driver:
        out["driver"] = _driver(args.seconds, report)
    return out


# -- leave one subject out ----------------------------------------------------------------------
def gesture_figures(name: str, items: list[dict[str, Any]], settings: ExemplarSettings) -> dict[str, Any]:
    """Per held-out subject: ours (closed set, false rejection, open set), DTW and MiniRocket."""
    known = [i for i in items if i["label"] != NON_ARM]
    novel = [i for i in items if i["label"] == NON_ARM]
    x = np.array([i["x"] for i in known])
    labels = np.array([i["label"] for i in known])
    subjects = np.array([i["subject"] for i in known])
    body = np.array([i.get("body", 0.0) for i in known])  # 0: no torso position
    peer = _dtw_matrix([i["raw"] for i in known])
    per_subject = {}
    for held in sorted(set(subjects.tolist())):
        show_progress(f"gesture LOSO {name}: subject {held} held out")
        train, test = subjects != held, subjects == held
        row: dict[str, Any] = {"trials": int(test.sum())}
        exemplars, _ = fit_exemplars(x[train], labels[train].tolist(), [str(s) for s in subjects[train]],
                                     settings, body=body[train])
        results = [recognise(exemplars, v, b) for v, b in zip(x[test], body[test], strict=True)]
        row["right"] = sum(r.label == g for r, g in zip(results, labels[test], strict=True))
        row["nearest"] = sum(min(r.distances, key=r.distances.get) == g
                             for r, g in zip(results, labels[test], strict=True))
        row["rejected"] = sum(r.label == "unknown" for r in results)
        row["threshold"] = exemplars.threshold
        s = exemplars.settings
        row["chosen"] = f"v {s.velocity:g}/w {s.window}/t {s.tangent:g}/c {s.contrast:g}"
        others = [(i["x"], i.get("body", 0.0)) for i in novel if i["subject"] == held]
        if others:
            row["novel"] = len(others)
            row["novel_rejected"] = sum(recognise(exemplars, v, b).label == "unknown" for v, b in others)
        if name == "UTD-MHAD":
            row.update(open_set_counts(x, labels, subjects, body, train, test, settings))
        nearest = labels[train][peer[np.ix_(test, train)].argmin(axis=1)]
        row["dtw_right"] = int(np.sum(nearest == labels[test]))
        row["minirocket_right"] = _minirocket(x[..., POSITIONS], labels, train, test)
        per_subject[held] = row
    return {"subjects": per_subject}


def _dtw_matrix(series: list[np.ndarray]) -> np.ndarray:
    from dtaidistance import dtw_ndim

    return np.asarray(dtw_ndim.distance_matrix(series, use_c=True), float)


def _minirocket(positions: np.ndarray, labels: np.ndarray, train: np.ndarray, test: np.ndarray) -> int | None:
    """Held-out trials MiniRocket + ridge gets right (None without sktime, the bench extra)."""
    try:
        from sklearn.linear_model import RidgeClassifierCV
        from sklearn.preprocessing import StandardScaler
        from sktime.transformations.panel.rocket import MiniRocketMultivariate
    except ImportError:
        return None
    series = np.transpose(positions, (0, 2, 1))  # (n, channels, time)
    rocket, scaler = MiniRocketMultivariate(random_state=0), StandardScaler()
    ridge = RidgeClassifierCV(alphas=np.logspace(-3, 3, 10))
    ridge.fit(scaler.fit_transform(np.asarray(rocket.fit_transform(series[train]))), labels[train])
    guess = ridge.predict(scaler.transform(np.asarray(rocket.transform(series[test]))))
    return int(np.sum(guess == labels[test]))


def _recognize_process(folder: Path, items: list[dict[str, Any]],
                       settings: ExemplarSettings) -> dict[str, float]:
    """ms per trial of ``fieldsense gesture recognize`` with a model ``gesture train`` wrote from
    the same folder (a speed figure only), start-up excluded: (all files - one file) / (n - 1)."""
    files = [i["path"] for i in items if i["label"] != NON_ARM]
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[3])}
    cli = [sys.executable, "-m", "appliance.cli", "gesture"]
    with tempfile.TemporaryDirectory() as tmp:
        model = f"{tmp}/model.json"
        train = Path(tmp) / "train"
        train.mkdir()
        for label in {i["label"] for i in items if i["label"] != NON_ARM}:
            (train / label).symlink_to(folder / label)
        show_progress("gesture: timing `gesture recognize`")
        subprocess.run([*cli, "train", str(train), "--out", model, f"--frame={KINECT_FRAME}",
                        f"--false-reject={settings.false_reject}"], env=env, check=True, capture_output=True)
        runs = {}
        for key, chosen in (("one", files[:1]), ("all", files)):
            before = resource.getrusage(resource.RUSAGE_CHILDREN)
            t0 = time.perf_counter()
            subprocess.run([*cli, "recognize", "--model", model, *chosen], env=env, check=True,
                           capture_output=True)
            after = resource.getrusage(resource.RUSAGE_CHILDREN)
            runs[key] = (time.perf_counter() - t0, (after.ru_utime + after.ru_stime)
                         - (before.ru_utime + before.ru_stime))
    n = len(files) - 1
    return {"ms": 1e3 * (runs["all"][0] - runs["one"][0]) / n,
            "cpu_ms": 1e3 * (runs["all"][1] - runs["one"][1]) / n, "startup_s": runs["one"][0]}


def _share(a: int, b: int) -> str:
    return f"{a / b:.3f} ({a}/{b})" if b else "-"


def _pooled(loso: dict[str, Any], target: float, report: list[str]) -> dict[str, float]:
    """The one figure over every held-out subject of every set (what design choices compare)."""
    rows = [r for figures in loso.values() for r in figures["subjects"].values()]
    n = sum(r["trials"] for r in rows)
    pooled = {"subjects": len(rows), "trials": n,
              **{key: sum(r[field] for r in rows) / n for key, field in
                 (("accuracy", "right"), ("nearest", "nearest"), ("false_reject", "rejected"))}}
    report.append(f"pooled over the {len(rows)} held-out subjects of {', '.join(loso)} ({n} known trials): "
                  f"accuracy with unknown wrong {pooled['accuracy']:.3f}, nearest class "
                  f"{pooled['nearest']:.3f}, false rejection {pooled['false_reject']:.3f} against the "
                  f"target {target:g}")
    return pooled


def _threshold(row: dict[str, Any]) -> str:
    return f"th {row['threshold']:.2f}" if "threshold" in row else ""


def _report_set(name: str, figures: dict[str, Any], target: float, report: list[str]) -> None:
    rows = figures["subjects"]
    total = {k: sum(r.get(k) or 0 for r in rows.values()) for k in next(iter(rows.values()))
             if k not in ("chosen", "threshold")}
    rocket = all(r["minirocket_right"] is not None for r in rows.values())
    utd = "open_novel" in total
    report += [f"{name}, leave-one-subject-out (each subject held out; its set's model trained on the "
               f"others at `gesture train` defaults, false_reject target {target:g}):",
               "  | subject | trials | accuracy, unknown wrong | nearest class | false rejection | "
               + ("open set: known acc / knock+draw_x unknown" if utd else "non-arm actions unknown")
               + " | DTW 1-NN | MiniRocket | chosen |", "  |---|---|---|---|---|---|---|---|---|"]
    for subject, r in [*rows.items(), ("all", total)]:
        n = r["trials"]
        if utd:
            open_cell = (f"{_share(r['open_known_right'], r['open_known'])} / "
                         f"{_share(r['open_novel_rejected'], r['open_novel'])}")
        else:
            open_cell = _share(r.get("novel_rejected", 0), r.get("novel", 0))
        report.append(f"  | {subject} | {n} | {_share(r['right'], n)} | {_share(r['nearest'], n)} | "
                      f"{_share(r['rejected'], n)} | {open_cell} | {_share(r['dtw_right'], n)} | "
                      f"{_share(r['minirocket_right'], n) if rocket else 'no sktime'} | "
                      f"{r.get('chosen', '')} {_threshold(r)} |")
    p = figures["process"]
    report.append(f"  `gesture recognize`: {p['ms']:.2f} ms a trial wall ({p['cpu_ms']:.2f} CPU), start-up "
                  f"{p['startup_s']:.2f} s excluded")


# -- live step ------------------------------------------------------------------------------------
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


# -- reconstruction (paper 04 figure 6) -------------------------------------------------------------
def _reconstruction(sets: dict[str, tuple[Path, list[dict[str, Any]]]], report: list[str]) -> dict[str, Any]:
    from appliance.harness.gesture_training import simulated_training_set

    data = {name: _by_label(items) for name, (_, items) in sets.items()}
    data["simulated (3 persons x 10 reps x 8 gestures)"] = {
        k: list(v[..., :4]) for k, v in simulated_training_set(persons=3, reps=10).items()}
    out: dict[str, Any] = {}
    for name, classes in data.items():
        table: dict[str, list[float]] = {}
        for density, optimise in VARIANTS:
            per_class = [select_primitives(class_stats(np.array(v)), 10, density=density,
                                           optimise=optimise).errors for v in classes.values()]
            table[f"{density}{'+opt' if optimise else ''}"] = list(np.mean(per_class, axis=0))
        report.append(f"reconstruction error, {name}: mean over classes of sum_t sum_i delta^2 / n (deg^2)")
        report.append("  primitives      " + "".join(f"{k:>9d}" for k in range(1, 11)))
        report += [f"  {key:<15s} " + "".join(f"{e:9.1f}" for e in errors) for key, errors in table.items()]
        out[name] = table
    return out


def _by_label(items: list[dict[str, Any]]) -> dict[str, list[np.ndarray]]:
    out: dict[str, list[np.ndarray]] = {}
    for i in items:
        if i["label"] != NON_ARM:
            out.setdefault(i["label"], []).append(i["x"][:, :4])
    return out


# -- driver throughput ----------------------------------------------------------------------------
def _driver(seconds: float, report: list[str]) -> dict[str, float]:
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
                        skipped = tracker.framer.stats.skipped_bytes
                finally:
                    emulator.close()
            key = f"{fmt}_{'120hz' if rate else 'saturated' if baud else 'unpaced'}"
            results[key] = count / elapsed
            label = ("at 115200 baud, 120 records/s offered" if rate else
                     f"at 115200 baud, wire saturated (max {wire:.0f}/s)" if baud else
                     "no wire limit (pty speed)")
            report.append(f"  {fmt:6s} {length} B/record {label}: {count / elapsed:.1f} records/s received "
                          f"of {sent / elapsed:.1f}/s sent, {skipped} bytes skipped")
    return results
