"""Simulated gesture training sets in memory (for benches and tests): the simulated performer's
takes trimmed and resampled by the estimator's own feature code, which is what is under test
there; the simulator itself writes only recordings (``simulator/gestures.py``)."""

from __future__ import annotations

import numpy as np

from appliance.estimators.gesture.model import trial_features
from appliance.estimators.gesture.segment import resample, trim_to_motion
from simulator.performer import GESTURES, Performer, Person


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
