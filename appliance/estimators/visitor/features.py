"""The face feature every person model works on: uniform local ternary pattern (LTP)
histograms over a grid of cells of the aligned face, square-rooted (Hellinger) so that
Euclidean geometry on them approximates the chi-square distance such histograms are compared
with.

A local binary pattern (LBP) codes each pixel by which of its 8 neighbours (at ``radius`` px)
are at least as bright; its ternary extension (Tan and Triggs) gives a neighbour three states,
brighter by at least ``MARGIN`` grey levels, darker by at least ``MARGIN``, or alike, and keeps
two binary codes per pixel: the brighter neighbours and the darker ones. Flat skin, where LBP
codes camera noise, then codes as "no edge" in both, and what is coded is structure at least
``MARGIN`` deep. Invariant to grey offsets; a gain changes only which shallow edges count. The
58 "uniform" codes (at most two 0/1 transitions around the circle) get a bin each, all others
share one. Nothing is learned: the feature is the same for people never seen.
"""

from __future__ import annotations

from functools import cache

import numpy as np

BINS = 59  # 58 uniform patterns + one for the rest
GRID = (7, 8)  # cells across, down the 64x72 aligned face (about 9 px square)
RADII = (1, 2)  # px
MARGIN = 8.0  # grey levels a neighbour must differ by to count as brighter or darker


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


def _neighbours(grey: np.ndarray, radius: int) -> tuple[np.ndarray, list[np.ndarray]]:
    """(centres, the 8 neighbours on the circle of ``radius`` sampled bilinearly) of every
    pixel at least ``radius`` from the border (each shape shrinks by 2 * radius)."""
    h, w = grey.shape
    r = radius
    g = np.pad(grey.astype(np.float32), 1, mode="edge")  # room for the bilinear +1 neighbour

    def part(oy: int, ox: int) -> np.ndarray:
        return g[1 + r + oy: 1 + h - r + oy, 1 + r + ox: 1 + w - r + ox]

    values = []
    for k in range(8):
        angle = 2.0 * np.pi * k / 8.0
        dy, dx = -r * np.sin(angle), r * np.cos(angle)
        y0, x0 = int(np.floor(dy)), int(np.floor(dx))
        fy, fx = dy - y0, dx - x0
        values.append((1 - fy) * (1 - fx) * part(y0, x0) + (1 - fy) * fx * part(y0, x0 + 1)
                      + fy * (1 - fx) * part(y0 + 1, x0) + fy * fx * part(y0 + 1, x0 + 1)
                      if fy > 1e-6 or fx > 1e-6 else part(y0, x0))
    return part(0, 0), values


def lbp_codes(grey: np.ndarray, radius: int = 1) -> np.ndarray:
    """Uniform-LBP bin of every pixel at least ``radius`` from the border."""
    centre, values = _neighbours(grey, radius)
    code = np.zeros(centre.shape, np.int32)
    for k, value in enumerate(values):
        code |= (value >= centre - 1e-3).astype(np.int32) << k
    return _uniform_table()[code]


def ltp_codes(grey: np.ndarray, radius: int = 1, margin: float = MARGIN) -> tuple[np.ndarray, np.ndarray]:
    """Uniform bins of the two LTP codes of every pixel at least ``radius`` from the border:
    neighbours brighter by ``margin`` grey levels or more, and darker by ``margin`` or more."""
    centre, values = _neighbours(grey, radius)
    brighter = np.zeros(centre.shape, np.int32)
    darker = np.zeros(centre.shape, np.int32)
    for k, value in enumerate(values):
        brighter |= (value >= centre + margin).astype(np.int32) << k
        darker |= (value <= centre - margin).astype(np.int32) << k
    table = _uniform_table()
    return table[brighter], table[darker]


def cell_histograms(bins: np.ndarray, grid: tuple[int, int] = GRID) -> np.ndarray:
    """Per-cell histograms of ``bins`` (each summing to 1), square-rooted, concatenated over
    a ``grid`` (columns, rows) of cells; length cols * rows * 59."""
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
    """The feature of one aligned grey face (float32): at each of ``RADII`` the brighter and
    the darker LTP codes' cell histograms, concatenated; length 2 * len(RADII) * 56 * 59."""
    parts = []
    for radius in RADII:
        brighter, darker = ltp_codes(aligned, radius)
        parts += [cell_histograms(brighter), cell_histograms(darker)]
    return np.concatenate(parts).astype(np.float32)
