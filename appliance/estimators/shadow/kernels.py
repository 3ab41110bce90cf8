"""Compiled kernels of the colour segmentation (numba): Javed's online K-means approximation of
EM (``javed.cluster_colours``) in one pass over the pixels instead of per-batch array passes,
the per-cluster connected components in one pass (``label_clusters``) and the merging of small
regions on the region adjacency graph (``merge_regions``); and the foreground's test against
its slow background in one pass over the frame (``slow_difference``) and the skylight test's
per-region sums (``blue_minus_red_sums``) and CS's blob boxes and per-region sums
(``blob_boxes``, ``add_square_distances``), the variance normaliser's differences
(``squared_differences``); and the correlation's per-region sums (``agreement_sums``).

The algorithm is the same: pixels in batches of ``batch``; each batch is first assigned to the
nearest current mean within ``radius2`` (squared DN); the leftovers seed new clusters one at a
time, each taking the leftovers within ``radius2`` of its seed; the means are then the running
means of all members so far; ``passes`` Lloyd passes (nearest mean, no radius) refine.

All are compiled ``nogil``: ``shadow segment``'s reading thread and its classifying thread run
their kernels side by side.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True, error_model="numpy")
def _nearest(p: np.ndarray, means: np.ndarray, k: int) -> tuple[int, float]:
    best, best_d = -1, np.inf
    for j in range(k):
        d = (p[0] - means[j, 0]) ** 2 + (p[1] - means[j, 1]) ** 2 + (p[2] - means[j, 2]) ** 2
        if d < best_d:
            best, best_d = j, d
    return best, best_d


@njit(cache=True, nogil=True, error_model="numpy")
def _means(sums: np.ndarray, counts: np.ndarray, k: int) -> np.ndarray:
    means = np.empty((k, 3))
    for j in range(k):
        for c in range(3):
            means[j, c] = sums[j, c] / max(counts[j], 1)
    return means


@njit(cache=True, nogil=True, error_model="numpy")
def cluster(colours: np.ndarray, radius2: float, batch: int, passes: int) -> np.ndarray:
    """N cluster ids (int32) of the N x 3 float32 ``colours``."""
    n = colours.shape[0]
    ids = np.empty(n, np.int32)
    cap = 16
    sums = np.zeros((cap, 3))
    counts = np.zeros(cap, np.int64)
    k = 0
    for start in range(0, n, batch):
        stop = min(n, start + batch)
        fixed = k  # the batch is assigned to the means as they were before it
        means = _means(sums, counts, k)
        for i in range(start, stop):
            ids[i] = -1
            if fixed:
                j, d = _nearest(colours[i], means, fixed)
                if d < radius2:
                    ids[i] = j
        for i in range(start, stop):  # leader seeding among the leftovers
            if ids[i] >= 0:
                continue
            if k == cap:
                cap *= 2
                grown_s, grown_c = np.zeros((cap, 3)), np.zeros(cap, np.int64)
                grown_s[:k], grown_c[:k] = sums[:k], counts[:k]
                sums, counts = grown_s, grown_c
            ids[i] = k
            for t in range(i + 1, stop):
                if ids[t] < 0:
                    d = 0.0
                    for c in range(3):
                        diff = colours[t, c] - colours[i, c]
                        d += diff * diff
                    if d < radius2:
                        ids[t] = k
            k += 1
        for i in range(start, stop):
            for c in range(3):
                sums[ids[i], c] += colours[i, c]
            counts[ids[i]] += 1
    for _ in range(passes):
        means = _means(sums, counts, k)
        for i in range(n):
            ids[i] = _nearest(colours[i], means, k)[0]
        sums[:k] = 0.0
        counts[:k] = 0
        for i in range(n):
            for c in range(3):
                sums[ids[i], c] += colours[i, c]
            counts[ids[i]] += 1
    return ids


def warm_up() -> None:
    """Compile (or load from numba's cache) the kernels now, not inside the first frame's step."""
    cluster(np.zeros((2, 3), np.float32), 1.0, 1024, 1)
    label_clusters(np.zeros(1, np.int64), np.zeros(1, np.int64), np.zeros(1, np.int32), 1, 1)
    merge_regions(np.ones((1, 2), np.int32), 1, 1)
    one = np.zeros((1, 1), np.uint8)
    slow_difference(np.zeros((1, 1, 3), np.uint8), np.zeros((1, 1, 3), np.float32), one, 1.0, one, one.copy())
    blue_minus_red_sums(np.zeros((1, 1, 3), np.uint8), np.zeros((1, 1, 3), np.float32),
                        np.ones((1, 1), np.int32), 2)
    blob_boxes(np.ones((1, 1), np.int32), np.ones((1, 1), np.int32), 2, 2)
    add_square_distances(np.zeros((1, 1, 3), np.float32), np.zeros((1, 1, 3), np.float32),
                         np.ones((1, 1), np.int32), 0, 0, np.ones(2, np.bool_), np.zeros((0, 0), np.bool_),
                         np.zeros(2), np.zeros(2, np.int64))
    squared_differences(np.zeros((2, 2, 3), np.uint8), np.zeros((2, 2, 3), np.float32), one, 2)
    grid = np.zeros((1, 1), np.float32)
    agreement_sums(grid, grid, grid, grid, np.ones((1, 1), np.int32), np.ones((1, 1), np.bool_),
                   1.0, 1.0, 1.0, 2)


@njit(cache=True, nogil=True)
def _root(parent: np.ndarray, i: int) -> int:
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i


@njit(cache=True, nogil=True)
def label_clusters(ys: np.ndarray, xs: np.ndarray, ids: np.ndarray, h: int, w: int) -> np.ndarray:
    """Region label (1, 2, ...) of each pixel: the 8-connected components of each cluster, the
    clusters in id order and each cluster's components numbered as ``cv2.connectedComponents``
    numbers them on the cluster's own bounding-box patch (by their first 2 x 2 block, blocks in
    raster order from the patch's corner). ``ys``, ``xs`` < ``h``, ``w``."""
    n, k = len(ys), int(ids.max()) + 1
    y0 = np.full(k, h, np.int64)
    x0 = np.full(k, w, np.int64)
    cid = np.full(h * w, -1, np.int64)
    for i in range(n):
        c = ids[i]
        y0[c] = min(y0[c], ys[i])
        x0[c] = min(x0[c], xs[i])
        cid[ys[i] * w + xs[i]] = c
    parent = np.arange(h * w)
    for i in range(n):
        y, x = ys[i], xs[i]
        p, c = y * w + x, cid[y * w + x]
        for dy, dx in ((0, -1), (-1, -1), (-1, 0), (-1, 1)):
            yy, xx = y + dy, x + dx
            if yy >= 0 and 0 <= xx < w and cid[yy * w + xx] == c:
                a, b = _root(parent, p), _root(parent, yy * w + xx)
                if a != b:
                    parent[max(a, b)] = min(a, b)
    first = np.full(h * w, np.iinfo(np.int64).max, np.int64)
    roots = np.empty(n, np.int64)
    blocks = (w + 1) // 2 + 1
    for i in range(n):
        c = ids[i]
        r = _root(parent, ys[i] * w + xs[i])
        roots[i] = r
        key = c * (h * blocks) + ((ys[i] - y0[c]) // 2) * blocks + (xs[i] - x0[c]) // 2
        first[r] = min(first[r], key)
    order = np.argsort(first[roots], kind="mergesort")
    number = np.zeros(h * w, np.int32)
    out = np.empty(n, np.int32)
    last = -1
    label = 0
    for j in range(n):
        i = order[j]
        r = roots[i]
        if number[r] == 0:
            if first[r] != last:
                label += 1
                last = first[r]
            number[r] = label
        out[i] = number[r]
    return out


@njit(cache=True, nogil=True)
def _region_pairs(labels: np.ndarray, n: int) -> np.ndarray:
    """Sorted distinct codes min * n + max of the 4-adjacent pairs of different regions."""
    h, w = labels.shape
    codes = np.empty(2 * h * w, np.int64)
    m = 0
    for y in range(h):
        for x in range(w):
            a = labels[y, x]
            if a == 0:
                continue
            for yy, xx in ((y, x + 1), (y + 1, x)):
                if yy < h and xx < w:
                    b = labels[yy, xx]
                    if b > 0 and b != a:
                        codes[m] = min(a, b) * n + max(a, b)
                        m += 1
    ordered = np.sort(codes[:m])
    keep = 0
    for i in range(m):
        if i == 0 or ordered[i] != ordered[i - 1]:
            ordered[keep] = ordered[i]
            keep += 1
    return ordered[:keep]


@njit(cache=True, nogil=True)
def _merge_step(src: np.ndarray, dst: np.ndarray, target: np.ndarray, sizes: np.ndarray,
                small: np.ndarray) -> tuple[bool, np.ndarray]:
    """One merging pass: each small region's move to its largest neighbour (only into a larger
    region, ties to the higher label; among equal candidates the last pair in order), chains
    followed 2^8 steps. Returns (whether any small region had a neighbour, the new target)."""
    n = len(sizes)
    best = np.zeros(n, np.int64)
    moved = False
    for e in range(len(src)):
        s, d = target[src[e]], target[dst[e]]
        if s != d and small[s]:
            moved = True
            best[s] = max(best[s], sizes[d])
    if not moved:
        return False, target
    step = np.arange(n)
    for e in range(len(src)):
        s, d = target[src[e]], target[dst[e]]
        if s != d and small[s] and sizes[d] == best[s] and \
                (sizes[d] > sizes[s] or (sizes[d] == sizes[s] and d > s)):
            step[s] = d
    for _ in range(8):
        step = step[step]
    return True, step[target]


@njit(cache=True, nogil=True)
def merge_regions(labels: np.ndarray, min_size: int, passes: int) -> np.ndarray:
    """Regions (int32 label image, 0 = none) smaller than ``min_size`` px merged into their
    largest 4-neighbour on the region adjacency graph, at most ``passes`` rounds; the result
    numbered 1, 2, ... in the order of the surviving labels (``javed.merge_small_regions``)."""
    h, w = labels.shape
    n = labels.max() + 1
    base = np.zeros(n, np.int64)
    for y in range(h):
        for x in range(w):
            base[labels[y, x]] += 1
    base[0] = 0
    sizes = base.copy()
    codes = _region_pairs(labels, n)
    src = np.concatenate((codes // n, codes % n))
    dst = np.concatenate((codes % n, codes // n))
    target = np.arange(n)
    for _ in range(passes):
        small = (sizes > 0) & (sizes < min_size)
        if not small.any() or len(codes) == 0:
            break
        moved, target = _merge_step(src, dst, target, sizes, small)
        if not moved:
            break
        sizes = np.zeros(n, np.int64)
        for i in range(n):
            sizes[target[i]] += base[i]
    lookup = np.zeros(n, np.int32)
    for y in range(h):
        for x in range(w):
            lookup[target[labels[y, x]]] = 1
    label = 0
    for i in range(1, n):
        if lookup[i]:
            label += 1
            lookup[i] = label
    lookup[0] = 0
    out = np.empty((h, w), np.int32)
    for y in range(h):
        for x in range(w):
            out[y, x] = lookup[target[labels[y, x]]]
    return out


@njit(cache=True, nogil=True)
def slow_difference(frame: np.ndarray, slow: np.ndarray, raw: np.ndarray, threshold: float,
                    away: np.ndarray, standing: np.ndarray) -> int:
    """One pass of the slow background's test (``foreground.Foreground``): ``away`` = 255 where
    the squared distance over B, G, R of the uint8 ``frame`` from the float32 ``slow`` exceeds
    ``threshold`` (float32 arithmetic, summed B, G, R: the values of cv2.absdiff, multiply and
    transform), ``standing`` = 255 where away and the subtractor's ``raw`` mask <= 127 (both
    written, uint8); returns the number of away pixels."""
    h, w = raw.shape
    limit = np.float32(threshold)
    count = 0
    for y in range(h):
        for x in range(w):
            distance2 = np.float32(0.0)
            for c in range(3):
                d = np.float32(frame[y, x, c]) - slow[y, x, c]
                distance2 = distance2 + d * d
            if distance2 > limit:
                count += 1
                away[y, x] = 255
                standing[y, x] = 255 if raw[y, x] <= 127 else 0
            else:
                away[y, x] = 0
                standing[y, x] = 0
    return count


@njit(cache=True, nogil=True)
def blue_minus_red_sums(frame: np.ndarray, background: np.ndarray, regions: np.ndarray,
                        count: int) -> tuple[np.ndarray, np.ndarray]:
    """Per region label (< ``count``): the sum over its pixels of the blue minus the red ratio
    (frame + 1) / (background + 1) (float32 per pixel, summed in float64 in raster order, as
    ``np.bincount`` sums them) and its pixel count; uint8 BGR ``frame``, float32 ``background``."""
    sums = np.zeros(count)
    counts = np.zeros(count, np.int64)
    one = np.float32(1.0)
    h, w = regions.shape
    for y in range(h):
        for x in range(w):
            label = regions[y, x]
            if label == 0:
                continue
            blue = (np.float32(frame[y, x, 0]) + one) / (background[y, x, 0] + one)
            red = (np.float32(frame[y, x, 2]) + one) / (background[y, x, 2] + one)
            sums[label] += np.float64(blue - red)
            counts[label] += 1
    return sums, counts


@njit(cache=True, nogil=True)
def blob_boxes(blobs: np.ndarray, labels: np.ndarray, blob_count: int,
               count: int) -> tuple[np.ndarray, np.ndarray]:
    """For the CS step: each blob's box (x0, y0, x1, y1 inclusive; empty: x1 < x0) in the
    ``blobs`` label image and each region's blob (that of its last pixel in raster order, as
    NumPy's fancy assignment leaves it), from same-shaped label images."""
    h, w = blobs.shape
    boxes = np.empty((blob_count, 4), np.int64)
    for b in range(blob_count):
        boxes[b, 0], boxes[b, 1], boxes[b, 2], boxes[b, 3] = w, h, -1, -1
    region_blob = np.zeros(count, np.int64)
    for y in range(h):
        for x in range(w):
            b = blobs[y, x]
            boxes[b, 0], boxes[b, 1] = min(boxes[b, 0], x), min(boxes[b, 1], y)
            boxes[b, 2], boxes[b, 3] = max(boxes[b, 2], x), max(boxes[b, 3], y)
            region_blob[labels[y, x]] = b
    return boxes, region_blob


@njit(cache=True, nogil=True)
def add_square_distances(rebuilt: np.ndarray, background: np.ndarray, labels: np.ndarray,
                         y0: int, x0: int, take: np.ndarray, skip: np.ndarray,
                         sums: np.ndarray, counts: np.ndarray) -> None:
    """Add, per region label flagged in ``take``, the squared B, G, R distance (float32, summed
    B + G then R, as NumPy's ``((a - b) ** 2).sum(axis=1)``) of the float32 crop ``rebuilt``
    from ``background`` (the whole image; the crop starts at ``y0``, ``x0``) to ``sums``
    (float64, in raster order, as ``np.bincount``) and its pixels to ``counts``; pixels set in
    ``skip`` (the crop's shape, or 0 x 0: none) are left out."""
    h, w = rebuilt.shape[:2]
    masked = skip.shape[0] > 0
    for y in range(h):
        for x in range(w):
            label = labels[y0 + y, x0 + x]
            if not take[label] or (masked and skip[y, x]):
                continue
            d0 = rebuilt[y, x, 0] - background[y0 + y, x0 + x, 0]
            d1 = rebuilt[y, x, 1] - background[y0 + y, x0 + x, 1]
            d2 = rebuilt[y, x, 2] - background[y0 + y, x0 + x, 2]
            sums[label] += np.float64((d0 * d0 + d1 * d1) + d2 * d2)
            counts[label] += 1


@njit(cache=True, nogil=True)
def squared_differences(frame: np.ndarray, background: np.ndarray, near: np.ndarray, step: int) -> np.ndarray:
    """N x 3 float32 squared differences frame - background (uint8 and float32 BGR) of the
    pixels (step * i, step * j) where ``near[i, j]`` is 0, in raster order (the values and
    order of ``((frame[::step, ::step].astype(float32) - background[::step, ::step])[near == 0]) ** 2``)."""
    h, w = near.shape
    out = np.empty((h * w, 3), np.float32)
    n = 0
    for i in range(h):
        for j in range(w):
            if near[i, j]:
                continue
            for c in range(3):
                d = np.float32(frame[step * i, step * j, c]) - background[step * i, step * j, c]
                out[n, c] = d * d
            n += 1
    return out[:n]


@njit(cache=True, nogil=True)
def agreement_sums(fx: np.ndarray, fy: np.ndarray, bx: np.ndarray, by: np.ndarray, labels: np.ndarray,
                   inside: np.ndarray, gradient_min: float, frame_gradient_min: float,
                   flat_agreement: float, count: int) -> tuple[np.ndarray, np.ndarray]:
    """Per region label (< ``count``), the sum over its ``inside`` pixels of the gradient
    direction agreement of ``javed.region_correlation`` (float32 per pixel from the float32
    derivatives of frame f and background b, thresholds in float32 as NumPy compares them,
    summed in float64 in raster order as ``np.bincount``) and the pixel count."""
    sums = np.zeros(count)
    counts = np.zeros(count, np.int64)
    g_min, f_min = np.float32(gradient_min), np.float32(frame_gradient_min)
    flat, zero, tiny = np.float32(flat_agreement), np.float32(0.0), np.float32(1e-6)
    h, w = labels.shape
    for y in range(h):
        for x in range(w):
            if not inside[y, x]:
                continue
            mf = np.hypot(fx[y, x], fy[y, x])
            mb = np.hypot(bx[y, x], by[y, x])
            agree = zero
            if mb > g_min:
                if mf > f_min:
                    agree = (fx[y, x] * bx[y, x] + fy[y, x] * by[y, x]) / max(mf * mb, tiny)
            elif mf <= g_min:
                agree = flat
            label = labels[y, x]
            sums[label] += np.float64(agree)
            counts[label] += 1
    return sums, counts
