"""The compiled kernels against the NumPy / OpenCV code they replaced (kept here as the
reference): the same output, value for value."""

import numpy as np

from appliance.estimators.shadow.kernels import merge_regions


def _merge_with_numpy(labels: np.ndarray, min_size: int, passes: int = 4) -> np.ndarray:
    """The reference: round 3's NumPy merging on the region adjacency graph."""
    n = int(labels.max()) + 1
    base = np.bincount(labels.ravel(), minlength=n).astype(np.int64)
    base[0] = 0
    sizes = base.copy()
    pairs = []
    for a, b in ((labels[:, :-1], labels[:, 1:]), (labels[:-1, :], labels[1:, :])):
        touch = (a != b) & (a > 0) & (b > 0)
        ta, tb = a[touch], b[touch]
        pairs.append(np.minimum(ta, tb).astype(np.int64) * n + np.maximum(ta, tb))
    codes = np.unique(np.concatenate(pairs))
    src0, dst0 = codes // n, codes % n
    target = np.arange(n)
    for _ in range(passes):
        small = (sizes > 0) & (sizes < min_size)
        if not small.any() or len(src0) == 0:
            break
        src, dst = target[np.concatenate([src0, dst0])], target[np.concatenate([dst0, src0])]
        keep = (src != dst) & small[src]
        if not keep.any():
            break
        src, dst = src[keep], dst[keep]
        best = np.zeros(n, np.int64)
        np.maximum.at(best, src, sizes[dst])
        pick = sizes[dst] == best[src]
        src, dst = src[pick], dst[pick]
        ok = (sizes[dst] > sizes[src]) | ((sizes[dst] == sizes[src]) & (dst > src))
        step = np.arange(n)
        step[src[ok]] = dst[ok]
        for _ in range(8):
            step = step[step]
        target = step[target]
        sizes = np.bincount(target, weights=base, minlength=n).astype(np.int64)
    merged = target[labels]
    present = np.bincount(merged.ravel()) > 0
    lookup = np.zeros(len(present), np.int32)
    nonzero = np.flatnonzero(present[1:]) + 1
    lookup[nonzero] = np.arange(1, len(nonzero) + 1, dtype=np.int32)
    return lookup[merged]


def _random_regions(rng: np.random.Generator) -> np.ndarray:
    """Blocky regions of many sizes with holes (label 0) and unused label numbers."""
    h, w = (int(v) for v in rng.integers(2, 70, 2))
    cell = int(rng.integers(1, 6))
    coarse = rng.integers(0, int(rng.integers(2, 40)), (h // cell + 1, w // cell + 1))
    labels = np.kron(coarse, np.ones((cell, cell), np.int64))[:h, :w]
    labels[rng.random((h, w)) < rng.uniform(0.0, 0.3)] = 0
    return labels.astype(np.int32)


def test_compiled_merging_equals_the_numpy_reference():
    rng = np.random.default_rng(5)
    for trial in range(300):
        labels = _random_regions(rng)
        min_size = int(rng.integers(1, 60))
        passes = int(rng.integers(1, 6)) if trial % 3 else 4
        np.testing.assert_array_equal(merge_regions(labels, min_size, passes),
                                      _merge_with_numpy(labels, min_size, passes))


def test_compiled_merging_of_ties_and_chains():
    # a 1-px region between two 4-px regions (tie: the higher label), and a chain 3 -> 2 -> 1
    labels = np.array([[1, 1, 1, 1, 3, 2, 2, 2, 2]], np.int32)
    np.testing.assert_array_equal(merge_regions(labels, 2, 4), _merge_with_numpy(labels, 2, 4))
    chain = np.array([[1] * 9 + [2] * 3 + [3]], np.int32)
    np.testing.assert_array_equal(merge_regions(chain, 5, 4), np.ones((1, 13), np.int32))
    np.testing.assert_array_equal(merge_regions(np.zeros((3, 4), np.int32), 5, 4), np.zeros((3, 4), np.int32))
