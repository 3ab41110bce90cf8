"""Rules for the ``unknown`` threshold of model version 4 (issue 14, second round), compared in
one leave-one-subject-out run on UTD-MHAD with every rule learned inside the training subjects.

The distance matrices of the settings grid are computed once; the nested folds of
``gesture_loso.py`` (settings and contrast by inner leave-one-subject-out exactly as
``fit_exemplars`` with ``tangents=(0,)``, the second round's score; the 45 class pairs left out of
training in turn for the open set) are then replayed per rule, which changes only how the threshold,
and for two rules the score it applies to, is set from the inner left-out distances. Rules (each one
number per fold):

* ``pooled quantile`` (version 4): the (1 - known_loss) quantile of the novelty of correctly
  recognised left-out gestures.
* ``per-class median``: novelty / the median novelty of the nearest class's correct left-out
  gestures; the threshold that quantile of those ratios.
* ``per-class log z``: (log novelty - its mean) / its spread over the nearest class's correct
  left-out gestures; the threshold that quantile of those z.
* ``simulated novel, quantile``: pairs of classes left out inside the inner loop (pooled over the
  inner folds and pairs); the (1 - known_loss) quantile of the correctly recognised known ones.
* ``simulated novel, balanced``: the same pooled simulation; the threshold that maximises the share
  of correct known kept plus the share of novel rejected.
* ``P(novel) > 0.5``: a logistic regression of novel against correct known on the log novelty in the
  same simulation, reweighted to a novelty prior of 0.1 (a calibrated probability; the prior is the
  operating point).
* ``softmax + novel class``: the class distances and a novel class at distance theta in one
  softmax, p ~ exp(-D / (2 T)), T and theta fitted by likelihood on the same simulation (novel
  gestures labelled novel, the same prior 0.1); reject when p(novel) > 0.5 (raw distances: the
  contrast does not enter).

The four simulation rules fall back to the pooled quantile when fewer than four classes are known
(no pair can then be left out with two kept).

    fieldsense bench gesture --utd DIR --skip-driver --threshold-rules [--known-loss F]
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np
from scipy.optimize import minimize
from scipy.special import logsumexp

from appliance.estimators.gesture.exemplars import (
    CONTRASTS,
    SETTINGS_GRID,
    ExemplarSettings,
    LeftOut,
    left_out,
    nearest_mean,
    novelty,
    open_set_rejection,
    open_set_scores,
    relative_distances,
)
from appliance.progress import show as show_progress

SCALES = (0.9, 1.0, 1.1)
NOVEL_PRIOR = 0.1
Score = Callable[[np.ndarray, float], np.ndarray]  # (m, k) class distances, contrast -> (m,) score
Rule = Callable[[LeftOut, float, ExemplarSettings], tuple[float, Score]]


def study(resampled: np.ndarray, labels: np.ndarray, subjects: np.ndarray, report: list[str],
          settings: ExemplarSettings) -> dict[str, Any]:
    """(m, 50, 10) gestures, labels, subject numbers -> per rule: closed-set accuracy (``unknown``
    wrong) and open-set known accuracy / novel rejected at 0.9, 1 and 1.1 x the learned threshold,
    and the per-fold choices."""
    matrices = {}
    for entry in SETTINGS_GRID:
        show_progress(f"gesture threshold rules: distances {entry}")
        key = (entry["velocity"], entry["window"])
        matrices[key] = relative_distances(resampled, replace(settings, **entry))
    out: dict[str, Any] = {}
    report.append(f"Threshold rules (known_loss {settings.known_loss}; x threshold: closed-set accuracy, "
                  "open set known / novel rejected; held-out subjects):")
    for name, rule in RULES.items():
        show_progress(f"gesture threshold rules: {name}")
        out[name] = _replay(rule, matrices, labels, subjects, settings)
        cells = "  ".join(f"{s:g}: {c:.3f} {k:.3f}/{r:.3f}" for s, c, k, r in out[name]["curve"])
        report.append(f"  {name:28s} {cells}  | {'; '.join(out[name]['chosen'])}")
    show_progress("")
    return out


# -- the nested folds --------------------------------------------------------------------------
def _replay(rule: Rule, matrices: dict, labels: np.ndarray, subjects: np.ndarray,
            settings: ExemplarSettings) -> dict[str, Any]:
    classes = np.array(sorted(set(labels.tolist())))
    closed, rows, chosen = [], [], []
    for held in sorted(set(subjects.tolist())):
        train, test = np.flatnonzero(subjects != held), np.flatnonzero(subjects == held)
        key, contrast, threshold, score = _fit(rule, matrices, labels, subjects, train, classes, settings)
        chosen.append(f"v {key[0]:g}/w {key[1]}/c {contrast:g}/th {threshold:.3g}")
        d = _class_distances(matrices[key], test, train, labels, classes, settings.nearest)
        right = classes[d.argmin(axis=1)] == labels[test]
        ratio = score(d, contrast) / threshold
        closed += list(zip(right, ratio, strict=True))
        chosen[-1] += f" (s{held}: {np.sum(right & (ratio > 1))} of {np.sum(right)} right lost)"
        for pair in itertools.combinations(classes, 2):
            keep = train[~np.isin(labels[train], pair)]
            kept = classes[~np.isin(classes, pair)]
            key, c, th, sc = _fit(rule, matrices, labels, subjects, keep, kept, settings)
            d = _class_distances(matrices[key], test, keep, labels, kept, settings.nearest)
            rows += list(zip(np.isin(labels[test], pair), sc(d, c) / th,
                             kept[d.argmin(axis=1)] == labels[test], strict=True))
    closed_a, rows_a = np.array(closed, float), np.array(rows, float)
    novel, ratio, right = rows_a[:, 0] == 1, rows_a[:, 1], rows_a[:, 2] == 1
    curve = [(s, float(np.mean((closed_a[:, 0] == 1) & (closed_a[:, 1] <= s))),
              float(np.mean(right[~novel] & (ratio[~novel] <= s))), float(np.mean(ratio[novel] > s)))
             for s in SCALES]
    return {"curve": curve, "chosen": chosen}


def _fit(rule: Rule, matrices: dict, labels, subjects, train, classes, settings: ExemplarSettings):
    """Settings by inner left-out accuracy, contrast by inner open-set rejection (as
    ``fit_exemplars``), then the rule's threshold and score."""
    best = None
    for key, matrix in matrices.items():
        d = left_out(matrix[np.ix_(train, train)], labels[train], subjects[train], tuple(classes),
                     settings.nearest)
        held = LeftOut(d, labels[train], tuple(classes))
        if best is None or held.accuracy() > best[0]:
            best = (held.accuracy(), key, held)
    _, key, held = best
    contrast = max(CONTRASTS, key=lambda c: open_set_rejection(held, c, settings.known_loss,
                                                               settings.reference))
    threshold, score = rule(held, contrast, settings)
    return key, contrast, threshold, score


