"""Beyond the paper, each switchable: mask post-processing and the sun-direction test."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from appliance.estimators.shadow import BACKGROUND, OBJECT, SHADOW
from appliance.estimators.shadow.foreground import binary_median
from appliance.estimators.shadow.javed import nonzero_in_box
from appliance.estimators.shadow.kernels import blue_minus_red_sums


@dataclass(frozen=True, slots=True)
class PostConfig:
    """``speckle_min`` px: foreground blobs smaller than this become background (0 = off);
    ``fill_holes``: background or shadow pixels enclosed by object become object;
    ``smooth`` odd px: median filter of the object and foreground masks (0 = off);
    ``shadow_direction_deg``: image direction (x right, y down) from an object to its cast
    shadow, from the sun's position; a shadow region lying on the sun's side of its blob's
    object part becomes object (None = off); ``sun_margin`` px of tolerance;
    ``skylight_test``: a region lit by the sky alone gets bluer, so a shadow region whose mean
    blue ratio (frame / background) falls below its red ratio by more than
    ``skylight_tolerance`` becomes object."""

    speckle_min: int = 0
    fill_holes: bool = False
    smooth: int = 0
    shadow_direction_deg: float | None = None
    sun_margin: float = 2.0
    skylight_test: bool = False
    skylight_tolerance: float = 0.02


def postprocess(labels: np.ndarray, config: PostConfig) -> np.ndarray:
    """Apply the switched-on steps to a CDnet-coded label image. They run on the foreground's
    box plus a margin of background (the same result as on the whole frame: no step reaches
    further than the smoothing radius from a foreground pixel)."""
    steps = config.smooth > 1 or config.speckle_min > 0 or config.fill_holes
    x, y, w, h = cv2.boundingRect((labels > 0).view(np.uint8))
    if not steps or not (w and h):
        return labels
    pad = max(config.smooth, 0) // 2 + 2
    crop = (slice(max(y - pad, 0), y + h + pad), slice(max(x - pad, 0), x + w + pad))
    out = labels.copy()
    out[crop] = _post_steps(labels[crop], config)
    return out


def _post_steps(labels: np.ndarray, config: PostConfig) -> np.ndarray:
    out = labels
    if config.smooth > 1:
        out = _smooth(out, config.smooth)
    if config.speckle_min > 0:
        out = _remove_speckle(out, config.speckle_min)
    if config.fill_holes:
        out = _fill_object_holes(out)
    return out


def _smooth(labels: np.ndarray, size: int) -> np.ndarray:
    fg = binary_median((labels > 0).view(np.uint8) * np.uint8(255), size) > 0
    obj = binary_median((labels == OBJECT).view(np.uint8) * np.uint8(255), size) > 0
    out = np.full(labels.shape, BACKGROUND, np.uint8)
    out[fg] = SHADOW
    out[fg & obj] = OBJECT
    return out


def _remove_speckle(labels: np.ndarray, min_size: int) -> np.ndarray:
    # plain components and a bincount: OpenCV's per-component statistics cost 5x more here
    count, comp = cv2.connectedComponents((labels > 0).view(np.uint8), connectivity=8)
    small = np.bincount(comp.ravel(), minlength=count) < min_size
    small[0] = False
    out = labels.copy()
    if small.any():
        out[small[comp]] = BACKGROUND
    return out


def _fill_object_holes(labels: np.ndarray) -> np.ndarray:
    obj = (labels == OBJECT).astype(np.uint8)
    h, w = obj.shape
    flood = np.zeros((h + 2, w + 2), np.uint8)
    flood[1:-1, 1:-1] = obj
    reach = flood.copy()
    cv2.floodFill(reach, np.zeros((h + 4, w + 4), np.uint8), (0, 0), 2)
    holes = reach[1:-1, 1:-1] == 0
    out = labels.copy()
    out[holes] = OBJECT
    return out


def sun_side_test(labels: np.ndarray, regions: np.ndarray, is_shadow: np.ndarray,
                  direction_deg: float, margin: float) -> np.ndarray:
    """Flip to False the shadow regions whose centroid lies against ``direction_deg`` from the
    centroid of the object pixels of their foreground blob. ``regions`` is the region label
    image, ``is_shadow`` the per-region decision (index = region label)."""
    d = np.array([np.cos(np.deg2rad(direction_deg)), np.sin(np.deg2rad(direction_deg))])
    _, blobs = cv2.connectedComponents((labels > 0).view(np.uint8), connectivity=8)
    ys, xs = np.nonzero(labels == OBJECT)
    if len(ys) == 0:
        return is_shadow
    nblob = int(blobs.max()) + 1
    b = blobs[ys, xs]
    n_obj = np.bincount(b, minlength=nblob)
    cx = np.bincount(b, xs, nblob) / np.maximum(n_obj, 1)
    cy = np.bincount(b, ys, nblob) / np.maximum(n_obj, 1)
    ry, rx = nonzero_in_box(regions)
    r = regions[ry, rx]
    nreg = len(is_shadow)
    n_reg = np.maximum(np.bincount(r, minlength=nreg), 1)
    rcx, rcy = np.bincount(r, rx, nreg) / n_reg, np.bincount(r, ry, nreg) / n_reg
    rblob = np.zeros(nreg, np.int64)
    rblob[r] = blobs[ry, rx]
    along = (rcx - cx[rblob]) * d[0] + (rcy - cy[rblob]) * d[1]
    against = (n_obj[rblob] > 0) & (along < -margin)
    out = is_shadow.copy()
    out[against] = False
    return out


def skylight_test(frame: np.ndarray, background: np.ndarray, regions: np.ndarray,
                  is_shadow: np.ndarray, tolerance: float) -> np.ndarray:
    """Flip to False the shadow regions that got redder rather than bluer (BGR images): per
    region, the mean of blue minus red ratio (frame + 1) / (background + 1) below -tolerance
    (one compiled pass over the regions' box, ``kernels.blue_minus_red_sums``)."""
    x, y, w, h = cv2.boundingRect((regions != 0).view(np.uint8))
    if not (w and h):
        return is_shadow
    box = (slice(y, y + h), slice(x, x + w))
    sums, n = blue_minus_red_sums(np.ascontiguousarray(frame[box]), np.ascontiguousarray(background[box]),
                                  np.ascontiguousarray(regions[box]), len(is_shadow))
    blue_minus_red = sums / np.maximum(n, 1)
    return is_shadow & ~(blue_minus_red < -tolerance)


@dataclass(frozen=True, slots=True)
class LightConfig:
    """Use of the expected shadow / lit ratio (``light.Light``), when one is known.
    ``gamma`` turns the illumination's linear ratio into a pixel-value ratio; the distance of a
    region is the RMS over B, G, R of ln(mean frame / background ratio) - ln(expected);
    ``reject_distance``: a shadow region farther than this becomes object; ``accept_distance``:
    an object candidate region nearer than this whose correlation exceeds ``accept_corr_min``
    becomes shadow (None = off)."""

    gamma: float = 2.2
    reject_distance: float | None = None
    accept_distance: float | None = None
    accept_corr_min: float = 0.0
    learn: bool = False  # no light given: use the median ratio of the regions labelled shadow so far
    learn_regions: int = 20  # ... once this many have been seen (the last 20x this many are kept)


def region_ratios(frame: np.ndarray, background: np.ndarray,
                  regions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per region (index = label): mean frame / background ratio (B, G, R) and pixel count."""
    count = int(regions.max()) + 1
    ys, xs = nonzero_in_box(regions)
    if len(ys) == 0:
        return np.ones((count, 3)), np.zeros(count, np.int64)
    lab = regions[ys, xs]
    ratio = (frame[ys, xs].astype(np.float32) + 1.0) / (background[ys, xs] + 1.0)
    n = np.bincount(lab, minlength=count)
    means = np.stack([np.bincount(lab, ratio[:, c], count) for c in range(3)], axis=1)
    return means / np.maximum(n, 1)[:, None], n


def ratio_distance(frame: np.ndarray, background: np.ndarray, regions: np.ndarray,
                   expected_bgr: tuple[float, float, float]) -> np.ndarray:
    """Per region (index = label), RMS over channels of ln(mean ratio) - ln(expected)."""
    means, n = region_ratios(frame, background, regions)
    diff = np.log(np.maximum(means, 1e-3)) - np.log(np.asarray(expected_bgr))[None, :]
    distance = np.sqrt((diff * diff).mean(axis=1))
    distance[n == 0] = np.inf
    return distance
