"""Novelty scores for ``unknown`` of model version 4 (issue 14, third round), compared by their
held-out open-set separation in one leave-one-subject-out run on UTD-MHAD.

The threshold rules (``gesture_threshold.py``) move along one curve; this compares the scores the
threshold applies to. The position and angle distance matrices of the settings grid are computed
once and the nested folds of ``gesture_loso.py`` replayed: settings by inner leave-one-subject-out
accuracy exactly as ``fit_exemplars`` (the second round's score, ``tangents=(0,)``), the threshold
always v4's (the (1 - known_loss) quantile of the scores of correctly recognised inner left-out
gestures); only the score changes, with its free parameters (at most three weights) fitted inside
the training subjects. Scores, from the left-out distances of a gesture to each class (``all``: v4's
position + 0.5 x angle distance, the mean of the 3 nearest exemplars):

* ``v4``: d1 (d1 / d3) ^ contrast, contrast by inner open-set rejection (pairs of classes left out).
* ``nearest exemplar``: the same with d1 the single nearest exemplar's distance of the nearest class.
* ``logistic: d1, d1/d3, channels agree``: a logistic regression of novel against correctly
  recognised known on log d1, log (d1 / d3) and whether the position and angle distances alone
  pick the same class, fitted on the inner simulation (each pair of classes left out in turn,
  both outcomes weighted equally, a small ridge).
* ``logistic: d1/spread (LOF), d1/d3``: d1 over the nearest class's own spread (the median over
  its exemplars of their distance to the class's exemplars of the other training subjects: a
  local density) and log (d1 / d3).
* ``per channel (positions or angles)``: each channel's own v4 novelty over its 0.9 quantile on
  the correct inner gestures, the larger of the two (far in either channel is far).

The table gives each score's closed-set accuracy, open-set known accuracy / novel rejected at its
learned threshold, the held-out open-set AUC (``gesture_loso.open_set_auc``; pooled and per
subject) and the correct held-out trials lost to ``unknown`` per subject.

    fieldsense bench gesture --utd DIR --skip-driver --novelty-scores [--known-loss F]
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np
from scipy.optimize import minimize

from appliance.estimators.gesture.exemplars import (
    CONTRASTS,
    SETTINGS_GRID,
    ExemplarSettings,
    channel_distances,
    nearest_mean,
    novelty,
)
from appliance.harness.bench.gesture_loso import open_set_auc
from appliance.progress import show as show_progress

Channels = dict[str, np.ndarray]  # name -> (n, k) class distances; "spread" -> (k,)
Score = Callable[[Channels], np.ndarray]
Fitter = Callable[[Channels, np.ndarray, np.ndarray, ExemplarSettings], Score]
CHANNEL_QUANTILE = 0.9  # the per-channel score's scale: this quantile of its correct inner scores


def study(resampled: np.ndarray, labels: np.ndarray, subjects: np.ndarray, report: list[str],
          settings: ExemplarSettings) -> dict[str, Any]:
    """(m, 50, 10) gestures, labels, subject numbers -> per score: closed-set accuracy, open-set
    known accuracy / novel rejected, held-out AUC, correct trials lost per subject, choices."""
    matrices = {}
    for entry in SETTINGS_GRID:
        show_progress(f"gesture novelty scores: distances {entry}")
        matrices[(entry["velocity"], entry["window"])] = channel_distances(resampled,
                                                                           replace(settings, **entry))
    report.append(f"Novelty scores (known_loss {settings.known_loss}, v4's threshold rule; held-out "
                  "subjects): closed-set accuracy | open set known / novel rejected | open-set AUC "
                  "pooled (per subject) | correct trials lost per subject:")
    out: dict[str, Any] = {}
    for name, fitter in SCORES.items():
        show_progress(f"gesture novelty scores: {name}")
        out[name] = _replay(fitter, matrices, labels, subjects, settings)
        f = out[name]
        per = ", ".join(f"{v:.3f}" for k, v in f["auc"].items() if k != "pooled")
        report.append(f"  {name:40s} {f['closed']:.3f} | {f['known']:.3f} / {f['rejected']:.3f} | "
                      f"{f['auc']['pooled']:.3f} ({per}) | {f['lost']}")
    show_progress("")
    return out


# -- the nested folds --------------------------------------------------------------------------
def _replay(fitter: Fitter, matrices: dict, labels: np.ndarray, subjects: np.ndarray,
            settings: ExemplarSettings) -> dict[str, Any]:
    classes = np.array(sorted(set(labels.tolist())))
    closed, rows, chosen = [], [], []
    for held in sorted(set(subjects.tolist())):
        train, test = np.flatnonzero(subjects != held), np.flatnonzero(subjects == held)
        key, score, threshold = _fit(fitter, matrices, labels, subjects, train, classes, settings)
        chosen.append(f"v {key[0]:g}/w {key[1]}/th {threshold:.3g}")
        ch = _channels(matrices[key], test, train, labels, subjects, classes, settings, inner=False)
        right = classes[ch["all"].argmin(axis=1)] == labels[test]
        closed += list(zip(right, score(ch) / threshold, subjects[test], strict=True))
        for pair in itertools.combinations(classes, 2):
            keep = train[~np.isin(labels[train], pair)]
            kept = classes[~np.isin(classes, pair)]
            key, sc, th = _fit(fitter, matrices, labels, subjects, keep, kept, settings)
            ch = _channels(matrices[key], test, keep, labels, subjects, kept, settings, inner=False)
            rows += list(zip(np.isin(labels[test], pair), sc(ch) / th,
                             kept[ch["all"].argmin(axis=1)] == labels[test], subjects[test], strict=True))
    closed_a, rows_a = np.array(closed, float), np.array(rows, float)
    novel, ratio, right = rows_a[:, 0] == 1, rows_a[:, 1], rows_a[:, 2] == 1
    lost = [int(np.sum((closed_a[:, 0] == 1) & (closed_a[:, 1] > 1) & (closed_a[:, 2] == s)))
            for s in sorted(set(subjects.tolist()))]
    return {"closed": float(np.mean((closed_a[:, 0] == 1) & (closed_a[:, 1] <= 1))),
            "known": float(np.mean(right[~novel] & (ratio[~novel] <= 1))),
            "rejected": float(np.mean(ratio[novel] > 1)), "auc": open_set_auc(rows_a), "lost": lost,
            "chosen": chosen}


def _fit(fitter: Fitter, matrices: dict, labels, subjects, train, classes,
         settings: ExemplarSettings) -> tuple[tuple, Score, float]:
    """Settings by inner left-out accuracy (as ``fit_exemplars``), the score's parameters inside
    the training subjects, the threshold at v4's quantile of its correct inner scores."""
    best = None
    for key, matrix in matrices.items():
        ch = _channels(matrix, train, train, labels, subjects, classes, settings, inner=True)
        accuracy = float(np.mean(classes[ch["all"].argmin(axis=1)] == labels[train]))
        if best is None or accuracy > best[0]:
            best = (accuracy, key, ch)
    _, key, ch = best
    score = fitter(ch, labels[train], classes, settings)
    right = (classes[ch["all"].argmin(axis=1)] == labels[train]) & np.isfinite(ch["all"]).all(axis=1)
    return key, score, float(np.quantile(score(ch)[right], 1 - settings.known_loss))


