"""Deformable-template pupil detection on one eye image: prepare, double-threshold candidates,
template fit per candidate, pick the pupil, say how sure we are (or that there is none)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from appliance.estimators.eye import confidence as confidence_model
from appliance.estimators.eye.blob import Blob, BlobSettings, find_blobs
from appliance.estimators.eye.ellipse import Ellipse
from appliance.estimators.eye.image import default_pupil_scale, remove_glints, to_grey, valid_mask
from appliance.estimators.eye.template import Fit, ShapePrior, Template, fit_template


@dataclass(frozen=True, slots=True)
class Prepared:
    """An eye image ready for fitting: padding filled with the median, glints in-painted,
    lightly smoothed. ``dark`` is the 0.5th percentile and ``noise`` a robust noise sd (DN)."""

    grey: np.ndarray
    valid: np.ndarray
    glints: np.ndarray
    clean: np.ndarray
    smooth: np.ndarray
    dark: float
    median: float
    noise: float
    bright: float  # 95th percentile of the valid pixels (DN): with ``dark``, the crop's grey span
    fit_image: np.ndarray  # what the template is fitted on: ``smooth`` with bright levels compressed


def compress(smooth: np.ndarray, dark: float, median: float, factor: float) -> np.ndarray:
    """``s tanh((I - dark) / s)`` with ``s = factor (median - dark)``: dark levels (pupil, iris)
    keep their steps, bright ones (lids, sclera, glints) saturate, so the ring B cannot buy
    contrast by reaching out to bright skin. ``factor`` 0 turns it off."""
    if factor <= 0:
        return smooth.astype(np.float32)
    s = max(factor * (median - dark), 2.0)
    return (s * np.tanh((smooth.astype(np.float32) - dark) / s)).astype(np.float32)


def prepare(image: np.ndarray, pupil_scale: float | None = None, sigma: float = 1.0,
            compression: float = 0.5) -> Prepared:
    grey = to_grey(image)
    valid = valid_mask(grey)
    scale = pupil_scale or default_pupil_scale(grey.shape)
    filled = grey.copy()
    values = grey[valid] if valid.any() else grey.ravel()
    median = float(np.median(values))
    filled[~valid] = int(median)
    clean, glints = remove_glints(filled, scale)
    smooth = cv2.GaussianBlur(clean, (0, 0), sigma) if sigma > 0 else clean
    lap = cv2.Laplacian(clean.astype(np.float32), cv2.CV_32F)[valid]
    noise = float(np.median(np.abs(lap - np.median(lap)))) * 1.4826 / math.sqrt(20.0) if lap.size else 1.0
    dark, bright = (float(v) for v in np.percentile(values, (0.5, 95.0)))
    return Prepared(grey, valid, glints, clean, smooth, dark, median, max(noise, 0.5), bright,
                    compress(smooth, dark, median, compression))


@dataclass(frozen=True, slots=True)
class Detection:
    """One frame's answer. ``found`` False means a blink or a miss: the ellipse is then only
    the best guess, for diagnostics. ``confidence`` in [0, 1] (calibrated, see confidence.py)."""

    found: bool
    ellipse: Ellipse | None
    confidence: float
    features: dict[str, float] = field(default_factory=dict)


NOT_FOUND = Detection(False, None, 0.0)


@dataclass(frozen=True, slots=True)
class DTSettings:
    candidates: int = 4  # blob candidates refined by the template
    prior_gain: float = 0.5  # K relative to the start contrast
    prior_size_sd: float = 0.4  # start-anchored prior (no training sequence): size sd / radius
    prior_shape_sd: float = 0.15  # and elongation sd / radius
    found_threshold: float = 0.2  # pupil counts as found at and above; keeps 98 % of right simulated fits
    compression: float = 0.5  # bright-level compression of the fitted image (see compress)
    blobs: BlobSettings = field(default_factory=BlobSettings)


def selection_score(ellipse: Ellipse, prep: Prepared, template: Template) -> tuple[float, float, float]:
    """(score, mean P, mean B): a strong step at the edge and an interior near the darkest level
    of the image (the pupil, not the iris around it, which also steps to the sclera)."""
    template.set_samples(int(np.clip(ellipse.area, 150, 400)))
    mp, mb = template.contrast(ellipse.vector())
    step = mb - mp
    darkness = np.clip((prep.median - mp) / max(prep.median - prep.dark, 1.0), 0.0, 1.0)
    return step * darkness**2, mp, mb


COARSE_SIDE_PX = 100.0  # candidates are compared on an image of about this short side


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

    def blobs(self, prep: Prepared) -> list[Blob]:
        return find_blobs(prep.clean, prep.valid, self.settings.blobs)

    def detect(self, image: np.ndarray, extra_starts: tuple[Ellipse, ...] = ()) -> Detection:
        prep = prepare(image, compression=self.settings.compression)
        return self.detect_prepared(prep, extra_starts)

    def detect_prepared(self, prep: Prepared, extra_starts: tuple[Ellipse, ...] = ()) -> Detection:
        starts = [*extra_starts, *(b.ellipse for b in self.blobs(prep)[: self.settings.candidates])]
        if not starts:
            return NOT_FOUND
        scale = min(1.0, COARSE_SIDE_PX / min(prep.smooth.shape))
        coarse = prep.fit_image if scale == 1.0 else cv2.resize(
            prep.fit_image, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
        template = Template(coarse)
        plain = Template(prep.smooth, n=300)  # grey levels as they are, for scores and confidence
        scored = []
        for start in starts:
            fit = self.refine(template, start.scaled(scale), scale=scale)
            score, mp, mb = selection_score(fit.ellipse.scaled(1.0 / scale), prep, plain)
            scored.append((score, fit.ellipse, mb - mp))
        chosen = pick_pupil(scored, prep.noise)
        template = template if scale == 1.0 else Template(prep.fit_image)
        fit = self.refine(template, chosen.scaled(1.0 / scale), round_mean=False)
        mp, mb = plain.contrast(fit.ellipse.vector())
        features = confidence_model.features(fit.ellipse, prep, mp, mb, plain)
        conf = confidence_model.confidence(features)
        return Detection(conf >= self.settings.found_threshold, fit.ellipse, conf, features)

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
