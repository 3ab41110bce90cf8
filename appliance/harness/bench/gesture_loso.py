"""The gesture headline table: model version 4 (nearest exemplars by DTW, ``exemplars.py``) against
its peers on UTD-MHAD, leave-one-subject-out, in one run.

* Closed set: every outer fold trains on three subjects; the settings, temperature and threshold
  come from leave-one-subject-out inside those three (``fit_exemplars``); the fourth is tested.
* Open set: in every outer fold each of the 45 class pairs is left out of training in turn (the
  whole fit, threshold included, on the other eight classes of the three training subjects); the
  held-out subject's trials of the eight are scored (``unknown`` counted wrong) and those of the
  pair should come out ``unknown``. The threshold curve scales the learned threshold; the open-set
  AUC (``open_set_auc``) is the separation of the score itself, free of the threshold: the chance
  that a left-out pair's trial scores above a correctly recognised known one, pooled over the folds
  (each score over its fold's learned threshold) and per held-out subject.
* Confidence reliability: accuracy per confidence band of the closed-set recognitions.
* Peers: 1-NN DTW on the raw shoulder-relative elbow and wrist positions of the same trimmed
  segments (dtaidistance; its ``unknown``: the same rule on its raw distances, inside the same
  folds), and MiniRocket (sktime, the ``bench`` extra) with a ridge classifier on the elbow and
  wrist positions in % of arm length resampled to 50 samples (closed set only: no rejection).
* Speed: ms per trial inside this process (the decision on a resampled gesture) and for the whole
  ``fieldsense gesture recognize`` process over all trials, start-up excluded (the run on one file
  subtracted), wall and CPU.
"""

from __future__ import annotations

import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from appliance.estimators.gesture.exemplars import (
    POSITIONS,
    ExemplarSettings,
    LeftOut,
    fit_exemplars,
    known_threshold,
    left_out,
)
from appliance.estimators.gesture.model import decide
from appliance.estimators.gesture.segment import resample
from appliance.progress import show as show_progress

SCALES = (0.6, 0.7, 0.8, 0.9, 1.0, 1.1, 1.25, 1.5, float("inf"))
BANDS = ((0.0, 0.5), (0.5, 0.7), (0.7, 0.9), (0.9, 1.01))


def evaluate(segments: dict, folder: Path, frame: str, report: list[str],
             settings: ExemplarSettings | None = None) -> dict[str, Any]:
    """``segments``: {label: [(subject, Segment, Trial)]} -> the table's figures (``settings``: the
    fixed exemplar settings, e.g. ``known_loss``; default ``ExemplarSettings()``)."""
    items = [(label, subj, s, t) for label, rows in segments.items() for subj, s, t in rows]
    labels = np.array([i[0] for i in items])
    subjects = np.array([i[1] for i in items])
    resampled = np.array([resample(s.times, s.angles, 50) for _, _, s, _ in items])
    out: dict[str, Any] = {"trials": len(items)}
    settings = settings or ExemplarSettings()
    ours = _ours(resampled, labels, subjects, settings)
    peer = _dtw_peer([_raw_positions(t, s) for _, _, s, t in items], labels, subjects)
    rocket = _minirocket(resampled[..., POSITIONS], labels, subjects)
    process = _recognize_process(folder, frame, [str(t.path) for _, _, _, t in items], settings)
    out.update(ours=ours, peer=peer, minirocket=rocket, process=process)
    show_progress("")
    _report(out, report)
    return out


