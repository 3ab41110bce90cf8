"""Gestures from a four-sensor arm tracker: arm angles, segmentation, key-frame primitives
(paper 04: density measure, lambda criterion, greedy selection, local optimisation) and
recognition by Mahalanobis distance at each class's primitives."""

PAPER_GESTURES = ("stop", "point_forward", "point_right", "move_closer", "move_away", "move_right",
                  "move_left", "raise_hand")
