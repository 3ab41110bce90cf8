"""Active contour pupil tracking (paper 05, section 4, after Hansen & Pece): a particle filter
over the ellipse ``(cx, cy, a, b, theta)`` with Brownian dynamics scaled by the pupil size, an
observation model on measurement lines normal to the contour, robust clipping of outlier lines
(glint edges), the sigmoid dark-inside weighting of eq. (11), and the Gaussian shape prior (MAP,
section 4.5). Optional refinement of the estimate by EM on the lines, or by the template.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from appliance.estimators.eye import confidence as confidence_model
from appliance.estimators.eye import kernels
from appliance.estimators.eye.detect import (
    NOT_FOUND,
    Detection,
    DTSettings,
    EyeImage,
    TemplateDetector,
    pick_pupil,
    selection_score,
)
from appliance.estimators.eye.ellipse import Ellipse
from appliance.estimators.eye.greycheck import PupilGreyCheck
from appliance.estimators.eye.image import Prepared, default_pupil_scale
from appliance.estimators.eye.template import ShapePrior, Template, fit_template


@dataclass(frozen=True, slots=True)
class ContourSettings:
    points: int = 32  # contour points (measurement lines) per hypothesis
    line_frac: float = 0.35  # half-length of a measurement line, fraction of the pupil radius
    max_line_samples: int = 15  # samples along a line: one a pixel, at most this many (large pupils)
    geometric_sd_frac: float = 0.12  # sd of the contour deformation along the normal / radius
    position_sd_frac: float = 0.12  # Brownian sd of the centre per frame / radius (eq. 8)
    axis_sd_frac: float = 0.05  # Brownian sd of the semi-axes per frame / radius
    angle_sd: float = 0.12  # rad per frame
    lost_broadening: float = 3.0  # dynamics sd factor while the pupil is lost
    sigmoid_dn: float = 4.0  # sigma_w of eq. (11), grey levels
    outlier_mad: float = 3.0  # lines scoring above median + this * MAD are clipped there
    temper: float = 0.25  # likelihood exponent (lines are not independent)
    start_share: float = 1.0  # share of a fresh start's particles on the most pupil-like candidate
    start_spread_frac: float = 0.05  # sd of their centres / the candidate's radius
    single_frame_iterations: int = 4  # filter steps on one image when frames are independent (at most)
    settle_frac: float = 0.05  # ... fewer once the estimate moves less than this share of its radius
    em_iterations: int = 3
    relock_confidence: float = 0.9  # below this the next frame starts afresh from the blobs


def line_geometry(ellipses: np.ndarray, points: int, samples: int, half_length: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Sample coordinates of the measurement lines, shape (N, points, samples) for x and y,
    from inside to outside along the outward normal; ``half_length`` per hypothesis (px)."""
    cx, cy, a, b, th = (ellipses[:, k, None] for k in range(5))
    t = np.linspace(0, 2 * np.pi, points, endpoint=False)[None, :]
    c, s = np.cos(th), np.sin(th)
    ex, ey = a * np.cos(t), b * np.sin(t)
    px, py = cx + c * ex - s * ey, cy + s * ex + c * ey
    nx_l, ny_l = b * np.cos(t), a * np.sin(t)  # outward normal in the ellipse frame
    nx, ny = c * nx_l - s * ny_l, s * nx_l + c * ny_l
    norm = np.hypot(nx, ny) + 1e-9
    nx, ny = nx / norm, ny / norm
    offsets = np.linspace(-1, 1, samples)[None, None, :] * half_length[:, None, None]
    return px[..., None] + nx[..., None] * offsets, py[..., None] + ny[..., None] * offsets


