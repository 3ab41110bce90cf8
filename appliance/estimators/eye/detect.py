"""Deformable-template pupil detection on one eye image: a coarse search (double-threshold
candidates fitted on a copy of about 100 px, the pupil picked among them), then the template at
full resolution in a small window around the pick; when tracking, the full-resolution fit from
the last frame's ellipse alone, with the search as the fallback."""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from appliance.estimators.eye import confidence as confidence_model
from appliance.estimators.eye.blob import Blob, BlobSettings, blur_sd, find_blobs, label_regions
from appliance.estimators.eye.ellipse import Ellipse
from appliance.estimators.eye.image import (
    PREPARE_BLUR_SD,
    GreyStats,
    Prepared,
    default_pupil_scale,
    grey_stats,
    prepare,
    to_grey,
    valid_mask,
)
from appliance.estimators.eye.template import Fit, ShapePrior, Template, fit_template

WINDOW_AXES = 2.2  # the final fit's window: half-size in larger semi-axes, plus WINDOW_MARGIN_PX
WINDOW_MARGIN_PX = 6


@dataclass(frozen=True, slots=True)
class Detection:
    """One frame's answer. ``found`` False means a blink or a miss: the ellipse is then only
    the best guess, for diagnostics. ``confidence`` in [0, 1] (calibrated, see confidence.py).
    ``glints`` are the corneal reflections (x, y) px near the pupil, for overlays."""

    found: bool
    ellipse: Ellipse | None
    confidence: float
    features: dict[str, float] = field(default_factory=dict)
    glints: tuple[tuple[float, float], ...] = ()


NOT_FOUND = Detection(False, None, 0.0)


@dataclass(frozen=True, slots=True)
class DTSettings:
    candidates: int = 3  # blob candidates refined by the template (3 or 4 chosen by bench eye --cv)
    prior_gain: float = 0.5  # K relative to the start contrast
    prior_size_sd: float = 0.4  # start-anchored prior (no training sequence): size sd / radius
    prior_shape_sd: float = 0.15  # and elongation sd / radius
    found_threshold: float = 0.29  # pupil counts as found at and above; keeps 98 % of right simulated fits
    # compression of the fitted image (see compress) and the search copy's short side (px):
    # chosen by leave-one-subject-out cross-validation on eye-inp (`fieldsense bench eye --cv`);
    # the noise floor on the simulated eye-hard scenario (the real crops are at the noise floor)
    compression: float = 0.15
    compression_noise: float = 6.0
    final_compression: float = 0.3  # the full-resolution fit: milder (strong compression shrinks the fit)
    coarse_px: float = 100.0
    track_confidence: float = 0.8  # a fit from the last ellipse this sure skips the search
    blobs: BlobSettings = field(default_factory=BlobSettings)


