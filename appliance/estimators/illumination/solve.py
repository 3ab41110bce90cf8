"""Solvers: known sun (robust weighted linear least squares per channel, paper section 4) and
unknown sun (coarse hemisphere search, then variable projection over the sun angles with both RGB
intensities with the shadow test inside the model, paper section 5)."""

from __future__ import annotations

import contextlib
import warnings
from collections.abc import Iterator
from dataclasses import dataclass, field
from functools import cache

import numpy as np
from threadpoolctl import ThreadpoolController

from appliance.estimators.illumination.geometry import RAY_OFFSET_M, SceneGeometry
from appliance.estimators.illumination.refine import MAX_STEPS, DirectionFit, refine_direction, ring_search
from appliance.estimators.illumination.samples import Observations, SampleSet

MIN_SAMPLES = 20
MIN_LIT = 8
HIDDEN_RATIO = 0.1  # direct/ambient (green) below this: the sun is hidden by cloud
MAX_CONDITION = 1e4
CLOUD_SHADOW_SHARE = 0.2  # sunlit-modelled samples in a cloud's shadow above this share: cloud_shadow
ROBUST_SCALE_CODES = 1.5  # soft-L1 loss scale floor, in 8-bit codes
CAUCHY_STAGES = 3  # Cauchy fits after the soft-L1 one, each with the MAD scale re-estimated
IRLS_STEPS = 30  # reweighting steps per stage at most (they stop when the fit no longer moves)
IRLS_TOLERANCE = 1e-6  # relative change of the fit below which reweighting stops
FINAL_STEPS = 8  # refinement steps once more with the bounce at the found direction
BOUNCE_REUSE_RAD = np.radians(0.2)  # bounce terms are remade when the sun moved more than this
LOCAL_SEARCH_DEG = 10.0  # tracking: the coarse search only looks this far from the last direction
SAME_START_DEG = 1.0  # starts closer than this to one refined already are skipped
RING_SEARCH = True  # a ring search around the found direction (refine.ring_search) ...
RING_TRACK_DEG = 0.5  # ... in tracking only when the direction moved more than this from the prior
RING_COST_RISE = 1.15  # ... or when the refined cost exceeds the last frame's by this factor
TRACK_REFINE_AGAIN_DEG = 0.5  # tracking from a prediction: refined again with the new bounce beyond this
TRACK_COARSE_SEARCH = False  # tracking from a prediction: no local coarse search (the ring's job)


@cache
def _blas() -> ThreadpoolController:
    return ThreadpoolController()


@contextlib.contextmanager
def single_threaded_blas() -> Iterator[None]:
    """Run BLAS on one thread: the fits here are small, and OpenBLAS's thread pool thrashes on a
    busy two-core machine (an unknown-sun estimate took 3.7 s instead of 0.46 s)."""
    with _blas().limit(limits=1, user_api="blas"):
        yield


@dataclass
class Estimate:
    """One frame's light. Intensities are camera units per unit albedo (see the model)."""

    mode: str
    sun: np.ndarray  # unit vector to the sun, scene frame
    direct: np.ndarray  # (3,) RGB, NaN when it cannot be measured
    ambient: np.ndarray  # (3,) RGB
    rms_residual: float  # linear camera units
    n_lit: int
    n_shadow: int
    condition: float
    status: str  # ok | sun_hidden | cloud_shadow | sun_below_horizon | no_sunlit_samples | too_few_samples
    #              | ill_conditioned
    extra: dict = field(default_factory=dict)