class ContourModel:
    """Line likelihoods on one prepared image."""

    def __init__(self, prep: Prepared, settings: ContourSettings) -> None:
        self.image = prep.smooth.astype(np.float32)
        self.noise = prep.noise
        self.settings = settings

    def line_scores(self, ellipses: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per hypothesis and line: log evidence of an edge near the contour (marginalised over
        its offset with a Gaussian deformation prior), dark-inside weight W (eq. 11), and the
        posterior edge offset (used by EM). Shapes (N, points). Compiled: kernels.line_scores."""
        s = self.settings
        samples = min(max(7, 2 * math.ceil(s.line_frac * radius) + 1), s.max_line_samples)
        half = max(2.0, s.line_frac * radius)
        ellipses = np.ascontiguousarray(ellipses, dtype=float)
        score, dark, edge = (np.empty((len(ellipses), s.points)) for _ in range(3))
        kernels.line_scores(self.image, ellipses, s.points, samples, half, max(2.0 * self.noise, 1.0),
                            max(0.7, s.geometric_sd_frac * radius), s.sigmoid_dn, score, dark, edge)
        return score, dark, edge

    def log_likelihood(self, ellipses: np.ndarray, radius: float) -> np.ndarray:
        score, dark_inside, _ = self.line_scores(ellipses, radius)
        return kernels.robust_log_likelihood(score, dark_inside, self.settings.outlier_mad,
                                             self.settings.temper)


def canonical(ellipses: np.ndarray) -> np.ndarray:
    """Major semi-axis first, angle in [0, pi)."""
    out = ellipses.copy()
    out[:, 2:4] = np.abs(out[:, 2:4])
    swap = out[:, 3] > out[:, 2]
    out[swap, 2], out[swap, 3] = out[swap, 3], out[swap, 2].copy()
    out[swap, 4] += np.pi / 2
    out[:, 4] %= np.pi
    return out


def weighted_mean(particles: np.ndarray, weights: np.ndarray) -> Ellipse:
    p = canonical(particles)
    cx, cy, a, b = (weights[:, None] * p[:, :4]).sum(axis=0)
    angle = 0.5 * math.atan2((weights * np.sin(2 * p[:, 4])).sum(), (weights * np.cos(2 * p[:, 4])).sum())
    return Ellipse(float(cx), float(cy), float(a), float(b), angle % math.pi)


class ContourTracker:
    """Methods ``ac`` (refine None), ``ac-em`` (refine "em"), ``ac-dt`` (refine "dt")."""

    def __init__(self, particles: int = 100, refine: str | None = None, prior: ShapePrior | None = None,
                 sequence: bool = False, seed: int = 0, settings: DTSettings | None = None,
                 contour: ContourSettings | None = None) -> None:
        self.n = particles
        self.refine_kind = refine
        self.prior = prior
        self.sequence = sequence
        self.settings = settings or DTSettings()
        self.contour = contour or ContourSettings()
        self.detector = TemplateDetector(self.settings, prior)
        self.rng = np.random.default_rng(seed)
        self.particles: np.ndarray | None = None
        self.lost = True
        self.grey_check = PupilGreyCheck(self.settings.track_confidence)

    def reset(self) -> None:
        self.particles = None
        self.lost = True
        self.grey_check.reset()

    def _initial(self, eye: EyeImage) -> np.ndarray | None:
        """Particles around the blob candidates (found and ranked on the search copy of about
        100 px that the template detector uses, detect.EyeImage) that lie near the most
        pupil-like one: ``start_share`` of them on it (all, by default), the rest spread over
        those candidates; centres within ``start_spread_frac`` radii (sd)."""
        blobs = self.detector.blobs(eye.coarse)[: self.settings.candidates]
        if not blobs:
            return None
        ranked = [e.scaled(1.0 / eye.scale) for e in _rank_for_pupil([b.ellipse for b in blobs], eye.coarse)]
        best = ranked[0]
        near = [e for e in ranked
                if math.hypot(e.cx - best.cx, e.cy - best.cy) < 1.5 * best.radius + e.radius]
        starts = np.array([e.vector() for e in near])
        c = self.contour
        pick = np.where(self.rng.random(self.n) < c.start_share, 0, self.rng.integers(0, len(starts), self.n))
        spread = np.array([e.radius for e in near])[pick]
        particles = starts[pick].copy()
        particles[:, :2] += self.rng.normal(0, 1, (self.n, 2)) * c.start_spread_frac * spread[:, None]
        particles[:, 2:4] *= np.exp(self.rng.normal(0, 0.15, (self.n, 2)))
        particles[:, 4] += self.rng.normal(0, 0.3, self.n)
        return particles

    def _prior(self, radius: float) -> ShapePrior:
        return self.prior or ShapePrior.around(radius, radius, 0.5, 0.2)

    def _step(self, model: ContourModel, particles: np.ndarray,
              broadening: float) -> tuple[np.ndarray, Ellipse]:
        s = self.contour
        radius = float(np.median(np.sqrt(np.abs(particles[:, 2] * particles[:, 3]))))
        sd = np.array([s.position_sd_frac * radius, s.position_sd_frac * radius,
                       s.axis_sd_frac * radius, s.axis_sd_frac * radius, s.angle_sd]) * broadening
        moved = particles + self.rng.normal(0, 1, particles.shape) * sd  # eq. (8)
        moved[:, 2:4] = np.clip(np.abs(moved[:, 2:4]), 1.5, max(model.image.shape) / 2)
        log_w = model.log_likelihood(moved, radius)
        prior = self._prior(radius)
        d = moved[:, 2:4] - prior.mean
        inv = np.linalg.inv(prior.cov)
        log_w -= 0.5 * np.einsum("ni,ij,nj->n", d, inv, d)  # MAP shape prior (4.5)
        w = np.exp(log_w - log_w.max())
        w /= w.sum()
        estimate = weighted_mean(moved, w)
        keep = systematic_resample(w, self.rng)
        return moved[keep], estimate

    def track(self, grey: np.ndarray) -> Detection:
        """One frame: the filter runs at full resolution in a window around the start (the
        best blob candidate, or the last estimate when tracking); on a fresh start it takes up
        to ``single_frame_iterations`` annealed steps, stopping early once the estimate holds
        still (moves under ``settle_frac`` of its radius)."""
        eye = self.detector.eye_image(grey)
        fresh = self.particles is None or not self.sequence or self.lost
        if fresh:
            self.particles = self._initial(eye)
        particles = self.particles
        if particles is None:
            return NOT_FOUND
        centre = Ellipse.from_vector(np.median(particles, axis=0))
        prep = eye.prepared_window(eye.window(centre), default_pupil_scale(eye.grey.shape))
        origin = np.array(prep.origin, float)
        particles[:, :2] -= origin
        model = ContourModel(prep, self.contour)
        steps = self.contour.single_frame_iterations if fresh else 1
        estimate = None
        for k in range(steps):
            broadening = (1.0 / (k + 1)) if fresh else (self.contour.lost_broadening if self.lost else 1.0)
            particles, new = self._step(model, particles, broadening)
            settled = estimate is not None and _moved(new, estimate) < self.contour.settle_frac * new.radius
            estimate = new
            if settled:
                break
        assert estimate is not None
        self.particles = particles
        estimate = self._refine(prep, model, estimate)
        detection = self._judge(prep, estimate)
        if self.refine_kind is not None:
            centre_now = np.median(particles[:, :2], axis=0)
            particles[:, :2] += np.array([estimate.cx, estimate.cy]) - centre_now
        particles[:, :2] += origin
        self.lost = detection.confidence < self.contour.relock_confidence
        if self.sequence:  # lashes and lids in a blink are brighter than the pupil
            detection = self.grey_check.check(detection)
        return _in_region(detection, prep.origin)

    def _refine(self, prep: Prepared, model: ContourModel, estimate: Ellipse) -> Ellipse:
        if self.refine_kind == "dt":
            s = self.settings
            prior = self.prior or ShapePrior.around(estimate.a, estimate.b, s.prior_size_sd,
                                                    s.prior_shape_sd, s.prior_gain)
            refined = fit_template(Template(prep.fit_image), estimate, prior).ellipse
            return refined if _close(refined, estimate) else estimate
        if self.refine_kind == "em":
            return em_refine(model, estimate, self.contour.em_iterations)
        return estimate

    def _judge(self, prep: Prepared, estimate: Ellipse) -> Detection:
        template = Template(prep.smooth, n=int(np.clip(estimate.area, 150, 600)))
        mp, mb = template.contrast(estimate.vector())
        feats = confidence_model.features(estimate, prep, mp, mb, template)
        conf = confidence_model.confidence(feats)
        return Detection(conf >= self.settings.found_threshold, estimate, conf, feats)


def _rank_for_pupil(starts: list[Ellipse], prep: Prepared) -> list[Ellipse]:
    """Blob starts ordered as the template detector would choose them: the darkest clearly
    stepped nested region first (the pupil rather than the iris around it)."""
    plain = Template(prep.smooth, n=300)
    scored = [(selection_score(e, prep, plain)[0], e, plain.contrast(e.vector())) for e in starts]
    best = pick_pupil([(sc, e, mb - mp) for sc, e, (mp, mb) in scored], prep.noise)
    return [best, *(e for e in starts if e is not best)]


def _moved(one: Ellipse, other: Ellipse) -> float:
    return math.hypot(one.cx - other.cx, one.cy - other.cy) + abs(one.radius - other.radius)


def _in_region(detection: Detection, origin: tuple[int, int]) -> Detection:
    """The detection of a window at ``origin`` in eye-region pixels."""
    if detection.ellipse is None:
        return detection
    return replace(detection, ellipse=detection.ellipse.shifted(*origin))


def _close(refined: Ellipse, estimate: Ellipse) -> bool:
    """A refinement is kept only near the contour estimate (it may not jump to the iris)."""
    moved = math.hypot(refined.cx - estimate.cx, refined.cy - estimate.cy)
    ratio = refined.radius / max(estimate.radius, 1e-6)
    return moved < 0.5 * estimate.radius and 0.7 < ratio < 1.4


def em_refine(model: ContourModel, estimate: Ellipse, iterations: int) -> Ellipse:
    """EM contour fitting: E step, each line's expected edge offset (posterior over positions);
    M step, the ellipse fitted (OpenCV) to the moved contour points of dark-inside lines."""
    import cv2

    current = estimate
    for _ in range(iterations):
        x = current.vector()[None, :]
        _, dark_inside, edge = model.line_scores(x, current.radius)
        px, py = line_geometry(x, model.settings.points, 3, np.array([1.0]))
        nx, ny = px[0, :, 2] - px[0, :, 1], py[0, :, 2] - py[0, :, 1]
        points = np.stack([px[0, :, 1] + nx * edge[0], py[0, :, 1] + ny * edge[0]], axis=1)
        keep = dark_inside[0] > 0.5
        if keep.sum() < 6:
            break
        box = cv2.fitEllipse(points[keep].astype(np.float32))
        fitted = Ellipse.from_cv(box)
        if not np.isfinite(fitted.vector()).all() or not _close(fitted, current):
            break
        current = fitted
    return current


def systematic_resample(weights: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    n = len(weights)
    positions = (rng.random() + np.arange(n)) / n
    return np.minimum(np.searchsorted(np.cumsum(weights), positions), n - 1)
