"""Gesture training sets in memory for benches and tests: the real sets' trials (``load_set``) and
the simulated performer's takes, trimmed and resampled by the estimator's own feature code (what is
under test there; the simulator itself writes only recordings, ``simulator/gestures.py``)."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np

from appliance.estimators.gesture.exemplars import Exemplars, ExemplarSettings, fit_exemplars
from appliance.estimators.gesture.model import ModelParams, Recognition, decide, trial_features, trial_segment
from appliance.estimators.gesture.segment import resample, trim_to_motion
from appliance.estimators.gesture.trials import read_folder
from simulator.performer import GESTURES, Performer, Person

KINECT_FRAME = "-z,x,-y"  # body forward, side, down in Kinect camera axes (both real sets)
NON_ARM = "other"  # MSR Action3D's folder of non-arm actions: to be answered unknown
UTD_OPEN = ("draw_x", "knock")  # UTD-MHAD classes left out of training for the open set


def simulated_instances(person: int, reps: int, gestures: tuple[str, ...] = GESTURES, seed: int = 0,
                        samples: int = 50) -> dict[str, np.ndarray]:
    """{gesture: (reps, samples, 4)} for one simulated person, each trimmed and resampled."""
    performer = Performer(Person.random(person, seed))
    out: dict[str, list[np.ndarray]] = {g: [] for g in gestures}
    for _ in range(reps):
        for gesture in gestures:
            take = performer.take([gesture], rest_s=(0.5, 0.6), lead_s=0.5)
            wrist, angles, hang = trial_features(take.times, take.positions, take.quaternions[:, 0],
                                                 np.eye(3))
            segment = trim_to_motion(take.times, wrist, angles, hang)
            out[gesture].append(resample(segment.times, segment.angles, samples))
    return {g: np.array(v) for g, v in out.items()}


def simulated_training_set(persons: int = 3, reps: int = 5, gestures: tuple[str, ...] = GESTURES,
                           seed: int = 0, first_person: int = 0) -> dict[str, np.ndarray]:
    """Instances of ``persons`` simulated persons pooled per gesture."""
    sets = [simulated_instances(p, reps, gestures, seed) for p in range(first_person, first_person + persons)]
    return {g: np.concatenate([s[g] for s in sets]) for g in gestures}


def simulated_groups(training: dict[str, np.ndarray], reps: int) -> dict[str, list[str]]:
    """The person of each instance of ``simulated_training_set(..., reps=reps)`` (for
    leave-one-person-out calibration)."""
    return {g: [f"p{k // reps}" for k in range(len(v))] for g, v in training.items()}


def load_set(folder: Path) -> list[dict[str, Any]]:
    """Every trial of a set: label (``other/<action>`` files: ``other``), subject, action, its
    trimmed segment resampled to 50 samples (``x``), its body motion (``body``), raw
    shoulder-relative positions (``raw``)."""
    params = ModelParams(frame=KINECT_FRAME)
    groups = read_folder(folder)
    if (folder / NON_ARM).is_dir():
        groups.pop(NON_ARM, None)
        groups.update({f"{NON_ARM}/{k}": v for k, v in read_folder(folder / NON_ARM).items()})
    items = []
    for label, trials in groups.items():
        for trial in trials:
            match = re.match(r"s(\d+)_", Path(trial.path).name)
            segment = trial_segment(trial, params)
            keep = (trial.times >= segment.start_s) & (trial.times <= segment.end_s)
            p = trial.positions[keep]
            items.append({"label": label.split("/")[0], "action": label, "path": str(trial.path),
                          "subject": int(match.group(1)) if match else 0,
                          "x": resample(segment.times, segment.angles, 50), "body": segment.body,
                          "raw": np.ascontiguousarray(np.concatenate([p[:, 2] - p[:, 1], p[:, 3] - p[:, 1]],
                                                                     axis=1), dtype=np.double)})
    return items


def recognise(exemplars: Exemplars, x: np.ndarray, body: float = 0.0) -> Recognition:
    """A resampled gesture and its body motion -> the decision of ``exemplars`` (as the model's)."""
    distances, score = exemplars.recognise(x, body)
    return decide(distances, exemplars.temperature, score, exemplars.threshold)


def open_set_counts(x: np.ndarray, labels: np.ndarray, subjects: np.ndarray, body: np.ndarray,
                    train: np.ndarray, test: np.ndarray, settings: ExemplarSettings) -> dict[str, int]:
    """The model of the fold trained without ``UTD_OPEN``: its known trials recognised (unknown
    wrong) and the left-out classes' trials answered unknown."""
    keep = train & ~np.isin(labels, UTD_OPEN)
    exemplars, _ = fit_exemplars(x[keep], labels[keep].tolist(), [str(s) for s in subjects[keep]], settings,
                                 body=body[keep])
    results = [(recognise(exemplars, v, b).label, g)
               for v, b, g in zip(x[test], body[test], labels[test], strict=True)]
    return {"open_known": sum(g not in UTD_OPEN for _, g in results),
            "open_known_right": sum(r == g for r, g in results if g not in UTD_OPEN),
            "open_novel": sum(g in UTD_OPEN for _, g in results),
            "open_novel_rejected": sum(r == "unknown" for r, g in results if g in UTD_OPEN)}
