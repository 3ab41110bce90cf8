"""Gestures from a four-sensor arm tracker: arm angles, segmentation, key-frame primitives
(paper 04: density measure, lambda criterion, greedy selection, local optimisation) that explain
each class, and recognition by the nearest training gestures under DTW (positions and arm angles)
with a calibrated ``unknown`` (model version 4, ``exemplars.py``; version 3: positions only;
version 2: Mahalanobis distance to the classes)."""

from drivers.arm_trial import PAPER_GESTURES, PARTS

__all__ = ["PAPER_GESTURES", "PARTS", "UNKNOWN"]

UNKNOWN = "unknown"  # the label of a gesture unlike any the model knows
