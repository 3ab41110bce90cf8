"""The ghost test of the foreground stage: a foreground region is a ghost (the place an object
left, the ground back in view) when the background it is compared against holds an outline there
that the frame lacks. An object that is there, moving or standing, shows its own outline in the
frame; the place it left shows the ground, whose outline is in no image but the stale background.

Per connected region of the foreground mask: the edge strength (|d/dx| + |d/dy| of the 3x3 Sobel
on the grey image) summed over a band around the region's outline, in the frame and in the
background. A region whose frame sum is below ``ratio`` times its background sum is a ghost.
"""

from __future__ import annotations

import cv2
import numpy as np

BAND = 5  # px: the outline's band (a morphological gradient of this size)
WITHIN = 0.9  # share of a region that must lie in ``within``


def _edges(grey: np.ndarray) -> np.ndarray:
    """|d/dx| + |d/dy| of the 3x3 Sobel (float32)."""
    gx = cv2.Sobel(grey, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(grey, cv2.CV_32F, 0, 1, ksize=3)
    return cv2.add(cv2.absdiff(gx, 0), cv2.absdiff(gy, 0))


def ghost_mask(frame: np.ndarray, background: np.ndarray, mask: np.ndarray, ratio: float,
               min_band: int = 20, within: np.ndarray | None = None) -> np.ndarray | None:
    """uint8 0/255 mask of the ghost regions of ``mask`` (uint8 0/255), or None when there are
    none. ``frame`` BGR uint8, ``background`` BGR float32 (0-255), all the same size. Regions
    whose outline band has under ``min_band`` px are left alone (specks the later stages drop);
    with ``within`` (uint8 0/255, inside ``mask``) so are regions less than ``WITHIN`` of which
    it holds (each region is still tested on its whole outline)."""
    if within is not None and not cv2.countNonZero(within):
        return None  # no region can be mostly standing objects
    x, y, w, h = cv2.boundingRect(mask)
    if not (w and h):
        return None
    pad = BAND
    rows, cols = mask.shape
    box = (slice(max(y - pad, 0), min(y + h + pad, rows)), slice(max(x - pad, 0), min(x + w + pad, cols)))
    crop = mask[box]
    kernel = np.ones((BAND, BAND), np.uint8)
    grown = cv2.dilate(crop, kernel)
    count, labels = cv2.connectedComponents(grown, connectivity=8)
    if count < 2:
        return None
    band = cv2.subtract(grown, cv2.erode(crop, kernel)) > 0
    ids = labels[band]
    frame_edges = _edges(cv2.cvtColor(frame[box], cv2.COLOR_BGR2GRAY))[band]
    bg_edges = _edges(cv2.cvtColor(background[box], cv2.COLOR_BGR2GRAY))[band]
    in_frame = np.bincount(ids, weights=frame_edges, minlength=count)
    in_background = np.bincount(ids, weights=bg_edges, minlength=count)
    ghost = (in_frame < ratio * in_background) & (np.bincount(ids, minlength=count) >= min_band)
    if within is not None:
        inside = np.bincount(labels[within[box] > 0], minlength=count)
        ghost &= inside >= WITHIN * np.bincount(labels[crop > 0], minlength=count)
    ghost[0] = False
    if not ghost.any():
        return None
    out = np.zeros_like(mask)
    out[box] = cv2.bitwise_and(crop, (ghost[labels].view(np.uint8) * np.uint8(255)))
    return out
