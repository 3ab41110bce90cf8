"""The new similarity feature CS (paper 02, section 2.3).

The log image's gradients are suppressed along the dilated edge of the foreground mask
(optionally only where the illumination-invariant image has no edge, Finlayson's eq. 15), the
log image is re-integrated (Poisson, cosine transform) and exponentiated; a cast shadow that
touches the mask edge comes back at the surrounding background's level, an object keeps its
own texture. CS per region = sum (R - BG)^2 / (sigma_hat^2 (K - 1)) over its pixels x 3 bands.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import cv2
import numpy as np
from scipy import fft

from appliance.estimators.shadow.invariant import PAPER_ANGLE_DEG, invariant_image
from appliance.estimators.shadow.kernels import add_square_distances, blob_boxes, squared_differences
from appliance.estimators.shadow.poisson import forward_gradient, reintegrate

ANCHORS = ("top5", "background")


@dataclass(frozen=True, slots=True)
class PhysicsConfig:
    """``edge_dilate`` px half-width of the suppressed band around the mask edge;
    ``invariant_gate``: suppress only where |grad gs| < ``t2`` too; ``anchor`` fixes the unknown
    constant: ``top5`` maps the mean of the top 5 % to the frame's maximum per band (the paper),
    ``background`` matches the frame on background pixels of the crop; ``margin`` px around the
    foreground's bounding box that is re-integrated; ``fast_sizes`` widens each crop (inside the
    frame) to sizes the cosine transform does fast (factors 2, 3, 5: a prime side costs up to 8x)."""

    angle_deg: float = PAPER_ANGLE_DEG
    edge_dilate: int = 1
    invariant_gate: bool = False
    t2: float = 0.02
    anchor: str = "top5"
    margin: int = 12
    variance_frames: int = 50
    observe_every: int = 5
    skip_band: bool = False  # beyond the paper: leave the re-integration's smeared band out of CS
    min_pixels: int = 20  # regions smaller than this get no CS (NaN: not rejected to shadow)
    fast_sizes: bool = False


def edge_band(foreground: np.ndarray, half_width: int) -> np.ndarray:
    """The foreground mask's edge (inner and outer 1-px rims) dilated by ``half_width`` px."""
    mask = foreground.astype(np.uint8)
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3))
    edge = cv2.morphologyEx(mask, cv2.MORPH_GRADIENT, kernel)
    if half_width > 0:
        size = 2 * half_width + 1
        edge = cv2.dilate(edge, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size, size)))
    return edge > 0


def reconstruct(frame: np.ndarray, foreground: np.ndarray, config: PhysicsConfig) -> np.ndarray:
    """The 'shadow-free' re-integrated frame (float32 BGR, 0-255) inside the foreground's
    bounding box plus margin; outside it, the frame itself."""
    out = frame.astype(np.float32).copy()
    ys, xs = np.nonzero(foreground)
    if len(ys) == 0:
        return out
    box = _box(int(ys.min()), int(ys.max()), int(xs.min()), int(xs.max()), foreground.shape, config.margin,
               config.fast_sizes)
    out[box] = reconstruct_box(frame, foreground, box, config)
    return out


def _box(y0: int, y1: int, x0: int, x1: int, shape: tuple[int, ...], margin: int,
         fast: bool = False) -> tuple[slice, slice]:
    return (_span(y0 - margin, y1 + margin + 1, shape[0], fast),
            _span(x0 - margin, x1 + margin + 1, shape[1], fast))