def _class_distances(matrix: np.ndarray, rows, cols, labels, classes, nearest: int,
                     groups: np.ndarray | None = None) -> np.ndarray:
    sub = matrix[np.ix_(rows, cols)]
    if groups is not None:  # inner: only exemplars of the other training subjects
        sub = np.where(groups[rows][:, None] == groups[cols][None, :], np.inf, sub)
    return np.stack([nearest_mean(np.where(labels[cols] == c, sub, np.inf), nearest) for c in classes],
                    axis=1)


def _channels(pair: tuple[np.ndarray, np.ndarray], rows, cols, labels, subjects, classes,
              settings: ExemplarSettings, inner: bool) -> Channels:
    positions, angles = pair
    combined = positions + settings.angles * angles
    groups = subjects if inner else None
    k = settings.nearest
    spread = _class_distances(combined, cols, cols, labels, classes, k, subjects)
    own = labels[cols][:, None] == classes[None, :]
    return {"all": _class_distances(combined, rows, cols, labels, classes, k, groups),
            "positions": _class_distances(positions, rows, cols, labels, classes, k, groups),
            "angles": _class_distances(angles, rows, cols, labels, classes, k, groups),
            "single": _class_distances(combined, rows, cols, labels, classes, 1, groups),
            "spread": np.array([np.median(spread[own[:, j] & np.isfinite(spread[:, j]), j])
                                if np.any(own[:, j] & np.isfinite(spread[:, j])) else np.nan
                                for j in range(len(classes))])}


def _without(ch: Channels, keep: np.ndarray) -> Channels:
    return {name: (d[keep] if d.ndim == 1 else d[:, keep]) for name, d in ch.items()}


def _simulated(ch: Channels, labels, classes):
    """Each pair of classes left out in turn: (channels of the kept classes, novel, correctly
    recognised known), the rows with every distance finite."""
    for pair in itertools.combinations(range(len(classes)), 2):
        keep = np.setdiff1d(np.arange(len(classes)), pair)
        sub = _without(ch, keep)
        finite = np.isfinite(sub["all"]).all(axis=1)
        novel = np.isin(labels, classes[list(pair)])
        right = classes[keep][sub["all"].argmin(axis=1)] == labels
        yield {n: (d if d.ndim == 1 else d[finite]) for n, d in sub.items()}, novel[finite], \
            (right & ~novel)[finite]


def _best_contrast(ch, labels, classes, settings, score: Callable[[Channels, float], np.ndarray]) -> float:
    """The contrast with the largest inner simulated rejection at v4's quantile."""
    if len(classes) < 4:
        return settings.contrast

    def rejected(c: float) -> float:
        known, novel = [], []
        for sub, is_novel, right in _simulated(ch, labels, classes):
            s = score(sub, c)
            known.append(s[right])
            novel.append(s[is_novel])
        return float(np.mean(np.concatenate(novel) > np.quantile(np.concatenate(known),
                                                                 1 - settings.known_loss)))
    return max(CONTRASTS, key=rejected)