def _class_distances(matrix, rows, cols, labels, classes, nearest: int) -> np.ndarray:
    sub = matrix[np.ix_(rows, cols)]
    return np.stack([nearest_mean(np.where(labels[cols] == c, sub, np.inf), nearest) for c in classes],
                    axis=1)


# -- the rules -----------------------------------------------------------------------------------
def _right(held: LeftOut) -> np.ndarray:
    return np.array(held.classes)[held.distances.argmin(axis=1)] == held.labels


def _plain(reference: int) -> Score:
    return lambda d, c: novelty(d, c, reference)


def pooled_quantile(held: LeftOut, contrast: float, s: ExemplarSettings) -> tuple[float, Score]:
    scores = novelty(held.distances[_right(held)], contrast, s.reference)
    return float(np.quantile(scores, 1 - s.known_loss)), _plain(s.reference)


def per_class_median(held: LeftOut, contrast: float, s: ExemplarSettings) -> tuple[float, Score]:
    right, nearest = _right(held), held.distances.argmin(axis=1)
    scores = novelty(held.distances, contrast, s.reference)
    scale = np.array([np.median(scores[right & (nearest == k)]) if np.sum(right & (nearest == k)) >= 3
                      else np.median(scores[right]) for k in range(len(held.classes))])

    def score(d: np.ndarray, c: float) -> np.ndarray:
        return novelty(d, c, s.reference) / scale[d.argmin(axis=1)]
    return float(np.quantile(scores[right] / scale[nearest[right]], 1 - s.known_loss)), score


def per_class_log_z(held: LeftOut, contrast: float, s: ExemplarSettings) -> tuple[float, Score]:
    right, nearest = _right(held), held.distances.argmin(axis=1)
    logs = np.log(novelty(held.distances, contrast, s.reference))
    groups = [logs[right & (nearest == k)] for k in range(len(held.classes))]
    pooled = logs[right]
    mean = np.array([g.mean() if len(g) >= 3 else pooled.mean() for g in groups])
    spread = np.array([g.std(ddof=1) if len(g) >= 3 else pooled.std(ddof=1) for g in groups])
    spread = np.maximum(spread, 0.5 * np.median(spread))

    def score(d: np.ndarray, c: float) -> np.ndarray:
        k = d.argmin(axis=1)
        return np.exp((np.log(novelty(d, c, s.reference)) - mean[k]) / spread[k])
    z = np.exp((pooled - mean[nearest[right]]) / spread[nearest[right]])
    return float(np.quantile(z, 1 - s.known_loss)), score