def _span(start: int, stop: int, size: int, fast: bool) -> slice:
    """[start, stop) clipped to [0, size); with ``fast`` grown (evenly, then shifted inside) to
    the next length with factors 2, 3, 5 only, or the whole side when that is longer."""
    start, stop = max(0, start), min(size, stop)
    if not fast:
        return slice(start, stop)
    length = min(size, fft.next_fast_len(stop - start, real=True))
    start = min(max(0, start - (length - (stop - start)) // 2), size - length)
    return slice(start, start + length)


def reconstruct_box(frame: np.ndarray, foreground: np.ndarray, box: tuple[slice, slice],
                    config: PhysicsConfig) -> np.ndarray:
    """Re-integrate the crop ``box`` of ``frame`` with gradients suppressed along the mask edge."""
    crop = frame[box].astype(np.float32)
    fg = foreground[box]
    band = edge_band(fg, config.edge_dilate)
    if config.invariant_gate:
        gx, gy = forward_gradient(invariant_image(crop.astype(np.float64), config.angle_deg))
        band &= np.hypot(gx, gy) < config.t2
    log_crop = cv2.log(crop + 1.0).reshape(crop.shape)
    gx, gy = forward_gradient(log_crop)  # all three channels at once
    suppressed = np.flatnonzero(band)  # by flat index: a third of the time of gx[band] = 0
    gx.reshape(-1, 3)[suppressed] = 0.0
    gy.reshape(-1, 3)[suppressed] = 0.0
    q = reintegrate(gx, gy)
    out = np.empty(crop.shape, np.float32)
    outside = ~(fg | band)
    if config.anchor == "background" and outside.any():
        for c in range(3):
            out[..., c] = np.exp(q[..., c] + np.median(log_crop[..., c][outside] - q[..., c][outside])) - 1.0
    else:
        image = np.exp(q)  # all channels in one call: a third of the time, the same values
        for c in range(3):
            out[..., c] = _top5_scaled(image[..., c], crop[..., c])
    return np.clip(out, 0.0, 255.0, out=out)


def _top5_scaled(image: np.ndarray, band: np.ndarray) -> np.ndarray:
    """``image`` scaled so the mean of its top 5 % is ``band``'s maximum (the paper's anchor)."""
    top = image >= percentile95(image)
    return image * (band.max() / max(float(image[top].mean()), 1e-9))


def percentile95(values: np.ndarray) -> np.floating:
    """``np.percentile(values, 95)`` (linear interpolation), the same value in the same float
    type, by one partial sort of a copy: numpy's general quantile costs 6x more on a crop."""
    flat = values.flatten()
    n = flat.size
    virtual = (n - 1) * 0.95
    lower = int(np.floor(virtual))
    if lower >= n - 1:
        return flat.max()
    flat.partition(lower)
    a, b = flat[lower], flat[lower + 1:].min()
    gamma = virtual - lower
    # numpy's _lerp, in the array's float type
    if gamma >= 0.5:
        return b - (b - a) * flat.dtype.type(1.0 - gamma)
    return a + (b - a) * flat.dtype.type(gamma)


class SimilarityFeature:
    """Keeps the variance normaliser sigma_hat^2: the median, over the last frames, of the
    mean squared frame-background difference on pixels away from any foreground (the paper's
    'frame containing no foreground objects')."""

    def __init__(self, config: PhysicsConfig) -> None:
        self.config = config
        self._variances: deque[float] = deque(maxlen=config.variance_frames)
        self._calls = 0
        self._variance = 1.0  # the median of _variances (1 while there is none)

    @property
    def variance(self) -> float:
        return self._variance

    def observe(self, frame: np.ndarray, background: np.ndarray, foreground: np.ndarray) -> None:
        """Update sigma_hat^2 from this frame (every ``observe_every``-th call, on a 2-px grid)."""
        self._calls += 1
        if (self._calls - 1) % self.config.observe_every:
            return
        near = cv2.dilate(foreground[::2, ::2].astype(np.uint8), np.ones((7, 7), np.uint8))
        squares = squared_differences(frame, background, near, 2)  # pixels away from any foreground
        if len(squares) > 100:
            self._variances.append(max(float(squares.mean()), 1e-3))
            self._variance = float(np.median(self._variances))

    def per_region(self, frame: np.ndarray, background: np.ndarray, foreground: np.ndarray,
                   labels: np.ndarray, wanted: np.ndarray | None = None) -> np.ndarray:
        """CS for each region label (index = label; entry 0 unused); only the regions flagged in
        ``wanted`` (default all) are computed, the others are NaN. Each foreground blob holding a
        wanted region is re-integrated on its own bounding box plus margin."""
        count = int(labels.max()) + 1
        cs = np.full(count, np.nan)
        if count == 1:
            return cs
        wanted = np.ones(count, bool) if wanted is None else wanted.copy()
        wanted[0] = False
        # regions lie inside the foreground, so everything is found inside the foreground's box
        mask = np.asarray(foreground, bool).view(np.uint8)
        fx, fy, fw, fh = cv2.boundingRect(mask)
        crop = (slice(fy, fy + fh), slice(fx, fx + fw))
        lab = np.ascontiguousarray(labels[crop])
        k = 3 * np.bincount(lab.ravel(), minlength=count)
        wanted &= k >= 3 * self.config.min_pixels
        if not wanted.any():
            return cs
        # each blob's box and each region's blob (a region lies inside one blob)
        blob_count, blobs = cv2.connectedComponents(mask[crop], connectivity=8)
        boxes, region_blob = blob_boxes(blobs, lab, blob_count, count)
        sq_sum = np.zeros(count)
        count_sum = np.zeros(count, np.int64)
        no_skip = np.zeros((0, 0), bool)
        for blob in np.unique(region_blob[wanted]):
            x0, y0, x1, y1 = (int(v) for v in boxes[blob])
            box = _box(fy + y0, fy + y1, fx + x0, fx + x1, foreground.shape, self.config.margin,
                       self.config.fast_sizes)
            rebuilt = reconstruct_box(frame, foreground, box, self.config)
            skip = edge_band(foreground[box], self.config.edge_dilate) if self.config.skip_band else no_skip
            add_square_distances(rebuilt, background, labels, box[0].start, box[1].start,
                                 wanted & (region_blob == blob), skip, sq_sum, count_sum)
        if self.config.skip_band:
            k = 3 * count_sum
        cs[wanted] = sq_sum[wanted] / (self.variance * np.maximum(k[wanted] - 1, 1))
        return cs
