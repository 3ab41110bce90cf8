"""Ground-plane checks on blobs and tracks, where the camera's pose is known.

With a ``GroundPlane`` (camera height, pitch, focal length at the mask's size) a blob's foot row
gives its distance and so its width in metres. Physical settings, not fitted ones:

- ``MAX_WIDTH_M``: the widest road vehicle (EU and US limits, 2.55-2.6 m) seen a little from the
  side; a blob wider on the ground than this holds objects side by side (vehicles in neighbouring
  lanes joined in the distance). ``split_wide`` cuts it at the deepest valleys of its column
  profile (mask px per column), keeping parts at least ``MIN_WIDTH_M`` (a small car, a person
  seen end-on is narrower but not joined to a lane's neighbour) wide;
- ``MAX_SPEED_M_S``: no object at the site moves faster (250 km/h); a track and a blob whose feet
  are further apart on the ground than this speed allows (plus the ground length of the foot's
  pixel uncertainty) are not paired;
- ``MOVE_M`` within ``STILL_S``: a new track whose foot has not moved this far on the ground
  within this time of its birth is no object but a ghost (where one stood while the background
  was learnt) or a patch of light; it is dropped, and its box is remembered as background while
  a blob stays there (``GhostZones``).
"""

from __future__ import annotations

import math

import numpy as np

from appliance.estimators.objects.blobs import Blob, overlap
from appliance.estimators.objects.geometry import GroundPlane

MAX_WIDTH_M = 3.2  # m: 2.6 m of the widest vehicle plus what a camera to one side sees of its side
MIN_WIDTH_M = 1.2  # m: a part split off a wide blob is at least this wide
MAX_SPEED_M_S = 70.0  # m/s
FOOT_PX = 2.0  # px: a blob's foot is this uncertain (mask boundary, a shadow's edge)
MOVE_M = 1.0  # m: a track's foot moves at least this far ...
STILL_S = 1.0  # s: ... within this time of its birth, else it is a ghost
VALLEY = 0.5  # a column profile's cut: at most this share of the lower of the two peaks beside it
WING = 0.25  # columns of a wide blob under this share of its profile's peak are trimmed off its sides


def ground_width(plane: GroundPlane, box: np.ndarray) -> float | None:
    """Width (m) on the ground of ``box`` (cx, cy, w, h px) at its foot row; None above the horizon."""
    foot = box[1] + box[3] / 2
    left, right = plane.locate(box[0] - box[2] / 2, foot), plane.locate(box[0] + box[2] / 2, foot)
    if left is None or right is None:
        return None
    return math.hypot(right[0] - left[0], right[1] - left[1])


def foot_of(plane: GroundPlane, box: np.ndarray) -> tuple[float, float] | None:
    """Ground point (m) of ``box``'s bottom centre."""
    return plane.locate(box[0], box[1] + box[3] / 2)


def foot_slack_m(plane: GroundPlane, box: np.ndarray) -> float:
    """Ground distance (m) the foot moves when its row moves by ``FOOT_PX`` (inf at the horizon)."""
    here = foot_of(plane, box)
    nearer = plane.locate(box[0], box[1] + box[3] / 2 - FOOT_PX)
    if here is None or nearer is None:
        return math.inf
    return math.hypot(nearer[0] - here[0], nearer[1] - here[1])


def plausible_step(plane: GroundPlane, before: np.ndarray, after: np.ndarray, dt: float) -> bool:
    """Whether an object can move from box ``before`` to box ``after`` in ``dt`` s on the ground."""
    a, b = foot_of(plane, before), foot_of(plane, after)
    if a is None or b is None:
        return True  # above the horizon: nothing to say
    allowed = MAX_SPEED_M_S * dt + foot_slack_m(plane, before) + foot_slack_m(plane, after)
    return math.hypot(b[0] - a[0], b[1] - a[1]) <= allowed


