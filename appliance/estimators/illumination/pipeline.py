"""One scene's estimator core, shared by the offline CLI, the live estimator and the benchmark:
geometry and samples built once, then ``estimate(frame, time)`` per frame."""

from __future__ import annotations

import numpy as np

from appliance.errors import ConfigError
from appliance.estimators.illumination.geometry import SceneGeometry
from appliance.estimators.illumination.samples import choose_samples, observe
from appliance.estimators.illumination.scene import Scene
from appliance.estimators.illumination.solve import (
    Estimate,
    Model,
    grid_shading,
    hemisphere_grid,
    single_threaded_blas,
    solve_known,
    solve_unknown,
)
from appliance.estimators.illumination.sun import Site, SunTrack, sun_vector, vector_angles

SEARCH_STARTS = 3  # best distinct coarse directions refined in a full search
EXTRAPOLATE_MAX_S = 900.0  # no site: the last two estimates' rates carry a prior this far at most
RECENT_KEPT = 8  # estimates remembered for the prediction (several modes may share one object)
TRACK_STEP_RAD = np.radians(5.0)  # ... an earlier one this close is on the same track
SAME_ESTIMATE_RAD = 0.01  # a prior this close to an estimate of its time is that one (a smoothed one too)
GRID_DIRECTIONS = 1200  # coarse unknown-sun search: about 3.3 deg apart, on the spread samples (300
# directions on all the samples found the street's sun in 9 frames of 18; see docs/illumination.md)


