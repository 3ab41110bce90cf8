"""Foreground that stays still where no moving object has been: background the mask holds.

A segmenter that learnt its background while traffic stood or crawled past keeps calling those
places foreground after the vehicles have gone (ghosts, in slow dense traffic whole lanes).
``StillPixels`` counts, per pixel, the frames it has been foreground without a break and
without a track that has entered the view moving over it (the box of a track that has moved
from where it was born by more than half its size); pixels counted for ``STILL_S`` are dropped
from the mask before it is cut into blobs. An object that stops is inside its own track's box
every frame, so it stays; only what no track ever brought there is taken for background.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

STILL_S = 2.0  # s: foreground this long with no moving track over it is background


class StillPixels:
    """Per-pixel run of still foreground, at the mask's size."""

    def __init__(self, rate_hz: float, still_s: float = STILL_S) -> None:
        self.limit = max(1, round(still_s * rate_hz))
        self._run: np.ndarray | None = None

    def clean(self, foreground: np.ndarray, moving_boxes: Iterable[np.ndarray]) -> np.ndarray:
        """``foreground`` (bool) without the pixels still for the limit; ``moving_boxes`` (cx, cy,
        w, h px) are where tracks that have moved are now (their pixels are not counted)."""
        if self._run is None or self._run.shape != foreground.shape:
            self._run = np.zeros(foreground.shape, np.uint16)
        run = self._run
        np.add(run, 1, out=run, where=foreground & (run < np.iinfo(np.uint16).max))
        run[~foreground] = 0
        h, w = foreground.shape
        for cx, cy, bw, bh in moving_boxes:
            x0, y0 = max(int(cx - bw / 2), 0), max(int(cy - bh / 2), 0)
            x1, y1 = min(int(np.ceil(cx + bw / 2)), w), min(int(np.ceil(cy + bh / 2)), h)
            run[y0:y1, x0:x1] = 0
        return foreground & (run < self.limit)
