"""Self-calibration of the albedos from a time-lapse with the sun known from time and site.

Per channel the image is ``P_jf = k_j ((C_j + b_a,j(k)) A_f + (S_jf cos_jf + b_d,jf(k)) D_f)``.
Without the bounce terms b, ``k -> s k`` with ``A, D -> A / s, D / s`` changes nothing: one scale
per channel is free. The bounce of order n is of degree n in the albedos, so under that change it
scales by ``s^n``: the interreflection is what fixes the absolute albedo (and the direct/ambient
ratio depends on it, through the bounce). So each round (1) fits relative albedos and every
frame's light jointly with the bounce held (robust least squares; the scale is a gauge there),
then (2) profiles the scale per channel: the albedos times s, the bounce recomputed, every frame's
light refitted, the robust cost minimised over s on a grid with a parabola through the best three.
Between rounds the no-change selection of paper 13 takes out of a frame what changed in it
(a moving object, a cloud's shadow: each sample's albedo as the frame reads it against its own
median over the frames) and the samples that do not fit their surface (a painted patch); it
never drops most of a surface from a frame for disagreeing with the fit, and every frame weighs
the same, so one odd frame cannot bend the albedos and then outweigh the others. What stays
ambiguous: nothing in the model, but the scale rests on the bounce alone (a few to 30 % of the
signal), so an error in the bounce model (three bounces, patches) moves it; see docs/illumination.md."""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares
from scipy.stats import chi2

from appliance.errors import ConfigError
from appliance.estimators.illumination.gauge import Gauge
from appliance.estimators.illumination.interreflection import gather_many
from appliance.estimators.illumination.pipeline import Illumination
from appliance.estimators.illumination.samples import observe
from appliance.estimators.illumination.solve import cloud_shadowed, robust_fit, single_threaded_blas

CHANGE_P = 0.01  # paper 13: no-change when the summed squared standardised residuals < chi2(3, 0.99)
SCALE_RANGE = (0.25, 4.0)  # first round's search for the per-channel scale, times the start
SCALE_STEPS = 13  # grid points of the first round (log-spaced: 26 % apart)
FINE_RANGE = 0.1  # later rounds search +-10 % around the last scale ...
FINE_STEPS = 7  # ... in 3.3 % steps (a parabola through the best three)
FIT_STAGES, FIT_STEPS = 1, 10  # each frame's light: soft-L1 then one Cauchy fit, 10 reweightings each
SETTLED = 0.005  # rounds stop when the scale moved less than 0.5 % (after the second)
RELATIVE_STEPS = 2  # albedo refits per scale candidate
START_STEPS = 1  # median-ratio albedo update(s) on every sample before the cloud-shadow test
CAUCHY_FLOOR = 1.0  # codes: lower bound of the residual scale in the robust cost


@dataclass
class SelfCalibration:
    albedos: np.ndarray  # (n_surfaces, 3)
    light: np.ndarray  # (frames, 2, 3): direct, ambient
    albedo_sd: np.ndarray  # (n_surfaces, 3) standard deviation (NaN: not calibrated)
    scale_source: str  # absolute (albedos given), interreflection, relative (no bounce: mean = reference)
    gauge: Gauge  # the reference that fixed the per-channel common scale
    scale: np.ndarray  # (3,) the last round's factor on the albedos
    scale_sd: np.ndarray  # (3,) relative standard deviation of the scale (leave-one-frame-out)
    bounce_gain: np.ndarray  # (3,) the bounce is made for albedos x this (1 but with grey and bounce fit)
    bounce_gain_sd: np.ndarray  # (3,) its standard deviation (leave-one-frame-out)
    samples: np.ndarray  # (n_surfaces,) samples per surface that were used
    changed: float  # share of (frame, sample) pairs the no-change test took out
    frame_weights: np.ndarray  # (frames, 3) the fit's weight of each frame (all 1: frames weigh the same)
    rounds: int  # rounds run (they stop when the scale has settled)
    warnings: tuple[str, ...] = ()  # why this time-lapse may not self-calibrate well
    sd_terms: dict[str, np.ndarray] = field(default_factory=dict)  # albedo_sd's parts, (n_surfaces, 3) each


START = 0.5  # albedo every unknown surface starts from when the bounce's strength is profiled
MIN_FRAMES = 6  # fewer frames: warned (each frame adds two unknowns per channel)
MIN_SUN_MOTION_DEG = 5.0  # the sun's largest angle between two frames below this: warned