# -- ours ---------------------------------------------------------------------------------------
def _ours(resampled: np.ndarray, labels: np.ndarray, subjects: np.ndarray,
          settings: ExemplarSettings) -> dict[str, Any]:
    right, nearest, times, cpu, confidences, chosen = 0, 0, [], [], [], []
    closed: list[tuple[float, bool]] = []  # (score / threshold, nearest right) per held-out trial
    open_rows: list[tuple[bool, float, bool, int]] = []  # (novel, score / threshold, right, subject)
    open_labels: list[str] = []  # the true label of each open-set row
    for held in sorted(set(subjects.tolist())):
        show_progress(f"gesture LOSO: held-out subject {held}")
        train, test = subjects != held, subjects == held
        exemplars, _ = _fit(resampled[train], labels[train], subjects[train], settings)
        s = exemplars.settings
        chosen.append(f"v {s.velocity:g}/w {s.window}/a {s.angles:g}/k {s.nearest}/t {s.tangent:g}/"
                      f"c {s.contrast:g}/"
                      f"T {exemplars.temperature:.2g}/"
                      f"th {exemplars.threshold:.2f}")
        for x, label in zip(resampled[test], labels[test], strict=True):
            t0, c0 = time.perf_counter(), time.process_time()
            d, score = exemplars.recognise(x)
            result = decide(d, exemplars.temperature, score, exemplars.threshold)
            times.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
            right += result.label == label
            nearest += min(d, key=d.get) == label
            closed.append((score / exemplars.threshold, min(d, key=d.get) == label))
            if result.label != "unknown":
                confidences.append((result.confidence, result.label == label))
        rows = _open_set_fold(resampled, labels, subjects, train, test, settings)
        open_rows += rows
        open_labels += [str(label) for label in labels[test]] * (len(rows) // int(np.sum(test)))
    return {"accuracy": right / len(labels), "nearest": nearest / len(labels),
            "ms": 1e3 * float(np.mean(times)), "cpu_ms": 1e3 * float(np.mean(cpu)), "chosen": chosen,
            "bands": _bands(confidences), "curve": _curve(np.array(open_rows, dtype=float)),
            "auc": open_set_auc(np.array(open_rows, dtype=float)),
            "novel_rejected": novel_rejected(np.array(open_rows, dtype=float), np.array(open_labels)),
            "closed_curve": _closed_curve(np.array(closed, dtype=float))}


def _fit(resampled: np.ndarray, labels: np.ndarray, subjects: np.ndarray, settings: ExemplarSettings):
    return fit_exemplars(resampled, labels.tolist(), [str(s) for s in subjects], settings)


def _open_set_fold(resampled, labels, subjects, train, test,
                   settings: ExemplarSettings) -> list[tuple[bool, float, bool, int]]:
    rows = []
    classes = sorted(set(labels.tolist()))
    for a in range(len(classes)):
        for b in range(a + 1, len(classes)):
            pair = {classes[a], classes[b]}
            show_progress(f"gesture open set: {classes[a]} + {classes[b]} left out")
            keep = train & ~np.isin(labels, list(pair))
            exemplars, _ = _fit(resampled[keep], labels[keep], subjects[keep], settings)
            for x, label, subject in zip(resampled[test], labels[test], subjects[test], strict=True):
                d, score = exemplars.recognise(x)
                nearest = min(d, key=d.get)
                rows.append((label in pair, score / exemplars.threshold, nearest == label,
                             int(subject)))
    return rows


def _curve(rows: np.ndarray) -> list[tuple[float, float, float]]:
    """(scale of the learned threshold, known accuracy with unknown wrong, novel rejected)."""
    novel, score, right = rows[:, 0] == 1, rows[:, 1], rows[:, 2] == 1
    return [(scale, float(np.mean(right[~novel] & (score[~novel] <= scale))),
             float(np.mean(score[novel] > scale))) for scale in SCALES]


def open_set_auc(rows: np.ndarray) -> dict[str, float]:
    """Rows (novel, score, nearest right, subject) -> the chance that a novel trial scores above a
    correctly recognised known one (Mann-Whitney U / n1 n2, ties counted half): pooled, and per
    subject (``s1`` ...). Wrongly recognised known trials are left out: they count wrong either way."""
    from scipy.stats import mannwhitneyu

    def auc(m: np.ndarray) -> float:
        novel, known = rows[m & (rows[:, 0] == 1), 1], rows[m & (rows[:, 0] == 0) & (rows[:, 2] == 1), 1]
        if not len(novel) or not len(known):
            return float("nan")
        return float(mannwhitneyu(novel, known).statistic / (len(novel) * len(known)))
    out = {"pooled": auc(np.ones(len(rows), bool))}
    out.update({f"s{int(s)}": auc(rows[:, 3] == s) for s in np.unique(rows[:, 3])})
    return out


def novel_rejected(rows: np.ndarray, labels: np.ndarray) -> dict[str, float]:
    """Rows (novel, score / threshold, ...) and their true labels -> share of the left-out trials
    rejected at the learned threshold, per left-out class."""
    novel = rows[:, 0] == 1
    return {str(c): float(np.mean(rows[novel & (labels == c), 1] > 1.0))
            for c in sorted(set(labels[novel].tolist()))}


def _closed_curve(rows: np.ndarray) -> list[float]:
    """Closed-set accuracy (10 classes, ``unknown`` counted wrong) at each scale of the threshold."""
    return [float(np.mean((rows[:, 1] == 1) & (rows[:, 0] <= scale))) for scale in SCALES]


def _bands(confidences: list[tuple[float, bool]]) -> list[tuple[str, int, float, float]]:
    conf = np.array(confidences, dtype=float)
    out = []
    for low, high in BANDS:
        m = (conf[:, 0] >= low) & (conf[:, 0] < high)
        out.append((f"{low:.1f}-{min(high, 1.0):.1f}", int(m.sum()),
                    float(conf[m, 0].mean()) if m.any() else float("nan"),
                    float(conf[m, 1].mean()) if m.any() else float("nan")))
    return out


# -- peers --------------------------------------------------------------------------------------
def _raw_positions(trial, segment) -> np.ndarray:
    keep = (trial.times >= segment.start_s) & (trial.times <= segment.end_s)
    p = trial.positions[keep]
    relative = np.concatenate([p[:, 2] - p[:, 1], p[:, 3] - p[:, 1]], axis=1)
    return np.ascontiguousarray(relative, dtype=np.double)


def _dtw_peer(series: list[np.ndarray], labels: np.ndarray, subjects: np.ndarray) -> dict[str, Any]:
    """1-NN DTW (no band) on raw positions; open set by the same threshold rule on its distances."""
    from dtaidistance import dtw_ndim

    t0, c0 = time.perf_counter(), time.process_time()
    matrix = np.asarray(dtw_ndim.distance_matrix(series, use_c=True), float)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    pairs = len(series) * (len(series) - 1) / 2
    per_query = np.mean([np.sum(subjects != s) for s in subjects])  # library size of a test trial
    right, rows = 0, []
    classes = sorted(set(labels.tolist()))
    for held in sorted(set(subjects.tolist())):
        train, test = subjects != held, subjects == held
        nearest = labels[train][matrix[np.ix_(test, train)].argmin(axis=1)]
        right += int(np.sum(nearest == labels[test]))
        for a in range(len(classes)):
            for b in range(a + 1, len(classes)):
                keep = train & ~np.isin(labels, [classes[a], classes[b]])
                known = tuple(c for c in classes if c not in (classes[a], classes[b]))
                inner = LeftOut(left_out(matrix[np.ix_(keep, keep)], labels[keep], subjects[keep], known),
                                labels[keep], known)
                threshold = known_threshold(inner, 0.04)
                sub = matrix[np.ix_(test, keep)]
                best = sub.argmin(axis=1)
                score = sub[np.arange(len(best)), best] / threshold
                for label, guess, s, subject in zip(labels[test], labels[keep][best], score, subjects[test],
                                                    strict=True):
                    rows.append((label in (classes[a], classes[b]), s, guess == label, int(subject)))
    return {"accuracy": right / len(labels), "ms": 1e3 * wall / pairs * per_query,
            "cpu_ms": 1e3 * cpu / pairs * per_query, "curve": _curve(np.array(rows, dtype=float)),
            "auc": open_set_auc(np.array(rows, dtype=float))}


def _minirocket(positions: np.ndarray, labels: np.ndarray, subjects: np.ndarray) -> dict[str, Any]:
    try:
        from sklearn.linear_model import RidgeClassifierCV
        from sklearn.preprocessing import StandardScaler
        from sktime.transformations.panel.rocket import MiniRocketMultivariate
    except ImportError as exc:
        return {"skipped": f"sktime not installed ({exc}); `pip install -e .[bench]`"}
    x = np.transpose(positions, (0, 2, 1))  # (n, channels, time)
    right, wall, cpu = 0, 0.0, 0.0
    for held in sorted(set(subjects.tolist())):
        train, test = subjects != held, subjects == held
        rocket, scaler = MiniRocketMultivariate(random_state=0), StandardScaler()
        ridge = RidgeClassifierCV(alphas=np.logspace(-3, 3, 10))
        ridge.fit(scaler.fit_transform(np.asarray(rocket.fit_transform(x[train]))), labels[train])
        t0, c0 = time.perf_counter(), time.process_time()
        guess = ridge.predict(scaler.transform(np.asarray(rocket.transform(x[test]))))
        wall += time.perf_counter() - t0
        cpu += time.process_time() - c0
        right += int(np.sum(guess == labels[test]))
    n = len(labels)
    return {"accuracy": right / n, "ms": 1e3 * wall / n, "cpu_ms": 1e3 * cpu / n}


# -- the whole recognize process ----------------------------------------------------------------
def _recognize_process(folder: Path, frame: str, files: list[str],
                       settings: ExemplarSettings) -> dict[str, float]:
    """ms per trial of ``fieldsense gesture recognize`` (trained by ``gesture train`` on the same
    folder: a speed figure only), start-up excluded: (all files - one file) / (n - 1)."""
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[3])}
    cli = [sys.executable, "-m", "appliance.cli", "gesture"]
    with tempfile.TemporaryDirectory() as tmp:
        model = f"{tmp}/model.json"
        subprocess.run([*cli, "train", str(folder), "--out", model, f"--frame={frame}",
                        f"--known-loss={settings.known_loss}", f"--angles={settings.angles}",
                        f"--nearest={settings.nearest}"], env=env,
                       check=True, capture_output=True)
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


