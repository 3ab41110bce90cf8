"""Javed's statistical segmentation of shadow candidates (paper 02, section 2.1).

Foreground pixels darker than the background are candidates. They are colour-segmented by the
K-means approximation of EM: a pixel joins the nearest of the K Gaussians (common covariance
sigma^2 I) when its Mahalanobis distance is below a threshold, otherwise it seeds a new one;
each mean is the running mean of its members (eq. 1). Segments are split into connected
components, small ones merged into their largest neighbour, and each region gets the
correlation of gradient direction (eq. 2) between frame and background.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from appliance.estimators.shadow.kernels import agreement_sums, cluster, label_clusters, merge_regions


@dataclass(frozen=True, slots=True)
class JavedConfig:
    """``darker_margin`` DN the frame's luminance must lie below the background's;
    ``sigma`` DN fixed colour standard deviation; ``mahalanobis`` new-cluster distance (in sigma);
    ``batch`` pixels assigned per step of the online clustering; ``min_region`` px: smaller
    segments are merged into their largest neighbour; ``gradient_min`` DN/px: gradients weaker
    than this (after undoing the region's darkening) carry no direction."""

    darker_margin: float = 0.0
    sigma: float = 8.0
    mahalanobis: float = 3.0
    batch: int = 1024
    kmeans_passes: int = 1
    min_region: int = 40
    gradient_min: float = 6.0
    frame_gradient_min: float = 1.5
    cluster_on: str = "colour"
    interior_only: bool = True
    flat_agreement: float = 1.0


_THIRDS = np.full((1, 3), 1.0 / 3.0, np.float32)


def nonzero_in_box(image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``np.nonzero`` of a 2-D image, searched inside its bounding box of non-zero pixels only
    (the foreground is a few per cent of a frame; a full-frame search costs 0.2-0.4 ms)."""
    x, y, w, h = cv2.boundingRect((image != 0).view(np.uint8))
    ys, xs = np.nonzero(image[y:y + h, x:x + w])
    return ys + y, xs + x


def luminance(image: np.ndarray) -> np.ndarray:
    """Mean of the three channels (float32)."""
    return cv2.transform(np.ascontiguousarray(image, dtype=np.float32), _THIRDS)


def candidates(frame: np.ndarray, background: np.ndarray, foreground: np.ndarray,
               config: JavedConfig) -> np.ndarray:
    """Foreground pixels darker than the background (boolean mask)."""
    out = np.zeros(foreground.shape, bool)
    x, y, w, h = cv2.boundingRect(foreground.astype(np.uint8))  # only the foreground's box
    if w and h:
        box = (slice(y, y + h), slice(x, x + w))
        darker = luminance(frame[box]) < luminance(background[box]) - config.darker_margin
        out[box] = foreground[box] & darker
    return out


def cluster_colours(colours: np.ndarray, config: JavedConfig) -> np.ndarray:
    """Online K-means with a Mahalanobis threshold on N x 3 colours; returns N cluster ids.

    Pixels are taken in batches: each batch is assigned to the current means; the pixels left
    over seed new clusters one at a time (leader clustering); the means are then the running
    means of all members so far (eq. 1 applied to the whole batch). Optional Lloyd passes refine.
    The loop is compiled (``kernels.cluster``).
    """
    if len(colours) == 0:
        return np.empty(0, np.int32)
    radius2 = float((config.mahalanobis * config.sigma) ** 2)
    return cluster(np.ascontiguousarray(colours, dtype=np.float32), radius2, int(config.batch),
                   int(config.kmeans_passes))


def segment_regions(frame: np.ndarray, mask: np.ndarray, config: JavedConfig,
                    background: np.ndarray | None = None) -> np.ndarray:
    """Label image (int32, 0 = not a candidate) of colour-segmented, connected, merged regions.

    ``cluster_on="colour"`` clusters the frame's colours (the paper); ``"ratio"`` (beyond the
    paper) clusters the per-channel frame/background ratios in percent, which a cast shadow
    keeps nearly constant over any ground."""
    ys, xs = nonzero_in_box(mask)
    labels = np.zeros(mask.shape, np.int32)
    if len(ys) == 0:
        return labels
    features = frame[ys, xs].astype(np.float32)
    if config.cluster_on == "ratio" and background is not None:
        features = 100.0 * (features + 1.0) / (background[ys, xs] + 1.0)
    colour_ids = cluster_colours(features, config)
    # each cluster's 8-connected components, numbered as cv2.connectedComponents would on each
    # cluster's own patch, in one compiled pass over the foreground's box
    y0, x0 = int(ys.min()), int(xs.min())
    h, w = int(ys.max()) - y0 + 1, int(xs.max()) - x0 + 1
    patch = np.zeros((h, w), np.int32)
    patch[ys - y0, xs - x0] = label_clusters(ys - y0, xs - x0, colour_ids, h, w)
    # small regions merged on the same box (merge_small_regions without its search for it)
    labels[y0:y0 + h, x0:x0 + w] = merge_regions(patch, config.min_region, 4)
    return labels


def merge_small_regions(labels: np.ndarray, min_size: int, passes: int = 4) -> np.ndarray:
    """Merge regions smaller than ``min_size`` px into their largest 4-neighbour region, on the
    region adjacency graph (compiled: ``kernels.merge_regions``), inside the regions' box."""
    x, y, w, h = cv2.boundingRect((labels != 0).view(np.uint8))
    out = np.zeros_like(labels)
    if w and h:
        box = (slice(y, y + h), slice(x, x + w))
        out[box] = merge_regions(np.ascontiguousarray(labels[box], dtype=np.int32), min_size, passes)
    return out


def gradients(grey: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sobel derivatives f_x, f_y (DN per pixel, 3x3 kernel scaled by 1/8)."""
    gx = cv2.Sobel(grey, cv2.CV_32F, 1, 0, ksize=3, scale=0.125)
    gy = cv2.Sobel(grey, cv2.CV_32F, 0, 1, ksize=3, scale=0.125)
    return gx, gy


def region_correlation(frame: np.ndarray, background: np.ndarray, labels: np.ndarray,
                       config: JavedConfig) -> np.ndarray:
    """Per region (index = label), the correlation of gradient direction frame vs background.

    Per pixel: where the background has a gradient above ``gradient_min`` (DN/px) the agreement
    is cos(theta_frame - theta_background) if the frame has one above ``frame_gradient_min``
    (a shadow keeps the direction of a weaker copy), else 0; where the background is flat the
    agreement is ``flat_agreement`` if the frame is flat too (below ``gradient_min``), 0 if a
    new texture appeared. With ``interior_only`` the candidate mask's 1-px rim (the shadow's own
    outline) is left out of regions that have an interior. Returns the region means.
    """
    count = int(labels.max()) + 1
    if count == 1:
        return np.zeros(1)
    x, y, w, h = cv2.boundingRect((labels != 0).view(np.uint8))
    box = (slice(y, y + h + 1), slice(x, x + w + 1))
    sub = labels[box]
    inside = sub > 0
    if config.interior_only:  # a region's own outline is not texture: skip its rim
        core = cv2.erode(inside.astype(np.uint8), np.ones((3, 3), np.uint8), borderValue=0) > 0
        has_core = np.bincount(sub[core], minlength=count) > 0
        inside = core | (inside & ~has_core[sub])
    fx, fy = gradients(luminance(frame[box]))
    bx, by = gradients(luminance(background[box]))
    sums, n = agreement_sums(fx, fy, bx, by, np.ascontiguousarray(sub), inside, config.gradient_min,
                             config.frame_gradient_min, config.flat_agreement, count)
    return sums / np.maximum(n, 1)