def self_calibrate(illumination: Illumination, frames: list[tuple[np.ndarray, np.ndarray]],
                   rounds: int = 8, gauge: Gauge | None = None, bounce: str = "fit") -> SelfCalibration:
    """Albedos and per-frame light from (image, sun vector) frames, the per-channel common scale
    fixed by ``gauge`` (default: ``known`` when the scene file gives any albedo, else grey world
    0.5; see ``gauge.py``). With grey world, ``bounce`` "fit" fits the bounce's strength from the
    images (``bounce_gain``: the direct/ambient ratio does not follow the reference); "gauge"
    makes the bounce for the gauged albedos."""
    if gauge is None:
        given = illumination.scene.albedos()[np.unique(illumination.samples.surface)]
        gauge = Gauge("known") if (~np.isnan(given).any(axis=1)).any() else Gauge("grey")
    with single_threaded_blas():
        return _self_calibrate(illumination, frames, max(rounds, 1), gauge, bounce)


class FrameSet:
    """The calibration frames' samples with everything that does not depend on the albedos kept:
    shading (frames, n), each frame's patch sunlight, values and weights (frames, n, 3)."""

    def __init__(self, ill: Illumination, frames: list[tuple[np.ndarray, np.ndarray]],
                 bounce_gain: np.ndarray | None = None) -> None:
        """``bounce_gain`` (3,): the bounce made for the albedos times it (a calibration's)."""
        s = ill.samples
        self.gain = np.ones(3) if bounce_gain is None else np.asarray(bounce_gain, float)
        self.ill, self.surface, self.sky = ill, s.surface, s.sky
        observations = [observe(f[0], s, ill.scene.camera.response) for f in frames]
        self.values = np.stack([o.values for o in observations])
        self.weights = np.stack([o.weights for o in observations])
        self.used = np.stack([o.used for o in observations])
        suns = [np.asarray(f[1], float) for f in frames]
        self.shade = np.stack([ill.geometry.sun_visible(s.points, s.normals, sun)
                               * np.maximum(0.0, s.normals @ sun) if sun[2] > 0 else np.zeros(len(s))
                               for sun in suns])
        self.bounce = s.bounce
        self._columns: tuple[bytes | None, tuple[np.ndarray, np.ndarray]] = (None, (np.zeros(0), np.zeros(0)))
        self.patch_sun = (np.stack([self.bounce.patch_sunlight(sun) for sun in suns], axis=1)
                          if self.bounce is not None else None)

    def __len__(self) -> int:
        return len(self.values)

    def columns(self, table: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(ambient, direct) columns (frames, n, 3) for the albedo table, as ``Model.columns``
        (the last table's kept)."""
        tag = np.asarray(table, float).tobytes()
        if self._columns[0] != tag:
            self._columns = (tag, self._make_columns(table))
        return self._columns[1]

    def _make_columns(self, table: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        k = table[self.surface]
        amb = np.broadcast_to(self.sky[:, None], k.shape)
        dirc = np.broadcast_to(self.shade[:, :, None], (len(self), *k.shape))
        if self.bounce is not None and self.patch_sun is not None:
            bounce_table = table * self.gain
            amb = amb + gather_many(self.bounce, bounce_table, self.bounce.patch_sky[:, None])[:, 0]
            dirc = dirc + gather_many(self.bounce, bounce_table, self.patch_sun).transpose(1, 0, 2)
        return np.broadcast_to(k * amb, dirc.shape), k * dirc

    def lights(self, table: np.ndarray, keep: np.ndarray) -> np.ndarray:
        """(frames, 2, 3) direct and ambient of every frame: the known-sun robust fit, all frames
        and channels in one batch (rows of the samples in ``keep``)."""
        amb, dirc = self.columns(table)
        f, n, _ = amb.shape
        cols = np.stack([amb, dirc], axis=-1).transpose(0, 2, 1, 3).reshape(f * 3, n, 2)
        mask = np.repeat(keep[:, None, :], 3, axis=1).reshape(f * 3, n)
        y = self.values.transpose(0, 2, 1).reshape(f * 3, n)
        w = self.weights.transpose(0, 2, 1).reshape(f * 3, n) * mask
        x = robust_fit(cols, y, w, mask, stages=FIT_STAGES, steps=FIT_STEPS).reshape(f, 3, 2)
        return np.stack([x[:, :, 1], x[:, :, 0]], axis=1)

    def clouded(self, table: np.ndarray, light: np.ndarray) -> np.ndarray:
        """(frames, n) samples modelled sunlit that lie in a cloud's shadow (``cloud_shadowed``
        of the known-sun fit), for the light of each frame's sunlit part."""
        amb, dirc = self.columns(table)
        out = np.zeros(self.used.shape, bool)
        for f in range(len(self)):
            rows = np.flatnonzero(self.used[f])
            cols = np.stack([amb[f, rows].T, dirc[f, rows].T], axis=2)
            x = np.stack([light[f, 1], light[f, 0]], axis=1)  # (3, 2): ambient, direct
            found = cloud_shadowed(cols, self.values[f, rows], self.shade[f, rows] > 0, x)
            if found is not None:
                out[f, rows[found]] = True
        return out

    def residuals(self, table: np.ndarray, light: np.ndarray) -> np.ndarray:
        """(frames, n, 3) weighted residuals in codes."""
        amb, dirc = self.columns(table)
        return (amb * light[:, None, 1] + dirc * light[:, None, 0] - self.values) * self.weights


def _anchors(ill: Illumination, surfaces: np.ndarray, gauge: Gauge) -> tuple[np.ndarray, np.ndarray]:
    """Which calibrated surfaces fix the scale (bool per surface; none: grey world or
    interreflection) and the per-channel mean albedo they keep."""
    given = ill.scene.albedos()[surfaces]
    if gauge.kind == "grey" or gauge.kind == "interreflection":
        return np.zeros(len(surfaces), bool), np.full(3, gauge.reference)
    if gauge.kind == "surface":
        names = [ill.scene.surfaces[i].name for i in surfaces]
        if gauge.surface not in names:
            raise ConfigError(f"gauge surface:{gauge.surface}: not a surface with sample pixels "
                              f"(those are {', '.join(names)})", str(ill.scene.path))
        anchors = np.array([n == gauge.surface for n in names])
        if np.isnan(given[anchors]).any():
            raise ConfigError(f"gauge surface:{gauge.surface}: the scene file gives it no albedo",
                              str(ill.scene.path))
    else:
        anchors = ~np.isnan(given).any(axis=1)
        if not anchors.any():
            raise ConfigError("gauge known: the scene file gives no surface's albedo", str(ill.scene.path))
    return anchors, given[anchors].mean(axis=0)


def _self_calibrate(ill: Illumination, frames: list[tuple[np.ndarray, np.ndarray]], rounds: int,
                    gauge: Gauge, bounce: str) -> SelfCalibration:
    table = ill.model.albedos.copy()
    surfaces = np.unique(ill.samples.surface)
    given = ill.scene.albedos()[surfaces]
    anchors, target = _anchors(ill, surfaces, gauge)
    # the bounce's strength from the images (profiled scale), unless known albedos fix it
    profile = ill.samples.bounce is not None and (
        gauge.kind == "interreflection" or (gauge.kind == "grey" and bounce == "fit"))
    # profiled, the start is the same for any reference (the reference only rescales at the end)
    table[surfaces] = np.where(anchors[:, None], given, START if profile else target)
    data = FrameSet(ill, frames)
    keep = data.used.copy()
    # the albedos from every sample first: against grey 0.5 a dark surface would read as a cloud's
    # shadow (own direct far below the others') and be left out of its own calibration
    for _ in range(START_STEPS):
        table = _albedos_given_light(data, table, data.lights(table, keep), keep, surfaces)
    light = data.lights(table, keep)
    keep &= ~data.clouded(table, light)
    light = data.lights(table, keep)
    table = _albedos_given_light(data, table, light, keep, surfaces)
    scale, scale_sd, jac_sd = np.ones(3), np.full(3, np.nan), np.full((len(table), 3), np.nan)
    done = 0
    for round_ in range(rounds):
        done = round_ + 1
        table, light, jac_sd = _joint_fit(data, table, light, surfaces, keep)
        if not profile:  # the stated reference fixes the scale
            factor = target / (table[surfaces][anchors] if anchors.any() else table[surfaces]).mean(axis=0)
            scale_sd = np.zeros(3)
        else:
            factor, scale_sd = _search_scale(data, table, keep, round_ == 0, surfaces)
        table[surfaces] *= factor
        light /= factor
        scale = scale * factor
        keep = _no_change(data, table, keep)
        if round_ > 0 and np.all(np.abs(np.log(factor)) < SETTLED):
            break
    light = data.lights(table, keep)
    terms = {"split": np.nan_to_num(_lit_shadow_split(data, table, light, keep, surfaces)),
             "frames": _frame_scatter(data, table, light, keep, surfaces),
             "surfaces": _surface_jackknife(data, table, keep, surfaces),
             "gain": (_gain_bend(data, table, keep, surfaces, np.nan_to_num(scale_sd)) if profile
                      else np.zeros_like(table))}
    gain, gain_sd = np.ones(3), np.nan_to_num(scale_sd) if profile else np.zeros(3)
    if profile and gauge.kind == "grey":  # the reference fixes the albedos, the bounce keeps its fit
        factor = target / table[surfaces].mean(axis=0)
        table[surfaces] *= factor
        light /= factor
        jac_sd, gain = jac_sd * factor, 1.0 / factor
        terms = {name: term * factor for name, term in terms.items()}
        scale_sd = np.zeros(3)  # the albedos' scale is the reference's; its doubt is the gain's
    ill.set_albedos(table, None if np.allclose(gain, 1.0) else gain)
    terms = {"noise": np.nan_to_num(jac_sd), "scale": table * np.nan_to_num(scale_sd), **terms}
    sd = np.sqrt(sum(term**2 for term in terms.values()))
    counts = np.bincount(ill.samples.surface, minlength=len(table))
    changed = 1.0 - keep.sum() / max(int(data.used.sum()), 1)
    rows = np.isin(np.arange(len(table)), surfaces)
    return SelfCalibration(table, light, np.where(rows[:, None], sd, np.nan),
                           _scale_source(bool(anchors.any()), profile and gauge.kind == "interreflection"),
                           gauge, scale, scale_sd, gain, gain * gain_sd, counts, float(changed),
                           np.ones((len(data), 3)),
                           done, tuple(_warnings(ill, data, frames, keep, surfaces)),
                           {name: np.where(rows[:, None], term, np.nan) for name, term in terms.items()})


def _lit_shadow_split(data: FrameSet, table: np.ndarray, light: np.ndarray, keep: np.ndarray,
                      surfaces: np.ndarray) -> np.ndarray:
    """(n_surfaces, 3) half the difference between a surface's albedo from its samples with much
    and with little direct light (the fitted light held): zero when the model explains both alike,
    so a model error (bounce, sky, geometry) shows in it. Much and little: sunlit and shadowed
    where the surface is seen both ways, else above and below its median direct share of the
    modelled irradiance (the sun's angle changes over the frames). NaN below 5 samples a side."""
    amb, dirc = data.columns(table)
    direct = dirc[..., 1] * light[:, None, 0, 1]
    with np.errstate(invalid="ignore", divide="ignore"):
        share = direct / (amb[..., 1] * light[:, None, 1, 1] + direct)
    lit = data.shade > 0
    high = lit.copy()
    owner = np.broadcast_to(data.surface, keep.shape)
    for s in surfaces:
        rows = keep & (owner == s)
        if (rows & lit).sum() < 5 or (rows & ~lit).sum() < 5:
            high[owner == s] = share[owner == s] > np.median(share[rows]) if rows.any() else False
    out = np.full((len(table), 3), np.nan)
    from_high = _albedos_given_light(data, table, light, keep & high, surfaces, missing=np.nan)
    from_low = _albedos_given_light(data, table, light, keep & ~high, surfaces, missing=np.nan)
    out[surfaces] = 0.5 * np.abs(from_high[surfaces] - from_low[surfaces])
    return out


def _gain_bend(data: FrameSet, table: np.ndarray, keep: np.ndarray, surfaces: np.ndarray,
               gain_sd: np.ndarray) -> np.ndarray:
    """(n_surfaces, 3) how far the relative albedos move when the bounce's strength is one
    standard deviation off (half the difference of the refits at gain x (1 +- sd), the mean kept):
    the bounce bends the albedos relative to each other, so the gain's doubt is theirs too."""
    moved = [_relative_refit(data, table * (1 + sign * gain_sd), keep, surfaces) / (1 + sign * gain_sd)
             for sign in (1.0, -1.0)]
    out = np.zeros((len(table), 3))
    out[surfaces] = 0.5 * np.abs(moved[0][surfaces] - moved[1][surfaces])
    return out


def _surface_jackknife(data: FrameSet, table: np.ndarray, keep: np.ndarray,
                       surfaces: np.ndarray) -> np.ndarray:
    """(n_surfaces, 3) jackknife over the surfaces: each frame's light fitted without one surface,
    every albedo (the left-out one's too) from that light, the mean kept; the spread says how much
    an albedo depends on which surfaces the light was read from, i.e. how far the model's
    surfaces disagree (a surface never in shadow has its albedo only through the others' light)."""
    owner = np.broadcast_to(data.surface, keep.shape)
    mean = table[surfaces].mean(axis=0)
    out = np.zeros((len(table), 3))
    if len(surfaces) < 3:
        return out
    rows = []
    for q in surfaces:
        light = data.lights(table, keep & (owner != q))
        found = _albedos_given_light(data, table, light, keep, surfaces)[surfaces]
        rows.append(found * mean / found.mean(axis=0))
    left_out = np.array(rows)
    n = len(surfaces)
    out[surfaces] = np.sqrt((n - 1) / n * ((left_out - left_out.mean(axis=0)) ** 2).sum(axis=0))
    return out


def _frame_scatter(data: FrameSet, table: np.ndarray, light: np.ndarray, keep: np.ndarray,
                   surfaces: np.ndarray) -> np.ndarray:
    """(n_surfaces, 3) each albedo's spread relative to the others over the frames: per frame the
    surfaces' albedos (median ratio, the fitted light held) divided by their mean (a frame's light
    error is common to all), the standard deviation over the frames, not divided down by their
    number: what varies between frames is mostly model error that follows the sun's path and the
    frames share (it does not average out). Zero where a surface is seen in fewer than 3 frames."""
    frames = np.arange(len(data))[:, None]
    per_frame = np.stack([_albedos_given_light(data, table, light, keep & (frames == f), surfaces,
                                               missing=np.nan)[surfaces] for f in range(len(data))])
    with np.errstate(invalid="ignore"):
        relative = per_frame / np.nanmean(per_frame, axis=1, keepdims=True) * table[surfaces].mean(axis=0)
    seen = np.isfinite(relative).sum(axis=0)
    out = np.zeros((len(table), 3))
    with np.errstate(invalid="ignore", divide="ignore"):
        spread = np.nanstd(relative, axis=0, ddof=1)
    out[surfaces] = np.where(seen >= 3, np.nan_to_num(spread), 0.0)
    return out


def _warnings(ill: Illumination, data: FrameSet, frames: list[tuple[np.ndarray, np.ndarray]],
              keep: np.ndarray, surfaces: np.ndarray) -> list[str]:
    """What makes this time-lapse a weak self-calibration: few frames, little sun motion, surfaces
    never or always in shadow."""
    out = []
    if len(frames) < MIN_FRAMES:
        out.append(f"only {len(frames)} frames (at least {MIN_FRAMES} advised): the albedos rest on "
                   "few lights")
    suns = np.array([f[1] for f in frames], float)
    up = suns[suns[:, 2] > 0] if len(suns) else suns
    motion = float(np.degrees(np.arccos(np.clip((up @ up.T).min(), -1.0, 1.0)))) if len(up) > 1 else 0.0
    if motion < MIN_SUN_MOTION_DEG:
        out.append(f"the sun moved {motion:.1f} deg over the frames (at least {MIN_SUN_MOTION_DEG:g} "
                   "advised): frames further apart in time separate the direct and the ambient light")
    lit = (data.shade > 0) & keep
    for s in surfaces:
        rows = keep & (data.surface == s)[None, :]
        name = ill.scene.surfaces[s].name
        if rows.sum() == 0:
            out.append(f"surface {name}: no sample kept in any frame")
        elif not (lit & rows).any():
            out.append(f"surface {name}: never sunlit in the frames: its albedo rests on the sky alone")
        elif (lit & rows).sum() == rows.sum():
            out.append(f"surface {name}: never in shadow in the frames: its albedo and the light's "
                       "split are not checked against each other")
    if not (keep & (data.shade <= 0)).any():
        out.append("no sample is in shadow in any frame: the direct/ambient split rests on the sky "
                   "visibility alone")
    return out


def _scale_source(anchored: bool, profiled: bool) -> str:
    """How the per-channel scale was fixed, as the calibration file's ``scale`` says it."""
    return "absolute" if anchored else "interreflection" if profiled else "relative"


def _albedos_given_light(data: FrameSet, table: np.ndarray, light: np.ndarray, keep: np.ndarray,
                         surfaces: np.ndarray, missing: float | None = None) -> np.ndarray:
    """Per surface and channel the median ratio of the values to the modelled irradiance (a surface
    with fewer than 5 samples keeps its value, or gets ``missing``)."""
    amb, dirc = data.columns(table)
    k = table[data.surface]
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = data.values / ((amb * light[:, None, 1] + dirc * light[:, None, 0]) / k)
    owner = np.broadcast_to(data.surface, keep.shape)
    table = table.copy()
    for s in surfaces:
        rows = keep & (owner == s)
        if rows.sum() < 5:
            if missing is not None:
                table[s] = missing
            continue
        value = np.median(ratio[rows], axis=0)
        table[s] = np.where(np.isfinite(value) & (value > 0), value, table[s])
    return table


def _joint_fit(data: FrameSet, table: np.ndarray, light: np.ndarray, surfaces: np.ndarray,
               keep: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Robust least squares per channel over (albedo per surface, A and D per frame), the bounce
    held at ``table`` and the mean albedo kept (the scale is a gauge here); also each albedo's
    standard deviation from the fit's Jacobian (the scale direction projected out)."""
    owner = np.searchsorted(surfaces, data.surface)
    k = table[data.surface]
    amb, dirc = data.columns(table)
    amb, dirc = amb / k, dirc / k
    n_s, n_f = len(surfaces), len(data)
    frame = np.broadcast_to(np.arange(n_f)[:, None], keep.shape)[keep]
    sample_owner = np.broadcast_to(owner, keep.shape)[keep]
    table, light = table.copy(), light.copy()
    sd = np.full((len(table), 3), np.nan)
    for c in range(3):
        w = data.weights[..., c][keep]
        x0 = np.concatenate([table[surfaces, c], light[:, 1, c], light[:, 0, c]])
        x, sd_c = _bilinear_fit(amb[..., c][keep], dirc[..., c][keep], data.values[..., c][keep], w,
                                sample_owner, frame, x0, n_s)
        gauge = x0[:n_s].mean() / max(x[:n_s].mean(), 1e-12)  # the bounce is held: keep the scale
        x = np.concatenate([x[:n_s] * gauge, x[n_s:] / gauge])
        sd_c = sd_c * gauge
        table[surfaces, c], light[:, 1, c], light[:, 0, c] = x[:n_s], x[n_s:n_s + n_f], x[n_s + n_f:]
        sd[surfaces, c] = sd_c
    return table, light, sd


def _bilinear_fit(a: np.ndarray, d: np.ndarray, y: np.ndarray, w: np.ndarray, s_idx: np.ndarray,
                  f_idx: np.ndarray, x0: np.ndarray, n_s: int) -> tuple[np.ndarray, np.ndarray]:
    """Minimise sum rho(w (k_s (a A_f + d D_f) - y)) over x = (k per surface, A, D per frame);
    returns x and the albedos' standard deviations (Jacobian, robust residual scale)."""
    n_f = (len(x0) - n_s) // 2
    rows = np.arange(len(y))

    def residuals(x: np.ndarray) -> np.ndarray:
        k, amb, dirc = x[:n_s], x[n_s:n_s + n_f], x[n_s + n_f:]
        return w * (k[s_idx] * (a * amb[f_idx] + d * dirc[f_idx]) - y)

    def jacobian(x: np.ndarray) -> np.ndarray:
        k, amb, dirc = x[:n_s], x[n_s:n_s + n_f], x[n_s + n_f:]
        jac = np.zeros((len(y), len(x)))
        jac[rows, s_idx] = w * (a * amb[f_idx] + d * dirc[f_idx])
        jac[rows, n_s + f_idx] = w * k[s_idx] * a
        jac[rows, n_s + n_f + f_idx] = w * k[s_idx] * d
        return jac

    fit = least_squares(residuals, np.maximum(x0, 1e-4), jac=jacobian, bounds=(0.0, np.inf), loss="cauchy",
                        f_scale=3.0, x_scale=np.maximum(x0, 1e-2), max_nfev=60)
    jac = jacobian(fit.x)
    gauge = np.concatenate([fit.x[:n_s], -fit.x[n_s:]])  # k -> (1+e) k, light -> light / (1+e)
    gauge /= np.linalg.norm(gauge)
    normal = jac.T @ jac + np.outer(gauge, gauge) * np.trace(jac.T @ jac)
    residual = residuals(fit.x)
    sigma = 1.4826 * np.median(np.abs(residual))
    try:
        cov = np.linalg.inv(normal) * sigma**2
    except np.linalg.LinAlgError:
        return fit.x, np.full(n_s, np.nan)
    return fit.x, np.sqrt(np.maximum(np.diag(cov)[:n_s], 0.0))


def _search_scale(data: FrameSet, table: np.ndarray, keep: np.ndarray, first: bool,
                  surfaces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The per-channel scale factor: a wide grid in the first round, then a fine one around the
    current scale, moved on while the minimum lies at its end."""
    if first:
        return _profile_scale(data, table, keep, np.geomspace(*SCALE_RANGE, SCALE_STEPS), surfaces)
    total, sd = np.ones(3), np.full(3, np.nan)
    for _ in range(4):
        factors = np.geomspace(1 - FINE_RANGE, 1 + FINE_RANGE, FINE_STEPS)
        factor, sd = _profile_scale(data, table * total, keep, factors, surfaces)
        total *= factor
        if np.all(np.abs(np.log(factor)) < 0.9 * np.log(1 + FINE_RANGE)):
            break
    return total, sd


def _profile_scale(data: FrameSet, table: np.ndarray, keep: np.ndarray, factors: np.ndarray,
                   surfaces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per channel the factor on all albedos that minimises the robust cost (bounce recomputed,
    every frame's light refitted), and its relative standard deviation from leaving one frame out."""
    scale = _pooled_scale(data.residuals(table, data.lights(table, keep)), keep)
    costs = np.zeros((len(factors), len(data), 3))
    for i, factor in enumerate(factors):
        scaled = _relative_refit(data, table * factor, keep, surfaces)
        r = data.residuals(scaled, data.lights(scaled, keep)) / scale
        costs[i] = (np.log1p(r**2) * keep[..., None]).sum(axis=1)
    best = _parabola_minimum(np.log(factors), costs.sum(axis=1))
    dropped = [_parabola_minimum(np.log(factors), costs.sum(axis=1) - costs[:, f]) for f in range(len(data))]
    n = len(data)
    jackknife = np.sqrt((n - 1) / n * ((np.array(dropped) - np.mean(dropped, axis=0)) ** 2).sum(axis=0))
    return np.exp(best), jackknife


def _relative_refit(data: FrameSet, table: np.ndarray, keep: np.ndarray, surfaces: np.ndarray,
                    steps: int = RELATIVE_STEPS) -> np.ndarray:
    """The albedos relative to each other refitted for the bounce at this scale (alternating
    light and albedo fits, the mean albedo per channel kept): the bounce bends them with the scale."""
    mean = table[surfaces].mean(axis=0)
    for _ in range(steps):
        table = _albedos_given_light(data, table, data.lights(table, keep), keep, surfaces)
        table[surfaces] *= mean / table[surfaces].mean(axis=0)
    return table


def _parabola_minimum(x: np.ndarray, cost: np.ndarray) -> np.ndarray:
    """Per column of ``cost`` (len(x), 3), the minimum of a parabola through the best grid point
    and its neighbours (the grid's end when the best is at an end)."""
    out = np.zeros(cost.shape[1])
    for c in range(cost.shape[1]):
        i = int(np.argmin(cost[:, c]))
        if i == 0 or i == len(x) - 1:
            out[c] = x[i]
            continue
        (x0, x1, _), (y0, y1, y2) = x[i - 1:i + 2], cost[i - 1:i + 2, c]
        curvature = y0 - 2 * y1 + y2
        out[c] = x1 + (0.5 * (x1 - x0) * (y0 - y2) / curvature if curvature > 0 else 0.0)
    return out


def _pooled_scale(residuals: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """(3,) the residual scale (codes) of every frame: the MAD of all frames' kept samples
    together. One scale for all frames: a frame that differs from the others (a cloud's shadow
    over half of it) is judged by theirs, not its own."""
    masked = np.where(keep[..., None], np.abs(residuals), np.nan).reshape(-1, 3)
    with np.errstate(all="ignore"):
        mad = 1.4826 * np.nanmedian(masked, axis=0)
    return np.maximum(np.nan_to_num(mad, nan=CAUCHY_FLOOR), CAUCHY_FLOOR)


def _changed_between_frames(data: FrameSet, table: np.ndarray, light: np.ndarray,
                            keep: np.ndarray) -> np.ndarray:
    """(frames, n) paper 13's change test between frames: per sample and frame the log of its
    value over the modelled irradiance (its albedo as that frame reads it, free of the albedo the
    fit gives it) against the sample's median over the frames in the same state (sunlit or in
    shadow: an error of the light's split must not read as a change), standardised per channel
    by the MAD of all frames' deviations, squared and summed over the channels, against
    chi-square(3) at 1 - CHANGE_P. What a frame's light explains (an exposure change) leaves the
    ratio; a cloud's shadow over part of the view or a moving object does not. A sample seen in
    fewer than 3 frames in a state is not tested in it."""
    with warnings.catch_warnings():  # samples not seen in a state: all-NaN slices, left NaN
        warnings.simplefilter("ignore", RuntimeWarning)
        return _changed(data, table, light, keep)


def _changed(data: FrameSet, table: np.ndarray, light: np.ndarray, keep: np.ndarray) -> np.ndarray:
    amb, dirc = data.columns(table)
    k = table[data.surface]
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = np.log(data.values / ((amb * light[:, None, 1] + dirc * light[:, None, 0]) / k))
    ok = keep & np.isfinite(ratio).all(axis=2)
    lit = data.shade > 0
    deviation = np.full(ratio.shape, np.nan)
    tested = np.zeros(keep.shape, bool)
    for state in (lit, ~lit):
        rows = ok & state
        enough = rows.sum(axis=0) >= 3
        with np.errstate(all="ignore"):
            centre = np.nanmedian(np.where(rows[..., None], ratio, np.nan), axis=0)
        here = rows & enough[None, :]
        deviation = np.where(here[..., None], ratio - centre, deviation)
        tested |= here
    # a surface's shift in a frame (its median deviation) is the light's or the model's error as
    # far as such shifts go (within sqrt(chi2(1)) of their MAD over all frames and surfaces);
    # beyond, it is a change (a cloud's shadow over most of the surface)
    owners = np.unique(data.surface)
    shift = np.stack([np.nanmedian(deviation[:, data.surface == q], axis=1) for q in owners], axis=1)
    bound = np.sqrt(chi2.ppf(1 - CHANGE_P, 1)) * 1.4826 * np.nanmedian(np.abs(shift).reshape(-1, 3), axis=0)
    shift = np.clip(np.nan_to_num(shift), -bound, bound)
    deviation -= shift[:, np.searchsorted(owners, data.surface)]
    with np.errstate(all="ignore"):
        scale = 1.4826 * np.nanmedian(np.abs(deviation).reshape(-1, 3), axis=0)
    scale = np.where(np.isfinite(scale) & (scale > 0), scale, np.inf)
    score = np.nansum((deviation / scale) ** 2, axis=2)
    return tested & (score > chi2.ppf(1 - CHANGE_P, 3))


def _no_change(data: FrameSet, table: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """Paper 13's no-change selection: per frame out what a cloud's shadow covers and what changed
    between frames (``_changed_between_frames``); per sample, in every frame, out a sample that
    does not fit its surface (a painted patch, a wrong mesh): per channel the median over the
    frames of its residuals over the frames' pooled scale (``_pooled_scale``), over the MAD of
    all samples' such medians, squared and summed over the channels, above chi-square(3) at
    1 - CHANGE_P, unless most of its surface is (an outlier is a minority: then the fit is wrong
    for that surface, not its samples). Neither drops a whole surface from a frame for the fit's
    sake: a surface the fit disagrees with in some frames (a model error that follows the sun's
    path) stays in all of them, and a frame cannot bend the albedos towards itself and then drop
    the others. The light is fitted on the previous selection ``keep``."""
    light = data.lights(table, keep)
    base = data.used & ~data.clouded(table, light)
    base &= ~_changed_between_frames(data, table, light, base)
    light = data.lights(table, base & keep)
    residuals = data.residuals(table, light)
    r = residuals / _pooled_scale(residuals, base)
    odd = base & ((r**2).sum(axis=2) > chi2.ppf(1 - CHANGE_P, 3))
    for q in np.unique(data.surface):  # an outlier is a minority: most of a surface odd is the fit's error
        cols = data.surface == q
        wrong = odd[:, cols].sum(axis=1) > 0.5 * base[:, cols].sum(axis=1)
        odd[np.ix_(wrong, cols)] = False
    return base & ~odd