class Illumination:
    """Estimates the light of frames of one scene. ``albedos`` (n_surfaces, 3) override the scene
    file's (from a calibration); ``site`` is used when the scene file has none."""

    def __init__(self, scene: Scene, *, albedos: np.ndarray | None = None, site: Site | None = None,
                 samples: int = 300, seed: int = 0, interreflection: bool = True,
                 grid_directions: int = GRID_DIRECTIONS, pool: int = 3,
                 albedo_map: np.ndarray | None = None, bounce_gain: np.ndarray | None = None) -> None:
        """``samples`` per fit, picked per frame from a pool ``pool`` times larger (precomputed
        once) so that shadowed points stay represented as the sun moves; ``albedo_map`` (height,
        width, 3) multiplies each sample's surface albedo (``albedo_map.load_map``); ``bounce_gain``
        (3,) makes the bounce for the albedos times it (a self-calibration's, ``load_bounce_gain``)."""
        self.scene = scene
        self.site = scene.site or site
        self.count = samples
        self.geometry = SceneGeometry(scene)
        self.samples = choose_samples(self.geometry, samples * pool, seed=seed,
                                      interreflection=interreflection)
        self._spread = self.samples.first(samples)
        if len(self.samples) < 20:
            raise ConfigError(f"only {len(self.samples)} usable sample pixels on diffuse surfaces "
                              "(check camera pose and surfaces)", str(scene.path))
        table = scene.albedos() if albedos is None else np.asarray(albedos, float)
        for index in np.unique(self.samples.surface):
            if np.isnan(table[index]).any():
                raise ConfigError(f"surfaces[{index}].albedo: missing, and no calibration file gives "
                                  f"it (surface {scene.surfaces[index].name!r})", str(scene.path))
        self.texture = None if albedo_map is None else albedo_map[self.samples.pixels[:, 1],
                                                                  self.samples.pixels[:, 0]]
        self.bounce_gain = None if bounce_gain is None else np.asarray(bounce_gain, float)
        self.model = Model(self.geometry, self.samples, table, texture=self.texture,
                           bounce_gain=self.bounce_gain)
        self.grid = hemisphere_grid(grid_directions)
        self._grid_shade = grid_shading(self.model, self.grid)  # depends on geometry only
        self._balanced: tuple[np.ndarray | None, np.ndarray] = (None, self._spread)
        self._track: SunTrack | None = None
        self._recent: list[tuple[float, np.ndarray, float]] = []  # (epoch_s, sun, cost), newest last
        self.refine_on_spread = False  # True: refine the unknown sun on the spread fit set only

    def active(self, sun: np.ndarray) -> np.ndarray:
        """The samples to fit for a sun direction: up to a third in shadow (re-chosen when the sun
        has moved more than about half a degree)."""
        cached_sun, mask = self._balanced
        if cached_sun is not None and float(np.linalg.norm(sun - cached_sun)) < 0.01:
            return mask
        lit = self.geometry.sun_visible(self.samples.points, self.samples.normals, sun) if sun[2] > 0 \
            else np.zeros(len(self.samples), bool)
        mask = self.samples.balanced(lit, self.count)
        self._balanced = (np.array(sun, float), mask)
        return mask

    def set_albedos(self, albedos: np.ndarray, bounce_gain: np.ndarray | None = None) -> None:
        """New albedos (and the bounce's gain on them: None for none)."""
        self.bounce_gain = None if bounce_gain is None else np.asarray(bounce_gain, float)
        self.model = Model(self.geometry, self.samples, np.asarray(albedos, float), texture=self.texture,
                           bounce_gain=self.bounce_gain)

    def sun_at(self, epoch_s: float) -> tuple[np.ndarray, float, float]:
        """(scene unit vector, azimuth_deg, elevation_deg) of the sun at a time."""
        if self.site is None:
            raise ConfigError("site: the scene file has no [site] and none was given", str(self.scene.path))
        if self._track is None or self._track.site != self.site:
            self._track = SunTrack(self.site)
        az, el = self._track.angles(epoch_s)
        return sun_vector(az, el, self.scene.north_offset_deg), az, el

    def angles(self, sun: np.ndarray) -> tuple[float, float]:
        return vector_angles(sun, self.scene.north_offset_deg)

    def predict(self, prior: np.ndarray, prior_time: float, epoch_s: float) -> np.ndarray:
        """``prior`` (the sun estimated at ``prior_time``) carried on to ``epoch_s``: by the
        ephemeris's change of azimuth and elevation over that time when the site is known (a wrong
        north offset or a clock off by minutes leaves the change nearly the same), else by the
        azimuth and elevation rates of the last two estimates (up to ``EXTRAPOLATE_MAX_S``)."""
        prior = np.asarray(prior, float)
        dt = epoch_s - prior_time
        if dt == 0:
            return prior
        az, el = self.angles(prior)
        if self.site is not None:
            _, az0, el0 = self.sun_at(prior_time)
            _, az1, el1 = self.sun_at(epoch_s)
            d_az, d_el = (az1 - az0 + 180.0) % 360.0 - 180.0, el1 - el0
        else:
            rates = self._rates(prior, prior_time)
            if rates is None or abs(dt) > EXTRAPOLATE_MAX_S:
                return prior
            d_az, d_el = rates[0] * dt, rates[1] * dt
        return sun_vector(az + d_az, np.clip(el + d_el, 0.0, 90.0), self.scene.north_offset_deg)

    def _rates(self, prior: np.ndarray, prior_time: float) -> tuple[float, float] | None:
        """deg/s of azimuth and elevation from the estimate that was ``prior`` and the one before
        it on the same track (another mode's estimates on this object are skipped)."""
        index = self._recalled(prior, prior_time)
        if index is None:
            return None
        t1, sun1, _ = self._recent[index]
        for t0, sun0, _ in reversed(self._recent[:index]):
            if 0 < t1 - t0 <= EXTRAPOLATE_MAX_S and float(np.linalg.norm(sun1 - sun0)) < TRACK_STEP_RAD:
                (az0, el0), (az1, el1) = self.angles(sun0), self.angles(sun1)
                return ((az1 - az0 + 180.0) % 360.0 - 180.0) / (t1 - t0), (el1 - el0) / (t1 - t0)
        return None

    def _recalled(self, prior: np.ndarray, prior_time: float) -> int | None:
        """Index in the recent estimates of the one that is ``prior`` at ``prior_time``."""
        for index in range(len(self._recent) - 1, -1, -1):
            t, sun, _ = self._recent[index]
            if t == prior_time and float(np.linalg.norm(sun - prior)) < SAME_ESTIMATE_RAD:
                return index
        return None

    def _last_cost(self, prior: np.ndarray, prior_time: float) -> float | None:
        """The refined cost of the estimate that was ``prior``."""
        index = self._recalled(prior, prior_time)
        return None if index is None else self._recent[index][2]

    def _remember(self, epoch_s: float | None, estimate: Estimate) -> Estimate:
        if epoch_s is not None and estimate.status == "ok":
            cost = float(estimate.extra.get("cost", np.nan))
            entry = (float(epoch_s), np.array(estimate.sun, float), cost)
            self._recent = [*self._recent[-(RECENT_KEPT - 1):], entry]
        return estimate

    def estimate(self, image_bgr: np.ndarray, epoch_s: float | None, mode: str = "known", *,
                 prior: np.ndarray | None = None, search: bool = True, sun: np.ndarray | None = None,
                 prior_time: float | None = None) -> Estimate:
        """Light of one 8-bit BGR frame. ``mode`` known (sun from time and site) or estimate
        (from the image; ``prior`` adds the last direction as a start; ``search`` refines the three
        best directions of the coarse hemisphere search, else only the best one besides the prior);
        ``sun`` fixes the direction (a smoothed one) in either mode. ``prior_time`` (epoch s of the
        prior): the prior is first carried on to the frame's time (``predict``)."""
        prior_cost = None
        if prior is not None and prior_time is not None and epoch_s is not None and sun is None:
            prior_cost = self._last_cost(prior, prior_time)
            prior = self.predict(prior, prior_time, epoch_s)
        with single_threaded_blas():
            estimate = self._estimate(image_bgr, epoch_s, mode, prior, search, sun, prior_cost)
        return self._remember(epoch_s, estimate) if mode == "estimate" and sun is None else estimate

    def _estimate(self, image_bgr: np.ndarray, epoch_s: float | None, mode: str, prior: np.ndarray | None,
                  search: bool, sun: np.ndarray | None, prior_cost: float | None = None) -> Estimate:
        obs = observe(image_bgr, self.samples, self.scene.camera.response)
        if sun is not None:
            sun = np.asarray(sun, float)
            return solve_known(self.model, obs, sun, mode, self.active(sun))
        if mode == "known":
            if epoch_s is None:
                raise ValueError("known-sun mode needs the frame time")
            sun, _, _ = self.sun_at(epoch_s)
            return solve_known(self.model, obs, sun, mask=self.active(sun))
        # between full searches the prior and the best coarse start are refined: the prior alone
        # gets stuck after a bad frame (bench: direction p95 18.7 deg instead of about 2)
        starts = SEARCH_STARTS if search or prior is None else 1
        return solve_unknown(self.model, obs, self.grid, prior=prior, starts=starts, mask=None,
                             final_mask=self.active, grid_shade=self._grid_shade,
                             refine_mask=self._spread if self.refine_on_spread else None,
                             local=not search and prior is not None, search_mask=self._spread,
                             prior_cost=prior_cost)