class EyeImage:
    """One eye region: full-resolution grey, padding mask, grey statistics, and (computed when
    first needed) the prepared coarse copy the search runs on."""

    def __init__(self, image: np.ndarray, settings: DTSettings) -> None:
        self.grey = to_grey(image)
        self.valid = valid_mask(self.grey)
        step = max(1, min(self.grey.shape) // 200)  # a subsample is enough for percentiles
        self.stats: GreyStats = grey_stats(self.grey[::step, ::step], self.valid[::step, ::step])
        self.scale = min(1.0, settings.coarse_px / min(self.grey.shape))
        self.compress: dict[str, Any] = {"compression": settings.compression,
                                         "compression_noise": settings.compression_noise}
        self.final_compress: dict[str, Any] = {"compression": settings.final_compression,
                                               "compression_noise": settings.compression_noise}

    @functools.cached_property
    def coarse(self) -> Prepared:
        if self.scale == 1.0:
            return prepare(self.grey, stats=self.stats, valid=self.valid, **self.compress)
        h, w = self.grey.shape
        size = (max(1, round(w * self.scale)), max(1, round(h * self.scale)))
        small = cv2.resize(self.grey, size, interpolation=cv2.INTER_AREA)
        valid = cv2.resize(self.valid.astype(np.uint8), size, interpolation=cv2.INTER_NEAREST) > 0
        return prepare(small, stats=self.stats, valid=valid, **self.compress)

    def window(self, e: Ellipse) -> tuple[int, int, int, int]:
        """(x0, y0, x1, y1): the full-resolution window around ``e`` (clipped to the image)."""
        h, w = self.grey.shape
        half = WINDOW_AXES * max(e.a, e.b, 2.0) + WINDOW_MARGIN_PX
        x0, y0 = max(0, math.floor(e.cx - half)), max(0, math.floor(e.cy - half))
        x1, y1 = min(w, math.ceil(e.cx + half) + 1), min(h, math.ceil(e.cy + half) + 1)
        return x0, y0, max(x1, x0 + 8), max(y1, y0 + 8)

    def prepared_window(self, box: tuple[int, int, int, int], pupil_scale: float) -> Prepared:
        x0, y0, x1, y1 = box
        return prepare(self.grey[y0:y1, x0:x1], pupil_scale=pupil_scale, stats=self.stats,
                       valid=self.valid[y0:y1, x0:x1], origin=(x0, y0), **self.final_compress)


def inside_window(e: Ellipse, box: tuple[int, int, int, int], shape: tuple[int, int]) -> bool:
    """True when the template's ring (sqrt 2 x the axes) lies in the window, or the window
    reaches the image's edge on the side where it does not."""
    reach = math.sqrt(2.0) * max(e.a, e.b) + 1.0
    x0, y0, x1, y1 = box
    h, w = shape
    return ((x0 == 0 or e.cx - reach >= x0) and (y0 == 0 or e.cy - reach >= y0)
            and (x1 == w or e.cx + reach <= x1 - 1) and (y1 == h or e.cy + reach <= y1 - 1))


def selection_score(ellipse: Ellipse, prep: Prepared, template: Template) -> tuple[float, float, float]:
    """(score, mean P, mean B): a strong step at the edge and an interior near the darkest level
    of the image (the pupil, not the iris around it, which also steps to the sclera)."""
    template.set_samples(int(np.clip(ellipse.area, 150, 400)))
    mp, mb = template.contrast(ellipse.vector())
    step = mb - mp
    darkness = np.clip((prep.median - mp) / max(prep.median - prep.dark, 1.0), 0.0, 1.0)
    return step * darkness**2, mp, mb


def pick_pupil(scored: list[tuple[float, Ellipse, float]], noise: float) -> Ellipse:
    """The best-scoring fit, unless a clearly stepped fit lies nested inside it (the pupil
    inside the iris): then the innermost such fit."""
    scored = sorted(scored, key=lambda item: -item[0])
    _score, best, step = scored[0]
    for _, inner, inner_step in scored[1:]:
        inside = math.hypot(inner.cx - best.cx, inner.cy - best.cy) < best.radius - inner.radius
        if inside and inner.radius < 0.7 * best.radius and inner_step >= max(4 * noise, 0.25 * step):
            best, step = inner, inner_step
    return best


class TemplateDetector:
    """Double threshold + deformable template (method ``dt``)."""

    def __init__(self, settings: DTSettings = DTSettings(), prior: ShapePrior | None = None) -> None:
        self.settings = settings
        self.prior = prior

    def eye_image(self, image: np.ndarray) -> EyeImage:
        return EyeImage(image, self.settings)

    def blobs(self, prep: Prepared) -> list[Blob]:
        same_blur = blur_sd(prep.clean.shape) == PREPARE_BLUR_SD  # then prep.smooth is that blur
        return find_blobs(prep.clean, prep.valid, self.settings.blobs,
                          smooth=prep.smooth if same_blur else None)

    def detect(self, image: np.ndarray, extra_starts: tuple[Ellipse, ...] = ()) -> Detection:
        return self.detect_eye(self.eye_image(image), extra_starts)

    def detect_eye(self, eye: EyeImage, extra_starts: tuple[Ellipse, ...] = ()) -> Detection:
        """Search, then the full-resolution fit; ``extra_starts`` in full-resolution pixels."""
        chosen = self.search(eye, extra_starts)
        return NOT_FOUND if chosen is None else self.final(eye, chosen)

    def search(self, eye: EyeImage, extra_starts: tuple[Ellipse, ...] = ()) -> Ellipse | None:
        """The pupil candidate (full-resolution pixels) among the blob starts fitted on the
        coarse copy, or None when there is no candidate."""
        coarse, scale = eye.coarse, eye.scale
        starts = [*(e.scaled(scale) for e in extra_starts),
                  *(b.ellipse for b in self.blobs(coarse)[: self.settings.candidates])]
        if not starts:
            return None
        template = Template(coarse.fit_image)
        plain = Template(coarse.smooth, n=300)  # grey levels as they are, for the scores
        scored = []
        for start in starts:
            fit = self.refine(template, start, scale=scale)
            score, mp, mb = selection_score(fit.ellipse, coarse, plain)
            scored.append((score, fit.ellipse, mb - mp))
        return pick_pupil(scored, coarse.noise).scaled(1.0 / scale)

    def final(self, eye: EyeImage, start: Ellipse) -> Detection:
        """The template at full resolution in a window around ``start`` (moved once if the fit
        leaves it), with its confidence."""
        box = eye.window(start)
        for _ in range(2):
            prep = eye.prepared_window(box, default_pupil_scale(eye.grey.shape))
            x0, y0 = prep.origin
            fit = self.refine(Template(prep.fit_image), start.shifted(-x0, -y0), round_mean=False)
            ellipse = fit.ellipse.shifted(x0, y0)
            if inside_window(ellipse, box, eye.grey.shape) or not np.isfinite(ellipse.vector()).all():
                break
            start, box = ellipse, eye.window(ellipse)
        local = fit.ellipse
        plain = Template(prep.smooth, n=300)
        mp, mb = plain.contrast(local.vector())
        features = confidence_model.features(local, prep, mp, mb, plain)
        conf = confidence_model.confidence(features)
        glints = near_glints(prep, local)
        return Detection(conf >= self.settings.found_threshold, ellipse, conf, features, glints)

    def refine(self, template: Template, start: Ellipse, round_mean: bool = True,
               scale: float = 1.0) -> Fit:
        """Template fit from ``start`` on an image ``scale`` times the original size; without a
        learned prior, one anchored at the start (a round one for blob starts, the start's own
        shape for the final full-size pass)."""
        s = self.settings
        learned = self.prior.scaled(scale) if self.prior is not None else None
        prior = learned or ShapePrior.around(start.a, start.b, s.prior_size_sd, s.prior_shape_sd,
                                             s.prior_gain, round_mean)
        return fit_template(template, start, prior)


def near_glints(prep: Prepared, local: Ellipse, limit: int = 4) -> tuple[tuple[float, float], ...]:
    """Centres (eye-region px) of the glint spots within twice the pupil's radius, largest first
    (spots are labelled in that reach only)."""
    reach = 2.0 * max(local.a, local.b)
    if not np.isfinite(reach):
        return ()
    h, w = prep.glints.shape
    bx0, by0 = max(0, math.floor(local.cx - reach)), max(0, math.floor(local.cy - reach))
    bx1, by1 = min(w, math.ceil(local.cx + reach) + 1), min(h, math.ceil(local.cy + reach) + 1)
    part = prep.glints[by0:by1, bx0:bx1]
    if part.size == 0 or not part.any():
        return ()
    count, _, boxes = label_regions(part)
    x0, y0 = prep.origin[0] + bx0, prep.origin[1] + by0
    spots = []
    for k in range(count):
        x, y = boxes[k, 5] / boxes[k, 4], boxes[k, 6] / boxes[k, 4]
        if math.hypot(x + bx0 - local.cx, y + by0 - local.cy) <= reach:
            spots.append((int(boxes[k, 4]), x + x0, y + y0))
    return tuple((x, y) for _, x, y in sorted(spots, reverse=True)[:limit])