@dataclass
class Model:
    """Everything fixed for a frame except the light: samples, per-sample albedos, geometry."""

    geometry: SceneGeometry
    samples: SampleSet
    albedos: np.ndarray  # (n_surfaces, 3)
    _bounce_cache: tuple = (None, None)
    texture: np.ndarray | None = None  # (n, 3) per-sample albedo over its surface's (an albedo map)
    bounce_gain: np.ndarray | None = None  # (3,) the bounce is made for albedos x this (a calibration's)

    @property
    def k(self) -> np.ndarray:
        k = self.albedos[self.samples.surface]
        return k if self.texture is None else k * self.texture

    def columns(self, sun: np.ndarray | None, bounce_sun: np.ndarray | None = None
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(ambient column (n,3), direct column (n,3), lit (n,)) for a unit sun vector; the bounce
        terms are taken for ``bounce_sun`` when given (held fixed while the solver moves the sun)."""
        s = self.samples
        if sun is None or sun[2] <= 0:
            lit, cos = np.zeros(len(s), bool), np.zeros(len(s))
        else:
            lit = self.geometry.sun_visible(s.points, s.normals, sun)
            cos = np.maximum(0.0, s.normals @ sun)
        beta_a = beta_d = np.zeros((len(s), 3))
        if s.bounce is not None:
            beta_a, beta_d = self._bounce_terms(sun if bounce_sun is None else bounce_sun)
        k = self.k
        return k * (s.sky[:, None] + beta_a), k * ((lit * cos)[:, None] + beta_d), lit


    def _bounce_terms(self, sun: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """Kept while the sun stays within ``BOUNCE_REUSE_RAD`` of the direction they were made for
        (the bounce changes smoothly with the sun; at 5 Hz it is remade about once a minute)."""
        key = None if sun is None or sun[2] <= 0 else np.asarray(sun, float)
        cached_key, cached = self._bounce_cache
        if cached is not None and (cached_key is None) == (key is None) and (
                key is None or float(np.linalg.norm(key - cached_key)) < BOUNCE_REUSE_RAD):
            return cached
        assert self.samples.bounce is not None
        table = self.albedos if self.bounce_gain is None else self.albedos * self.bounce_gain
        terms = self.samples.bounce.terms(table, None if key is None else key)
        self._bounce_cache = (None if key is None else key.copy(), terms)
        return terms


def _shading(model: Model, sun: np.ndarray) -> np.ndarray:
    """S max(0, N . L) of every sample."""
    s = model.samples
    if sun[2] <= 0:
        return np.zeros(len(s))
    return model.geometry.sun_visible(s.points, s.normals, sun) * np.maximum(0.0, s.normals @ sun)


def robust_fit(x_cols: np.ndarray, y: np.ndarray, w: np.ndarray, mask: np.ndarray | None = None,
               stages: int = CAUCHY_STAGES, steps: int = IRLS_STEPS) -> np.ndarray:
    """Non-negative robust weighted least squares, every channel at once: ``x_cols`` (channels, n,
    m) with m = 1 or 2 columns, ``y`` and ``w`` (channels, n); returns (channels, m). A convex
    soft-L1 fit with a small scale (close to L1, so the outliers of a moving object cannot drag it
    far), then Cauchy (redescending) fits from there with the scale re-estimated from the MAD of
    the residuals, so that outliers lose their pull instead of only having it bounded. Each is
    solved by iteratively reweighted least squares on the closed-form normal equations: the
    minimisers a general solver finds (to 1e-6 relative), about 100 times faster. ``mask``
    (channels, n): the rows that count (the others need weight 0; the MAD leaves them out), for
    fitting many frames at once as rows of equal length. ``stages`` Cauchy fits of at most
    ``steps`` reweightings each."""
    xw, yw = x_cols * w[..., None], y * w
    x = _nonnegative_fit(xw, yw, np.ones_like(yw))
    for stage in range(1 + stages):
        residual = (xw @ x[:, :, None])[..., 0] - yw
        scale = np.full(len(yw), ROBUST_SCALE_CODES)
        if stage > 0:
            mad = _mad(residual, mask)
            scale = np.maximum(scale, mad)
        for _ in range(steps):
            ratio = ((xw @ x[:, :, None])[..., 0] - yw) / scale[:, None]
            weight = 1.0 / np.sqrt(1.0 + ratio**2) if stage == 0 else 1.0 / (1.0 + ratio**2)
            previous, x = x, _nonnegative_fit(xw, yw, weight)
            if np.all(np.abs(x - previous) <= IRLS_TOLERANCE * np.maximum(np.abs(x), 1e-9)):
                break
    return x


def _mad(residual: np.ndarray, mask: np.ndarray | None) -> np.ndarray:
    """1.4826 x the median absolute deviation of each row (of its ``mask`` entries)."""
    if mask is None:
        return 1.4826 * np.median(np.abs(residual - np.median(residual, axis=1, keepdims=True)), axis=1)
    masked = np.where(mask, residual, np.nan)
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a row with no entry left: 0 below
        mad = 1.4826 * np.nanmedian(np.abs(masked - np.nanmedian(masked, axis=1, keepdims=True)), axis=1)
    return np.nan_to_num(mad)


def _nonnegative_fit(xw: np.ndarray, yw: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """argmin over x >= 0 of sum weight (xw x - yw)^2 per channel, for one or two columns."""
    weighted = (xw * weight[..., None]).transpose(0, 2, 1)
    normal = weighted @ xw
    right = (weighted @ yw[..., None])[..., 0]
    diagonal = np.diagonal(normal, axis1=1, axis2=2)
    alone = np.maximum(right / np.where(diagonal > 0, diagonal, np.inf), 0.0)  # each column by itself
    if xw.shape[2] == 1:
        return alone
    n00, n01, n11 = normal[:, 0, 0], normal[:, 0, 1], normal[:, 1, 1]
    det = n00 * n11 - n01**2
    safe = np.where(det > 1e-12 * n00 * n11, det, np.inf)
    both = np.stack([n11 * right[:, 0] - n01 * right[:, 1], n00 * right[:, 1] - n01 * right[:, 0]], 1)
    both /= safe[:, None]
    inside = np.isfinite(safe) & np.all(both >= 0.0, axis=1)
    # on the boundary: the better of the two single-column fits (cost relative to x = 0)
    gain = alone * (2.0 * right - diagonal * alone)
    first = gain[:, 0] >= gain[:, 1]
    edge = np.where(first[:, None], [[1.0, 0.0]], [[0.0, 1.0]]) * alone
    return np.where(inside[:, None], both, edge)


def solve_known(model: Model, obs: Observations, sun: np.ndarray, mode: str = "known",
                mask: np.ndarray | None = None) -> Estimate:
    """Fit A and D per channel for a given sun vector on the samples in ``mask`` (default: all);
    say why when D cannot be measured."""
    amb, dirc, lit = model.columns(sun)
    used = obs.used & ~np.isnan(model.k).any(axis=1)
    if mask is not None:
        used &= mask
    n_lit, n_shadow = int((lit & used).sum()), int((~lit & used).sum())
    nan3 = np.full(3, np.nan)
    if used.sum() < MIN_SAMPLES:
        return Estimate(mode, sun, nan3, nan3, float("nan"), n_lit, n_shadow, float("nan"), "too_few_samples")
    with_direct = sun[2] > 0 and n_lit >= MIN_LIT
    cols = np.stack([amb[used].T, dirc[used].T], axis=2) if with_direct else amb[used].T[..., None]
    x = robust_fit(cols, obs.values[used].T, obs.weights[used].T)  # (3, 2 or 1)
    clouded = cloud_shadowed(cols, obs.values[used], lit[used], x) if with_direct else None
    if clouded is not None:  # refit without the samples in the cloud's shadow (the bounce under
        # a cloud is not modelled: taking them as shadowed samples instead was worse, 18 % vs 8 %)
        x = robust_fit(cols[:, ~clouded], obs.values[used][~clouded].T, obs.weights[used][~clouded].T)
    ambient = x[:, 0].copy()
    direct = x[:, 1].copy() if with_direct else np.zeros(3)
    fitted = np.einsum("cnm,cm->nc", cols, x)
    rms = float(np.sqrt(np.mean((fitted - obs.values[used]) ** 2)))
    cols_g = np.column_stack([amb[used, 1], dirc[used, 1]]) if with_direct else amb[used, 1:2]
    norms = np.linalg.norm(cols_g, axis=0)
    condition = float(np.linalg.cond(cols_g / np.where(norms > 0, norms, 1.0)))
    if sun[2] <= 0:
        status = "sun_below_horizon"
    elif not with_direct:
        status, direct = "no_sunlit_samples", nan3
    elif condition > MAX_CONDITION:
        status = "ill_conditioned"
    elif direct[1] < HIDDEN_RATIO * max(ambient[1], 1e-9):
        status = "sun_hidden"
    elif clouded is not None:
        status = "cloud_shadow"
    else:
        status = "ok"
    extra = {} if clouded is None else {"cloud_shadowed": int(clouded.sum())}
    return Estimate(mode, sun, direct, ambient, rms, n_lit, n_shadow, condition, status, extra)


def cloud_shadowed(cols: np.ndarray, values: np.ndarray, lit: np.ndarray, x: np.ndarray) -> np.ndarray | None:
    """Samples modelled sunlit that get far less sun than the others (a cloud's shadow over part
    of the site, however much of it), when they are more than ``CLOUD_SHADOW_SHARE`` of the
    sunlit ones; else None. Each sunlit sample's own direct d = (P - ambient part) / direct column
    (green); the sun's level is the median of those above half the 90th percentile (at least a
    tenth of them in the sun, and the level a sun: direct/ambient above ``HIDDEN_RATIO``), and a
    sample below half of the level is in the cloud's shadow."""
    amb, dirc = cols[1, :, 0], cols[1, :, 1]
    strong = lit & (dirc > 0.3 * amb)  # the sun would outshine the sky here: enough to tell
    if strong.sum() < 2 * MIN_LIT:
        return None
    own = (values[strong, 1] - amb[strong] * x[1, 0]) / dirc[strong]
    bright = own > 0.5 * np.percentile(own, 90)
    level = float(np.median(own[bright]))
    if bright.sum() < MIN_LIT or level < HIDDEN_RATIO * max(float(x[1, 0]), 1e-9) * 3:
        return None
    dark = own < 0.5 * level
    if dark.mean() <= CLOUD_SHADOW_SHARE:
        return None
    out = np.zeros(len(values), bool)
    out[np.flatnonzero(strong)[dark]] = True
    return out


