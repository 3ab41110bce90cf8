"""The compiled kernels against the NumPy / OpenCV code they replaced (kept here as the
reference): the same output, value for value."""

import numpy as np

from appliance.estimators.shadow.kernels import merge_regions


def _merge_with_numpy(labels: np.ndarray, min_size: int, passes: int = 4) -> np.ndarray:
    """The reference: NumPy merging on the region adjacency graph."""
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


def _slow_difference_with_opencv(frame, slow, raw, threshold):
    """The reference: OpenCV passes (absdiff, multiply, transform, compare)."""
    import cv2

    diff = cv2.absdiff(frame.astype(np.float32), slow)
    distance2 = cv2.transform(cv2.multiply(diff, diff), np.ones((1, 3), np.float32))
    away = cv2.compare(distance2, threshold, cv2.CMP_GT)
    standing = cv2.bitwise_and(away, cv2.bitwise_not(cv2.compare(raw, 127, cv2.CMP_GT)))
    return away, standing


def test_compiled_slow_background_test_equals_the_opencv_passes():
    from appliance.estimators.shadow.kernels import slow_difference

    rng = np.random.default_rng(6)
    for threshold in (900.0, 400.0, 30.5):
        frame = rng.integers(0, 256, (60, 80, 3)).astype(np.uint8)
        slow = (frame + rng.normal(0, 18, frame.shape)).astype(np.float32)
        slow[:5] = frame[:5]  # exactly equal rows
        raw = rng.choice(np.array([0, 127, 255], np.uint8), (60, 80))
        away, standing = np.empty_like(raw), np.empty_like(raw)
        count = slow_difference(frame, slow, raw, threshold, away, standing)
        want_away, want_standing = _slow_difference_with_opencv(frame, slow, raw, threshold)
        np.testing.assert_array_equal(away, want_away)
        np.testing.assert_array_equal(standing, want_standing)
        assert count == np.count_nonzero(want_away) and 0 < count < away.size


def test_binary_median_equals_opencvs_median_of_a_mask():
    import cv2

    from appliance.estimators.shadow.foreground import binary_median

    rng = np.random.default_rng(7)
    for _ in range(150):
        h, w = (int(v) for v in rng.integers(1, 60, 2))
        mask = (rng.random((h, w)) < rng.uniform(0.1, 0.9)).astype(np.uint8) * 255
        for size in (3, 5, 11, 17, 21):  # 17 and 21 sum in float32 (16 bits would overflow)
            np.testing.assert_array_equal(binary_median(mask, size), cv2.medianBlur(mask, size))


def test_compiled_blue_minus_red_sums_equal_numpys():
    from appliance.estimators.shadow.kernels import blue_minus_red_sums

    rng = np.random.default_rng(8)
    for _ in range(20):
        h, w = (int(v) for v in rng.integers(1, 50, 2))
        frame = rng.integers(0, 256, (h, w, 3)).astype(np.uint8)
        background = rng.uniform(0, 255, (h, w, 3)).astype(np.float32)
        regions = rng.integers(0, 6, (h, w)).astype(np.int32)
        sums, counts = blue_minus_red_sums(frame, background, regions, 8)
        ys, xs = np.nonzero(regions)  # the reference: gather and bincount
        ratio = (frame[ys, xs].astype(np.float32) + 1.0) / (background[ys, xs] + 1.0)
        lab = regions[ys, xs]
        np.testing.assert_array_equal(sums, np.bincount(lab, ratio[:, 0] - ratio[:, 2], 8))
        np.testing.assert_array_equal(counts, np.bincount(lab, minlength=8))


def test_compiled_blob_boxes_equal_opencvs_statistics():
    import cv2

    from appliance.estimators.shadow.kernels import blob_boxes

    rng = np.random.default_rng(9)
    for _ in range(40):
        h, w = (int(v) for v in rng.integers(1, 60, 2))
        mask = (rng.random((h, w)) < rng.uniform(0.1, 0.7)).astype(np.uint8)
        labels = np.where(mask > 0, rng.integers(1, 9, (h, w)), 0).astype(np.int32)
        n, blobs, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
        boxes, region_blob = blob_boxes(blobs, labels, n, 9)
        x, y, bw, bh = stats[:, 0], stats[:, 1], stats[:, 2], stats[:, 3]
        present = stats[:, 4] > 0
        want = np.stack([x, y, x + bw - 1, y + bh - 1], axis=1)
        np.testing.assert_array_equal(boxes[present], want[present])
        reference = np.zeros(9, np.int64)
        reference[labels.ravel()] = blobs.ravel()  # fancy assignment: the last pixel's
        np.testing.assert_array_equal(region_blob, reference)