# -- the scores ----------------------------------------------------------------------------------
def _v4_score(ch: Channels, c: float, reference: int = 3) -> np.ndarray:
    return novelty(ch["all"], c, reference)


def v4(ch, labels, classes, s: ExemplarSettings) -> Score:
    c = _best_contrast(ch, labels, classes, s, lambda sub, c: _v4_score(sub, c, s.reference))
    return lambda x: _v4_score(x, c, s.reference)


def _single_score(ch: Channels, c: float, reference: int) -> np.ndarray:
    d = ch["all"]
    nearest = ch["single"][np.arange(len(d)), d.argmin(axis=1)]
    return nearest * (novelty(d, c, reference) / np.maximum(novelty(d, 0.0), 1e-12))


def nearest_exemplar(ch, labels, classes, s: ExemplarSettings) -> Score:
    c = _best_contrast(ch, labels, classes, s, lambda sub, c: _single_score(sub, c, s.reference))
    return lambda x: _single_score(x, c, s.reference)


def _features(ch: Channels, names: tuple[str, ...], reference: int) -> np.ndarray:
    d = ch["all"]
    first = d.argmin(axis=1)
    d1 = d[np.arange(len(d)), first]
    ref = np.sort(d, axis=1)[:, min(reference, d.shape[1]) - 1]
    table = {"d1": lambda: np.log(d1), "d1/d3": lambda: np.log(d1 / np.maximum(ref, 1e-12)),
             "agree": lambda: ((ch["positions"].argmin(axis=1) == first)
                               & (ch["angles"].argmin(axis=1) == first)).astype(float),
             "lof": lambda: np.log(d1 / np.maximum(ch["spread"][first], 1e-12))}
    return np.stack([table[n]() for n in names], axis=1)


def _logistic(names: tuple[str, ...]) -> Fitter:
    def fit(ch, labels, classes, s: ExemplarSettings) -> Score:
        if len(classes) < 4:  # no pair can be left out with two kept
            return v4(ch, labels, classes, s)
        x, y = [], []
        for sub, novel, right in _simulated(ch, labels, classes):
            use = novel | right
            x.append(_features(sub, names, s.reference)[use])
            y.append(novel[use])
        weights = _fit_logistic(np.concatenate(x), np.concatenate(y).astype(float))
        return lambda c: np.exp(weights(_features(c, names, s.reference)))
    return fit


def _fit_logistic(x: np.ndarray, y: np.ndarray, ridge: float = 1.0) -> Callable[[np.ndarray], np.ndarray]:
    """Balanced logistic regression on standardised features -> the linear predictor."""
    mean, sd = x.mean(axis=0), x.std(axis=0) + 1e-9
    z = (x - mean) / sd
    w = np.where(y == 1, 0.5 / max(y.sum(), 1), 0.5 / max((1 - y).sum(), 1))

    def loss(b: np.ndarray) -> tuple[float, np.ndarray]:
        t = b[0] + z @ b[1:]
        g = w * (1 / (1 + np.exp(-t)) - y)
        value = float(np.sum(w * (np.logaddexp(0, t) - y * t)) + ridge * np.sum(b[1:] ** 2) / len(y))
        return value, np.r_[g.sum(), z.T @ g + 2 * ridge * b[1:] / len(y)]
    b = minimize(loss, np.zeros(z.shape[1] + 1), jac=True, method="L-BFGS-B").x
    return lambda f: b[0] + ((f - mean) / sd) @ b[1:]


def _one_channel(ch: Channels, name: str, c: float, reference: int) -> np.ndarray:
    """v4's novelty on one channel's distances, for the class nearest by both."""
    d = ch[name]
    d1 = d[np.arange(len(d)), ch["all"].argmin(axis=1)]
    ref = np.sort(d, axis=1)[:, min(reference, d.shape[1]) - 1]
    return d1 * (d1 / np.maximum(ref, 1e-12)) ** c


def per_channel(ch, labels, classes, s: ExemplarSettings) -> Score:
    right = (classes[ch["all"].argmin(axis=1)] == labels) & np.isfinite(ch["all"]).all(axis=1)
    names = ("positions", "angles")
    scales = {c: {n: float(np.quantile(_one_channel(ch, n, c, s.reference)[right], CHANNEL_QUANTILE))
                  for n in names} for c in CONTRASTS}

    def score(x: Channels, c: float) -> np.ndarray:
        return np.max([_one_channel(x, n, c, s.reference) / scales[c][n] for n in names], axis=0)
    c = _best_contrast(ch, labels, classes, s, score)
    return lambda x: score(x, c)


SCORES: dict[str, Fitter] = {
    "v4: d1 (d1/d3)^c": v4,
    "nearest exemplar: d1 of 1 exemplar": nearest_exemplar,
    "logistic: d1, d1/d3, channels agree": _logistic(("d1", "d1/d3", "agree")),
    "logistic: d1/spread (LOF), d1/d3": _logistic(("lof", "d1/d3")),
    "per channel (positions or angles)": per_channel,
}