def hemisphere_grid(count: int = 300, min_elevation_deg: float = 1.0) -> np.ndarray:
    """Roughly even unit directions over the upper hemisphere (Fibonacci spiral)."""
    z_low = np.sin(np.radians(min_elevation_deg))
    i = np.arange(count) + 0.5
    z = z_low + (1 - z_low) * i / count
    phi = i * np.pi * (3 - np.sqrt(5))
    r = np.sqrt(1 - z**2)
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), z])


def grid_shading(model: Model, grid: np.ndarray) -> np.ndarray:
    """S max(0, N . L) of every sample for every grid direction, (n, g): the geometry is fixed, so
    the coarse search's shadow rays are cast once per scene, not per frame."""
    s = model.samples
    cos = s.normals @ grid.T  # (n, g)
    pair_point, pair_dir = np.nonzero(cos > 0)
    origins = s.points[pair_point] + s.normals[pair_point] * RAY_OFFSET_M
    lit = np.zeros(cos.shape, bool)
    lit[pair_point, pair_dir] = ~model.geometry.blocked(origins, grid[pair_dir])
    return (lit * np.maximum(0.0, cos)).astype(np.float32)


def _coarse_search(model: Model, obs: Observations, grid: np.ndarray, used: np.ndarray,
                   keep: int, shade: np.ndarray | None = None, prior: np.ndarray | None = None
                   ) -> list[np.ndarray]:
    """Closed-form per-channel fits for every grid direction; the ``keep`` best distinct ones.
    ``shade`` is ``grid_shading(model, grid)`` when it was kept. With a ``prior``, it is scored
    too and only the grid directions that beat it are returned."""
    if prior is not None:
        prior_shade = grid_shading(model, prior[None, :])
        shade = np.hstack([grid_shading(model, grid) if shade is None else shade, prior_shade])
        grid = np.vstack([grid, prior[None, :]])
    rows = np.flatnonzero(used)
    amb = model.columns(None)[0][rows]
    shade = shade[rows] if shade is not None else grid_shading(model, grid)[rows]
    k = model.k[rows]
    cost = np.zeros(len(grid))
    for c in range(3):
        w = obs.weights[rows, c]
        x1 = (amb[:, c] * w)[:, None]  # (n, 1)
        x2 = k[:, c:c + 1] * shade * w[:, None]  # (n, g)
        y = (obs.values[rows, c] * w)[:, None]
        a, b, d = (x1 * x1).sum(0), (x1 * x2).sum(0), (x2 * x2).sum(0)
        e1, e2 = (x1 * y).sum(0), (x2 * y).sum(0)
        det = a * d - b * b
        ok = det > 1e-12 * np.maximum(a * d, 1e-30)
        amb_i = np.where(ok, (d * e1 - b * e2) / np.where(ok, det, 1), e1 / a)
        dir_i = np.where(ok, (a * e2 - b * e1) / np.where(ok, det, 1), 0.0)
        negative = dir_i < 0
        amb_i = np.where(negative, e1 / a, amb_i)
        dir_i = np.where(negative, 0.0, dir_i)
        r = x1 * amb_i + x2 * dir_i - y
        cost += (2 * (np.sqrt(1 + (r / ROBUST_SCALE_CODES) ** 2) - 1)).sum(0)
    order = np.argsort(cost)
    if prior is not None:  # the prior is refined anyway: keep only what scores better than it
        order = order[:int(np.flatnonzero(order == len(grid) - 1)[0])]
    best: list[np.ndarray] = []
    for j in order:
        if all(grid[j] @ other < np.cos(np.radians(15)) for other in best):
            best.append(grid[j])
        if len(best) == keep:
            break
    return best


