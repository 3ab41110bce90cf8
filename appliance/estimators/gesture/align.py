"""Time alignment of resampled gestures by dynamic time warping (segment-level, dtaidistance).

The paper's linear resampling to t in [0, 1] compares every repetition at the same fraction of
its duration, so two people who share a path but not a speed profile disagree at most t. Here each
training repetition is warped onto the class mean before the per-t statistics, and a gesture to
recognise is warped onto each class mean before it is compared at the primitives.

``warp_onto(reference, series)``: the DTW path between the two (features divided by ``scale``, a
Sakoe-Chiba band of ``window`` samples), then for each reference sample the mean of the series
samples matched to it: a series on the reference's t grid.
"""

from __future__ import annotations

import numpy as np


def warp_onto(reference: np.ndarray, series: np.ndarray, scale: np.ndarray, window: int) -> np.ndarray:
    """(n, d) reference, (m, d) series -> (n, d) series warped onto the reference's samples."""
    from dtaidistance import dtw_ndim

    ref = np.ascontiguousarray(reference / scale, dtype=np.double)
    ser = np.ascontiguousarray(series / scale, dtype=np.double)
    path = np.array(dtw_ndim.warping_path(ref, ser, window=max(window, abs(len(ref) - len(ser)) + 1),
                                          use_c=True))
    sums = np.zeros_like(reference, dtype=float)
    np.add.at(sums, path[:, 0], series[path[:, 1]])
    counts = np.bincount(path[:, 0], minlength=len(reference))[:, None]
    return sums / counts


def align_class(instances: np.ndarray, scale: np.ndarray, window: int, iterations: int = 3) -> np.ndarray:
    """(m, n, d) linearly resampled repetitions -> the same warped onto their common mean
    (the mean re-estimated from the warped set ``iterations`` times: DBA-style averaging)."""
    instances = np.asarray(instances, float)
    mean = instances.mean(axis=0)
    aligned = instances
    for _ in range(iterations):
        aligned = np.array([warp_onto(mean, x, scale, window) for x in instances])
        mean = aligned.mean(axis=0)
    return aligned