def test_compiled_square_distances_equal_numpys():
    from appliance.estimators.shadow.kernels import add_square_distances

    rng = np.random.default_rng(10)
    background = rng.uniform(0, 255, (40, 50, 3)).astype(np.float32)
    labels = rng.integers(0, 7, (40, 50)).astype(np.int32)
    y0, x0, h, w = 5, 7, 20, 30
    rebuilt = rng.uniform(0, 255, (h, w, 3)).astype(np.float32)
    take = np.array([False, True, True, False, True, True, True])
    skip = rng.random((h, w)) < 0.3
    for band in (np.zeros((0, 0), bool), skip):
        sums, counts = np.zeros(7), np.zeros(7, np.int64)
        add_square_distances(rebuilt, background, labels, y0, x0, take, band, sums, counts)
        sub = labels[y0:y0 + h, x0:x0 + w]  # the reference: mask, gather and bincount
        pick = take[sub] & ~(skip if band.size else np.zeros((h, w), bool))
        sq = ((rebuilt[pick] - background[y0:y0 + h, x0:x0 + w][pick]) ** 2).sum(axis=1)
        np.testing.assert_array_equal(sums, np.bincount(sub[pick], sq, 7))
        np.testing.assert_array_equal(counts, np.bincount(sub[pick], minlength=7))


def test_compiled_squared_differences_equal_numpys():
    from appliance.estimators.shadow.kernels import squared_differences

    rng = np.random.default_rng(11)
    for h, w in ((41, 60), (40, 61), (2, 2), (3, 5)):
        frame = rng.integers(0, 256, (h, w, 3)).astype(np.uint8)
        background = rng.uniform(0, 255, (h, w, 3)).astype(np.float32)
        near = (rng.random(((h + 1) // 2, (w + 1) // 2)) < 0.4).astype(np.uint8)
        away = near == 0  # the reference: strided copy and boolean gathers
        diff = frame[::2, ::2].astype(np.float32)[away] - background[::2, ::2][away]
        got = squared_differences(frame, background, near, 2)
        np.testing.assert_array_equal(got, diff * diff)
        assert len(got) == 0 or got.mean() == (diff * diff).mean()


def _agreement_with_numpy(fx, fy, bx, by, labels, inside, g_min, f_min, flat, count):
    """The reference: per-pixel agreement on the gathered pixels and bincount."""
    lab = labels[inside]
    fx, fy, bx, by = fx[inside], fy[inside], bx[inside], by[inside]
    mf, mb = np.hypot(fx, fy), np.hypot(bx, by)
    strong_b = mb > g_min
    cos = (fx * bx + fy * by) / np.maximum(mf * mb, 1e-6)
    agree = np.where(strong_b & (mf > f_min), cos, 0.0)
    agree = np.where(~strong_b & (mf <= g_min), flat, agree)
    return np.bincount(lab, agree, count), np.bincount(lab, minlength=count)


def test_compiled_agreement_sums_equal_numpys():
    from appliance.estimators.shadow.kernels import agreement_sums

    rng = np.random.default_rng(12)
    g_min, f_min = 6.0 / 1.7, 1.5 / 1.7  # not float32 numbers: compared as NumPy compares them
    for trial in range(20):
        h, w = (int(v) for v in rng.integers(1, 50, 2))
        fx, fy, bx, by = (rng.normal(0, 4, (h, w)).astype(np.float32) for _ in range(4))
        bx[::3] = np.float32(g_min)  # magnitudes exactly at the thresholds
        by[::3] = 0.0
        fx[::4], fy[::4] = np.float32(f_min), 0.0
        fx[::5], fy[::5], bx[::5], by[::5] = 0.0, 0.0, 0.0, 0.0  # zero magnitudes
        labels = rng.integers(0, 5, (h, w)).astype(np.int32)
        inside = (labels > 0) & (rng.random((h, w)) < 0.8)
        flat = 1.0 if trial % 2 else 0.3
        sums, counts = agreement_sums(fx, fy, bx, by, labels, inside, g_min, f_min, flat, 5)
        want_sums, want_counts = _agreement_with_numpy(fx, fy, bx, by, labels, inside, g_min, f_min, flat, 5)
        np.testing.assert_array_equal(sums, want_sums)
        np.testing.assert_array_equal(counts, want_counts)