def _refine(model: Model, obs: Observations, start: np.ndarray, used: np.ndarray,
            steps: int = MAX_STEPS, ring: bool = False) -> tuple[np.ndarray, float]:
    """Refine a sun direction by variable projection over the two angles (``refine``); the
    bounce terms are held at the start direction (they change slowly with the sun)."""
    rows = np.flatnonzero(used)
    weights = obs.weights[rows]
    amb_cols, dir_cols, _ = model.columns(start)
    k = model.k[rows]
    bounce_w = (dir_cols[rows] - k * _shading(model, start)[rows, None]) * weights
    fit = DirectionFit(model.geometry, model.samples.points[rows], model.samples.normals[rows], k * weights,
                       amb_cols[rows] * weights, bounce_w, obs.values[rows] * weights)
    az0 = float(np.arctan2(start[0], start[1]))
    el0 = float(np.arcsin(np.clip(start[2], 0, 1)))
    sun, cost = refine_direction(fit, az0, el0, steps)
    return ring_search(fit, sun, cost) if ring else (sun, cost)


def solve_unknown(model: Model, obs: Observations, grid: np.ndarray, *, prior: np.ndarray | None = None,
                  starts: int = 3, mask: np.ndarray | None = None, final_mask=None,
                  grid_shade: np.ndarray | None = None, refine_mask: np.ndarray | None = None,
                  local: bool = False, search_mask: np.ndarray | None = None,
                  prior_cost: float | None = None) -> Estimate:
    """Sun direction and intensities from the image alone: the ``starts`` best distinct directions
    of a coarse search over ``grid`` (empty: no search) and ``prior`` (last frame's sun) are each
    refined; the lowest cost wins. The search uses the samples in ``mask``; the intensities at the
    found direction come from ``final_mask(sun)`` (a set balanced between sun and shadow).
    ``grid_shade`` is the kept ``grid_shading``; ``refine_mask`` limits the refinement's samples
    (each of its steps re-casts their shadow rays). ``local`` (tracking, with a prior): the coarse
    search covers only the grid within ``LOCAL_SEARCH_DEG`` of the prior. ``search_mask`` limits
    the coarse search's samples (a denser grid on fewer samples). ``prior_cost``: the refined cost
    of the frame the prior came from (the prior then is a prediction, ``Illumination.predict``):
    tracking refines the prior alone, without the local coarse search, refines again with the new
    bounce only beyond ``TRACK_REFINE_AGAIN_DEG``, and ring-searches also when the cost rose."""
    used = obs.used & ~np.isnan(model.k).any(axis=1)
    if mask is not None:
        used &= mask
    if used.sum() < MIN_SAMPLES:
        nan3 = np.full(3, np.nan)
        return Estimate("estimate", np.array([0.0, 0.0, 1.0]), nan3, nan3, float("nan"), 0, 0,
                        float("nan"), "too_few_samples")
    if local and prior is not None and prior_cost is not None and not TRACK_COARSE_SEARCH:
        grid = grid[:0]  # tracking from a prediction: the prior alone, the ring search for the rest
    if local and prior is not None and len(grid):
        near = grid @ np.asarray(prior, float) > np.cos(np.radians(LOCAL_SEARCH_DEG))
        grid, grid_shade = grid[near], None if grid_shade is None else grid_shade[:, near]
    scored_prior = np.asarray(prior, float) if local and prior is not None else None
    searched = used if search_mask is None else used & search_mask
    candidates = (_coarse_search(model, obs, grid, searched, starts, grid_shade, scored_prior)
                  if len(grid) else [])
    if prior is not None:
        candidates.insert(0, np.asarray(prior, float))
    refined = used if refine_mask is None else used & refine_mask
    best, best_cost = None, np.inf
    done: list[np.ndarray] = []
    for start in candidates:
        if any(start @ other > np.cos(np.radians(SAME_START_DEG)) for other in done):
            continue
        done.append(start)
        direction, cost = _refine(model, obs, start, refined)
        if cost < best_cost:
            best, best_cost, best_start = direction, cost, start
    assert best is not None
    # tracking from a predicted prior: the bounce made at the prediction serves a nearby result
    again = BOUNCE_REUSE_RAD if prior_cost is None else np.radians(TRACK_REFINE_AGAIN_DEG)
    moved = float(np.linalg.norm(best - best_start)) >= again
    # tracking: the prior was ring-searched before; again only when the sun left it
    ring = RING_SEARCH and (not local or prior is None
                            or float(np.linalg.norm(best - prior)) > np.radians(RING_TRACK_DEG)
                            or (prior_cost is not None and best_cost > RING_COST_RISE * prior_cost))
    if (model.samples.bounce is not None and moved) or ring:  # the bounce at the found sun
        best, best_cost = _refine(model, obs, best, refined, steps=FINAL_STEPS, ring=ring)
    result = solve_known(model, obs, best, "estimate", final_mask(best) if final_mask else mask)
    result.extra["cost"] = best_cost
    return result