def _simulated(held: LeftOut, contrast: float, s: ExemplarSettings) -> tuple[np.ndarray, np.ndarray]:
    known, right, novel = open_set_scores(held, contrast, s.reference)
    return known[right & np.isfinite(known)], novel[np.isfinite(novel)]


def simulated_quantile(held: LeftOut, contrast: float, s: ExemplarSettings) -> tuple[float, Score]:
    if len(held.classes) < 4:  # no pair can be left out with two classes kept
        return pooled_quantile(held, contrast, s)
    known, _ = _simulated(held, contrast, s)
    return float(np.quantile(known, 1 - s.known_loss)), _plain(s.reference)


def simulated_balanced(held: LeftOut, contrast: float, s: ExemplarSettings) -> tuple[float, Score]:
    if len(held.classes) < 4:  # no pair can be left out with two classes kept
        return pooled_quantile(held, contrast, s)
    known, novel = _simulated(held, contrast, s)
    candidates = np.unique(np.concatenate([known, novel]))
    kept = np.searchsorted(np.sort(known), candidates, side="right") / len(known)
    rejected = 1 - np.searchsorted(np.sort(novel), candidates, side="right") / len(novel)
    return float(candidates[np.argmax(kept + rejected)]), _plain(s.reference)


def novel_probability(held: LeftOut, contrast: float, s: ExemplarSettings) -> tuple[float, Score]:
    if len(held.classes) < 4:  # no pair can be left out with two classes kept
        return pooled_quantile(held, contrast, s)
    known, novel = _simulated(held, contrast, s)
    x = np.log(np.concatenate([known, novel]))
    y = np.r_[np.zeros(len(known)), np.ones(len(novel))]
    w = np.r_[np.full(len(known), (1 - NOVEL_PRIOR) / len(known)),
              np.full(len(novel), NOVEL_PRIOR / len(novel))] * len(x)

    def loss(b: np.ndarray) -> float:
        z = b[0] + b[1] * x
        return float(np.sum(w * (np.logaddexp(0, z) - y * z)) + 1e-3 * b[1] ** 2)
    b = minimize(loss, np.zeros(2), method="BFGS").x
    return float(np.exp(-b[0] / b[1])), _plain(s.reference)


def _simulated_rows(held: LeftOut) -> tuple[np.ndarray, np.ndarray]:
    """Leaving each pair of classes out: (n, k - 2) distances to the kept classes and the index of
    the true class among them (-1: a gesture of the pair)."""
    names, rows, targets = np.array(held.classes), [], []
    for pair in itertools.combinations(range(len(names)), 2):
        keep = names[np.setdiff1d(np.arange(len(names)), pair)]
        rows.append(held.distances[:, np.isin(names, keep)])
        targets.append(np.array([int(np.flatnonzero(keep == label)[0]) if label in keep else -1
                                 for label in held.labels]))
    return np.concatenate(rows), np.concatenate(targets)


def _log_softmax(d: np.ndarray, temperature: float, theta: float) -> np.ndarray:
    z = np.c_[-d / (2 * temperature), np.full(len(d), -theta / (2 * temperature))]
    return z - logsumexp(z, axis=1, keepdims=True)


def softmax_novel_class(held: LeftOut, contrast: float, s: ExemplarSettings) -> tuple[float, Score]:
    if len(held.classes) < 4:
        return pooled_quantile(held, contrast, s)
    d, target = _simulated_rows(held)
    keep = np.isfinite(d).all(axis=1)
    d, target = d[keep], target[keep]
    novel = target < 0
    w = np.where(novel, NOVEL_PRIOR / max(novel.sum(), 1), (1 - NOVEL_PRIOR) / max((~novel).sum(), 1))

    def loss(p: np.ndarray) -> float:
        z = _log_softmax(d, np.exp(p[0]), p[1])
        return -float(np.sum(w * np.where(novel, z[:, -1], z[np.arange(len(d)), np.maximum(target, 0)])))
    p = minimize(loss, [np.log(0.02), float(np.quantile(d.min(axis=1), 0.9))], method="Nelder-Mead").x

    def odds(x: np.ndarray, c: float) -> np.ndarray:
        p_novel = np.exp(_log_softmax(x, np.exp(p[0]), p[1])[:, -1])
        return p_novel / np.maximum(1 - p_novel, 1e-300)
    return 1.0, odds


RULES: dict[str, Rule] = {
    "pooled quantile (v4)": pooled_quantile,
    "per-class median": per_class_median,
    "per-class log z": per_class_log_z,
    "simulated novel, quantile": simulated_quantile,
    "simulated novel, balanced": simulated_balanced,
    f"P(novel) > 0.5, prior {NOVEL_PRIOR:g}": novel_probability,
    "softmax + novel class": softmax_novel_class,
}
