"""Kiosk visitor recognition on ORL faces, ours beside two peers in the same run: Fisherfaces
(PCA then LDA on pixels, nearest training face) and LBPH (8x8 cells of 256-bin LBP
histograms, chi-square nearest training face), both written here plainly with NumPy (cv2.face
is in opencv-contrib, which the appliance does not install).

    fieldsense bench visitor --orl DIR        # or --datasets DIR holding faces-orl/

The subjects are split in two: ``design`` (s01-s10: the feature, the enrolment jitter and the
default false-accept rate were chosen on them, so their figures are training) and ``held-out``
(s11-s20: looked at only to report). Per split, two folds each:
  closed set: every subject enrolled with images 01-05, tested on 06-10 (and the swap); an
    enrolled face answered unknown counts as wrong (ours at its default threshold);
  open set: the first half of the subjects enrolled (01-05), tested on 06-10, the other half
    must be rejected (and the halves swapped). Ours: its own threshold from its enrolment
    (default false-accept rate); the peers: their distance threshold set on the *other* split
    to give 0.95 known accuracy there.
Time: milliseconds per face crop (feature + all models), one thread.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from appliance.blas import one_blas_thread
from appliance.errors import DatasetError
from appliance.estimators.visitor import store
from appliance.estimators.visitor.recognizer import STRANGER, Recognizer, enrolment_features, face_feature
from appliance.harness.bench import dataset_folder
from appliance.progress import show

SPLITS = {"design": list(range(1, 11)), "held-out": list(range(11, 21))}
FOLDS = ((0, 1, 2, 3, 4), (5, 6, 7, 8, 9))
KNOWN_ACCURACY = 0.95  # the peers' open-set operating point, set on the other split


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--orl", help="ORL faces folder (s01/01.pgm ...)")


# ---- peers: nearest training face by a distance; a stranger when the distance is too large


class Fisherfaces:
    """PCA to n - c dimensions, LDA to c - 1, nearest training projection (Euclidean)."""

    def __init__(self, images: list[np.ndarray], labels: np.ndarray) -> None:
        x = np.stack([i.ravel() for i in images]).astype(np.float64)
        classes = np.unique(labels)
        self.mean = x.mean(axis=0)
        centred = x - self.mean
        _, _, vt = np.linalg.svd(centred, full_matrices=False)
        pca = vt[: len(x) - len(classes)].T
        z = centred @ pca
        means = np.stack([z[labels == c].mean(axis=0) for c in classes])
        within = z - means[np.searchsorted(classes, labels)]
        between = (means - z.mean(axis=0)).T @ (means - z.mean(axis=0))
        values, vectors = np.linalg.eig(np.linalg.solve(within.T @ within, between))
        order = np.argsort(-values.real)[: len(classes) - 1]
        self.projection = pca @ vectors[:, order].real
        self.train = centred @ self.projection
        self.labels = labels

    def nearest(self, image: np.ndarray) -> tuple[int, float]:
        z = (image.ravel().astype(np.float64) - self.mean) @ self.projection
        d = np.linalg.norm(self.train - z, axis=1)
        return int(self.labels[d.argmin()]), float(d.min())


def lbp256(grey: np.ndarray) -> np.ndarray:
    """Plain 8-neighbour radius-1 LBP codes (0-255) of the interior pixels."""
    g = grey.astype(np.int16)
    c = g[1:-1, 1:-1]
    code = np.zeros(c.shape, np.int32)
    for bit, (dy, dx) in enumerate(((-1, -1), (-1, 0), (-1, 1), (0, 1), (1, 1), (1, 0), (1, -1), (0, -1))):
        code |= (g[1 + dy: g.shape[0] - 1 + dy, 1 + dx: g.shape[1] - 1 + dx] >= c).astype(np.int32) << bit
    return code


def lbph_histogram(grey: np.ndarray, grid: int = 8) -> np.ndarray:
    codes = lbp256(grey)
    h, w = codes.shape
    rows = []
    for i in range(grid):
        for j in range(grid):
            cell = codes[i * h // grid: (i + 1) * h // grid, j * w // grid: (j + 1) * w // grid]
            rows.append(np.bincount(cell.ravel(), minlength=256) / max(cell.size, 1))
    return np.concatenate(rows)


class LBPH:
    """8x8 cells of 256-bin LBP histograms, chi-square distance to the nearest training face."""

    def __init__(self, images: list[np.ndarray], labels: np.ndarray) -> None:
        self.train = np.stack([lbph_histogram(i) for i in images])
        self.labels = labels

    def nearest(self, image: np.ndarray) -> tuple[int, float]:
        h = lbph_histogram(image)
        d = ((self.train - h) ** 2 / (self.train + h + 1e-10)).sum(axis=1)
        return int(self.labels[d.argmin()]), float(d.min())


PEERS: dict[str, Callable[[list[np.ndarray], np.ndarray], Any]] = {"fisherfaces": Fisherfaces, "lbph": LBPH}


# ---- the protocol


def load_orl(folder: Path) -> dict[int, list[np.ndarray]]:
    faces: dict[int, list[np.ndarray]] = {}
    for s in range(1, 21):
        faces[s] = []
        for i in range(1, 11):
            image = cv2.imread(str(folder / f"s{s:02d}" / f"{i:02d}.pgm"), cv2.IMREAD_GRAYSCALE)
            if image is None:
                raise DatasetError(f"{folder}/s{s:02d}/{i:02d}.pgm: missing or unreadable")
            faces[s].append(image)
    return faces


def tasks(subjects: list[int]) -> list[dict[str, Any]]:
    """The closed- and open-set tasks of one split: enrolled, tested and stranger faces."""
    half = len(subjects) // 2
    out = []
    for fold in FOLDS:
        tested = tuple(i for i in range(10) if i not in fold)
        out.append({"kind": "closed", "known": subjects, "strangers": [], "enrol": fold, "test": tested})
    for known, strangers in ((subjects[:half], subjects[half:]), (subjects[half:], subjects[:half])):
        out.append({"kind": "open", "known": known, "strangers": strangers, "enrol": FOLDS[0],
                    "test": FOLDS[1]})
    return out


def _name(task: dict[str, Any]) -> str:
    k = task["known"]
    first, last = task["enrol"][0] + 1, task["enrol"][-1] + 1
    return f"{task['kind']} s{k[0]:02d}-s{k[-1]:02d} enrol {first:02d}-{last:02d}"


def enrol(faces: dict[int, list[np.ndarray]], subjects: list[int],
          images: tuple[int, ...]) -> store.Enrolment:
    enrolment = store.EMPTY
    for s in subjects:
        rows = np.concatenate([enrolment_features(faces[s][i]) for i in images])
        enrolment = enrolment.add(f"s{s:02d}", rows)
    return enrolment


def run_ours(faces: dict[int, list[np.ndarray]], task: dict[str, Any]) -> dict[str, Any]:
    recognizer = Recognizer(enrol(faces, task["known"], task["enrol"]))
    per_subject: dict[str, float] = {}
    for s in task["known"]:
        answers = recognizer.identify_features(np.stack([face_feature(faces[s][i]) for i in task["test"]]))
        per_subject[f"s{s:02d}"] = float(np.mean([recognizer.label(a) == f"s{s:02d}" for a in answers]))
    rejected = {}
    for s in task["strangers"]:
        answers = recognizer.identify_features(np.stack([face_feature(f) for f in faces[s]]))
        rejected[f"s{s:02d}"] = float(np.mean([a.person == STRANGER for a in answers]))
    return {"per_subject": per_subject, "rejected": rejected, "threshold": recognizer.threshold}


def peer_distances(peer: Callable[..., Any], faces: dict[int, list[np.ndarray]], task: dict[str, Any]
                   ) -> tuple[list[tuple[int, int, float]], list[tuple[int, float]]]:
    """(truth, guess, distance) per tested known face; (subject, distance) per stranger face."""
    images = [faces[s][i] for s in task["known"] for i in task["enrol"]]
    labels = np.array([s for s in task["known"] for _ in task["enrol"]])
    model = peer(images, labels)
    known = [(s, *model.nearest(faces[s][i])) for s in task["known"] for i in task["test"]]
    strangers = [(s, model.nearest(f)[1]) for s in task["strangers"] for f in faces[s]]
    return known, strangers


def threshold_for(known: list[tuple[int, int, float]], accuracy: float) -> float:
    """The smallest distance threshold at which ``accuracy`` of known faces are right and accepted."""
    right = np.sort([d for t, g, d in known if t == g])
    need = int(np.ceil(accuracy * len(known)))
    return float(right[need - 1]) if need <= len(right) else float("inf")


def ms_per_face(faces: dict[int, list[np.ndarray]], subjects: list[int]) -> dict[str, float]:
    task = tasks(subjects)[0]
    crops = [faces[s][i] for s in subjects for i in task["test"]]
    recognizer = Recognizer(enrol(faces, subjects, task["enrol"]))
    out = {}
    start = time.perf_counter()
    for crop in crops:
        recognizer.identify(crop)
    out["ours"] = 1000.0 * (time.perf_counter() - start) / len(crops)
    for name, peer in PEERS.items():
        model = peer([faces[s][i] for s in subjects for i in task["enrol"]],
                     np.array([s for s in subjects for _ in task["enrol"]]))
        start = time.perf_counter()
        for crop in crops:
            model.nearest(crop)
        out[name] = 1000.0 * (time.perf_counter() - start) / len(crops)
    return out


def run(args: argparse.Namespace) -> dict[str, Any]:
    folder, skipped = dataset_folder(args, "orl", "faces-orl", "s01")
    if folder is None:
        return {"report": [skipped]}
    one_blas_thread()
    cv2.setNumThreads(1)
    faces = load_orl(folder)
    report = ["split: design s01-s10 chose the settings (training); held-out s11-s20 only reported",
              "closed: fraction of enrolled test faces named right; "
              "open: known accuracy / strangers rejected"]
    figures: dict[str, Any] = {}
    peer_known: dict[tuple[str, str], list[tuple[int, int, float]]] = {}
    peer_results: dict[tuple[str, str, str], Any] = {}
    for split, subjects in SPLITS.items():
        for task in tasks(subjects):
            name = _name(task)
            show(f"bench visitor: {split} {name}")
            ours = run_ours(faces, task)
            figures[f"{split} {name} ours"] = ours
            for peer_name, peer in PEERS.items():
                known, strangers = peer_distances(peer, faces, task)
                peer_results[(split, name, peer_name)] = (task, known, strangers)
                if task["kind"] == "open":
                    peer_known.setdefault((split, peer_name), []).extend(known)
    show("")
    for split, subjects in SPLITS.items():
        other = next(s for s in SPLITS if s != split)
        report.append(f"== {split} ({'training' if split == 'design' else 'held out'})")
        for task in tasks(subjects):
            name = _name(task)
            ours = figures[f"{split} {name} ours"]
            line = [f"{name}: ours {_summary(task, ours)}"]
            for peer_name in PEERS:
                _, known, strangers = peer_results[(split, name, peer_name)]
                limit = (threshold_for(peer_known[(other, peer_name)], KNOWN_ACCURACY)
                         if task["kind"] == "open" else float("inf"))
                result = _peer_figures(task, known, strangers, limit)
                figures[f"{split} {name} {peer_name}"] = result
                line.append(f"{peer_name} {_summary(task, result)}")
            report.append("; ".join(line))
            named = " ".join(f"{k} {v:.1f}" for k, v in ours["per_subject"].items())
            rejected = " ".join(f"{k} {v:.1f}" for k, v in ours["rejected"].items())
            report.append(f"  ours per subject: {named}" + (f"  rejected: {rejected}" if rejected else ""))
    timing = ms_per_face(faces, SPLITS["held-out"])
    figures["ms_per_face"] = timing
    report.append("ms per face crop (10 people enrolled, one thread): "
                  + ", ".join(f"{k} {v:.2f}" for k, v in timing.items()))
    figures["report"] = report
    return figures


def _peer_figures(task: dict[str, Any], known: list[tuple[int, int, float]],
                  strangers: list[tuple[int, float]], limit: float) -> dict[str, Any]:
    per_subject: dict[str, float] = {}
    for s in task["known"]:
        rows = [(t, g, d) for t, g, d in known if t == s]
        per_subject[f"s{s:02d}"] = float(np.mean([g == t and d <= limit for t, g, d in rows]))
    rejected = {}
    for s in task["strangers"]:
        rejected[f"s{s:02d}"] = float(np.mean([d > limit for t, d in strangers if t == s]))
    return {"per_subject": per_subject, "rejected": rejected, "threshold": limit}


def _summary(task: dict[str, Any], result: dict[str, Any]) -> str:
    accuracy = float(np.mean(list(result["per_subject"].values())))
    if task["kind"] == "closed":
        return f"{accuracy:.3f}"
    return f"{accuracy:.3f}/{float(np.mean(list(result['rejected'].values()))):.3f}"
