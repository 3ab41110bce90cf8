"""Simulated persons' gestures as the LOSO replays take them: rows, labels, subjects."""

import numpy as np

from simulator.training import simulated_training_set


def simulated_rows(persons: int, reps: int, gestures=None):
    """(resampled trials, gesture label per trial, person index per trial)."""
    kw = {"gestures": gestures} if gestures else {}
    training = simulated_training_set(persons=persons, reps=reps, **kw)
    labels = np.array([g for g, v in training.items() for _ in v])
    subjects = np.array([k // reps for v in training.values() for k in range(len(v))])
    return np.concatenate(list(training.values())), labels, subjects
