"""The face feature every person model works on: uniform local binary pattern (LBP) histograms
over a grid of cells of the aligned face, square-rooted (Hellinger) so that Euclidean
geometry on them approximates the chi-square distance LBP histograms are compared with.

LBP codes each pixel by which of its 8 neighbours (at ``radius`` px) are at least as bright,
which ignores any monotonic change of the grey levels (lighting gain and offset); the 58
"uniform" codes (at most two 0/1 transitions around the circle) get a bin each, all others
share one. Nothing is learned: the feature is the same for people never seen.
"""

from __future__ import annotations

from functools import cache

import numpy as np

BINS = 59  # 58 uniform patterns + one for the rest


@cache
def _uniform_table() -> np.ndarray:
    """Code (0-255) -> histogram bin (0-58)."""
    table = np.full(256, BINS - 1, np.intp)
    index = 0
    for code in range(256):
        bits = [(code >> k) & 1 for k in range(8)]
        if sum(bits[k] != bits[(k + 1) % 8] for k in range(8)) <= 2:
            table[code] = index
            index += 1
    return table


def lbp_codes(grey: np.ndarray, radius: int = 1) -> np.ndarray:
    """Uniform-LBP bin of every pixel at least ``radius`` from the border (shape shrinks by
    2 * radius), neighbours sampled bilinearly on the circle."""
    h, w = grey.shape
    r = radius
    g = np.pad(grey.astype(np.float32), 1, mode="edge")  # room for the bilinear +1 neighbour
    centre = g[1 + r: 1 + h - r, 1 + r: 1 + w - r]
    code = np.zeros(centre.shape, np.int32)
    for k in range(8):
        angle = 2.0 * np.pi * k / 8.0
        dy, dx = -r * np.sin(angle), r * np.cos(angle)
        y0, x0 = int(np.floor(dy)), int(np.floor(dx))
        fy, fx = dy - y0, dx - x0

        def part(oy: int, ox: int) -> np.ndarray:
            return g[1 + r + oy: 1 + h - r + oy, 1 + r + ox: 1 + w - r + ox]

        value = ((1 - fy) * (1 - fx) * part(y0, x0) + (1 - fy) * fx * part(y0, x0 + 1)
                 + fy * (1 - fx) * part(y0 + 1, x0) + fy * fx * part(y0 + 1, x0 + 1)
                 if fy > 1e-6 or fx > 1e-6 else part(y0, x0))
        code |= (value >= centre - 1e-3).astype(np.int32) << k
    return _uniform_table()[code]


def lbp_histograms(aligned: np.ndarray, grid: tuple[int, int] = (7, 8), radius: int = 1) -> np.ndarray:
    """The face feature: per-cell uniform-LBP histograms (each summing to 1), square-rooted,
    concatenated over a ``grid`` (columns, rows) of cells; length cols * rows * 59."""
    bins = lbp_codes(aligned, radius)
    h, w = bins.shape
    cols, rows = grid
    ys = np.linspace(0, h, rows + 1).astype(int)
    xs = np.linspace(0, w, cols + 1).astype(int)
    cell_y = np.searchsorted(ys, np.arange(h), side="right") - 1
    cell_x = np.searchsorted(xs, np.arange(w), side="right") - 1
    cell = cell_y[:, None] * cols + cell_x[None, :]
    counts = np.bincount((cell * BINS + bins).ravel(), minlength=rows * cols * BINS)
    shares = counts.reshape(rows * cols, BINS).astype(np.float64)
    shares /= np.maximum(shares.sum(axis=1, keepdims=True), 1.0)
    return np.sqrt(shares).ravel()


def feature(aligned: np.ndarray) -> np.ndarray:
    """The feature of one aligned grey face (float32): LBP at radii 1 and 2, concatenated."""
    return np.concatenate([lbp_histograms(aligned, radius=1),
                           lbp_histograms(aligned, radius=2)]).astype(np.float32)