def _report(out: dict[str, Any], report: list[str]) -> None:
    ours, peer, rocket, process = out["ours"], out["peer"], out["minirocket"], out["process"]
    at = SCALES.index(1.0)
    report += [
        f"UTD-MHAD, {out['trials']} trials, 10 classes, leave-one-subject-out (held-out subjects); open set: "
        "each class pair left out of training in turn in every fold (known accuracy with unknown "
        "counted wrong / share of the pair's trials unknown):",
        "  | recogniser | LOSO accuracy (unknown counted wrong; nearest class) | open set: known acc / novel "
        "rejected | open-set AUC | ms per trial (CPU) |",
        "  |---|---|---|---|---|",
        f"  | ours (v4, nearest exemplars, DTW; direction of travel in the novelty) | "
        f"{ours['accuracy']:.3f}; {ours['nearest']:.3f} | "
        f"{ours['curve'][at][1]:.3f} / "
        f"{ours['curve'][at][2]:.3f} | {ours['auc']['pooled']:.3f} | "
        f"{ours['ms']:.2f} ({ours['cpu_ms']:.2f}) in process; "
        f"{process['ms']:.2f} ({process['cpu_ms']:.2f}) `gesture recognize` |",
        f"  | peer 1-NN DTW, raw positions | no unknown; {peer['accuracy']:.3f} | "
        f"{peer['curve'][at][1]:.3f} / "
        f"{peer['curve'][at][2]:.3f} | {peer['auc']['pooled']:.3f} | "
        f"{peer['ms']:.2f} ({peer['cpu_ms']:.2f}) |",
        (f"  | peer MiniRocket + ridge (sktime) | no unknown; {rocket['accuracy']:.3f} | no unknown | - | "
         f"{rocket['ms']:.2f} ({rocket['cpu_ms']:.2f}) |") if "accuracy" in rocket
        else f"  | peer MiniRocket | {rocket['skipped']} | | | |",
        "  open-set AUC per held-out subject (novel vs correctly recognised known, score / the fold's "
        "threshold): ours " + ", ".join(f"{k} {v:.3f}" for k, v in ours["auc"].items() if k != "pooled")
        + "; peer DTW " + ", ".join(f"{k} {v:.3f}" for k, v in peer["auc"].items() if k != "pooled"),
        "  ours, left-out trials rejected at the learned threshold per left-out class: "
        + ", ".join(f"{k} {v:.2f}" for k, v in ours["novel_rejected"].items()),
        f"  ours: settings per fold by inner LOSO: {ours['chosen']}; `gesture recognize` start-up "
        f"{process['startup_s']:.2f} s",
        "  threshold curve (x the learned threshold): scale, ours closed-set accuracy (10 classes), "
        "open-set known acc / novel rejected, peer DTW open-set known / novel:",
        *(f"    {s:>5g}  {c:.3f}  {k:.3f} / {r:.3f}    {pk:.3f} / {pr:.3f}" for (s, k, r), (_, pk, pr), c
          in zip(ours["curve"], peer["curve"], ours["closed_curve"], strict=True)),
        "  confidence reliability (ours, closed set, recognitions not unknown): band, trials, mean "
        "confidence, accuracy:",
        *(f"    {band}  {n:4d}  {c:.2f}  {a:.3f}" for band, n, c, a in ours["bands"]),
    ]
