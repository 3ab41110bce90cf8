"""Gestures from a four-sensor arm tracker: arm angles, segmentation, key-frame primitives
(paper 04: density measure, lambda criterion, greedy selection, local optimisation) and
recognition by Mahalanobis distance at each class's primitives."""