def split_wide(plane: GroundPlane, blob: Blob, min_px: int) -> list[Blob]:
    """``blob`` cut at its column profile's valleys when it is wider than ``MAX_WIDTH_M`` on the
    ground, each part at least ``MIN_WIDTH_M`` wide and ``min_px`` px; else ``[blob]``."""
    width = ground_width(plane, blob.box)
    if width is None or width <= MAX_WIDTH_M:
        return [blob]
    px_per_m = blob.box[2] / width
    min_cols = max(2, round(MIN_WIDTH_M * px_per_m))
    profile = blob.mask.sum(axis=0).astype(float)
    cuts = _valleys(profile, min_cols)
    if not cuts:
        return [_trimmed(blob, profile, px_per_m, min_px)]
    x0, y0 = blob.corner
    parts = []
    for a, b in zip([0, *cuts], [*cuts, blob.mask.shape[1]], strict=True):
        part = _part(blob.mask[:, a:b], x0 + a, y0, min_px)
        if part is not None:
            parts.append(part)
    return parts or [blob]


def _trimmed(blob: Blob, profile: np.ndarray, px_per_m: float, min_px: int) -> Blob:
    """``blob`` without its thin side columns (under ``WING`` of the profile's peak: a shadow or a
    ghost beside the body) while it is wider than ``MAX_WIDTH_M``."""
    thick = np.flatnonzero(profile >= WING * profile.max())
    a, b = int(thick[0]), int(thick[-1]) + 1
    if (a == 0 and b == len(profile)) or (b - a) < MIN_WIDTH_M * px_per_m:
        return blob
    x0, y0 = blob.corner
    return _part(blob.mask[:, a:b], x0 + a, y0, min_px) or blob


def _valleys(profile: np.ndarray, min_cols: int) -> list[int]:
    """Columns where to cut ``profile``: its deepest minimum at least ``min_cols`` from either
    end whose value is at most ``VALLEY`` of the lower peak on each side, then the same in each
    part (recursively)."""
    n = len(profile)
    if n < 2 * min_cols:
        return []
    inner = profile[min_cols:n - min_cols + 1]
    low = np.flatnonzero(inner == inner.min())
    run = low[low - np.arange(len(low)) == low[0]]  # the first run of minimum columns
    cut = min_cols + int(run[len(run) // 2])  # cut in its middle
    if profile[cut] > VALLEY * min(profile[:cut].max(), profile[cut:].max()):
        return []
    left = _valleys(profile[:cut], min_cols)
    right = [cut + c for c in _valleys(profile[cut:], min_cols)]
    return [*left, cut, *right]


def _part(mask: np.ndarray, x: int, y: int, min_px: int) -> Blob | None:
    """The blob of ``mask``'s pixels (a crop whose top-left is x, y), trimmed to its rows."""
    rows = np.flatnonzero(mask.any(axis=1))
    cols = np.flatnonzero(mask.any(axis=0))
    area = int(mask.sum())
    if area < min_px or not len(rows):
        return None
    crop = mask[rows[0]:rows[-1] + 1, cols[0]:cols[-1] + 1]
    h, w = crop.shape
    left, top = x + int(cols[0]), y + int(rows[0])
    return Blob(np.array([left + w / 2, top + h / 2, w, h], float), crop.copy(), area)


class GhostZones:
    """Boxes (cx, cy, w, h px) where a still track was found to be a ghost; a blob mostly inside
    one is background while it stays (a zone no blob covers any more is forgotten)."""

    def __init__(self) -> None:
        self.boxes: list[np.ndarray] = []

    def add(self, box: np.ndarray) -> None:
        self.boxes.append(box.copy())

    def keep(self, blobs: list[Blob]) -> list[Blob]:
        """The blobs not mostly (over half their box) inside a zone; zones no blob touches end."""
        if not self.boxes:
            return blobs
        kept, touched = [], set()
        for blob in blobs:
            inside = [_inside(blob.box, zone) for zone in self.boxes]
            best = int(np.argmax(inside))
            if inside[best] > 0.5:
                touched.add(best)
            else:
                kept.append(blob)
                touched.update(i for i, share in enumerate(inside) if share > 0.0)
        self.boxes = [zone for i, zone in enumerate(self.boxes) if i in touched]
        return kept


def _inside(box: np.ndarray, zone: np.ndarray) -> float:
    """Share of ``box``'s area inside ``zone``."""
    return overlap(box, zone) / max(box[2] * box[3], 1e-9)
