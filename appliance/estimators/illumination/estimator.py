"""``illumination``: direct-sun and sky RGB and the sun's direction from a camera, live (paper 01).

    [estimators.illumination]
    camera = "cam"
    scene = "/etc/fieldsense/site/scene.toml"
    calibration = "/etc/fieldsense/site/albedo.json"   # optional
    sun = "known"                                      # or "estimate" (from the image)

The site comes from the scene file's [site], else from the appliance's [site]. ``Result.extra
["light"]`` is what an AR renderer takes directly: the unit direction to the sun in scene
coordinates and the direct and ambient RGB intensities. Operator command ``calibrate_albedo``
(1 starts, 0 cancels) captures a time-lapse and self-calibrates the albedos in the step that
takes its last frame (about 1.3 s for 12 frames: give the estimator ``worker = "thread"`` so the
tick goes on meanwhile).
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import numpy as np

from appliance.errors import ConfigError, EstimatorError
from appliance.estimator import (
    CommandSpec,
    Estimator,
    EstimatorContext,
    OutputSpec,
    Result,
    Status,
)
from appliance.validate import bounded
from drivers.samples import DeviceKind, Frame, Sample

if TYPE_CHECKING:  # the algorithms (scipy, trimesh, pvlib) are imported when the estimator is built
    from appliance.estimators.illumination.pipeline import Illumination
    from appliance.estimators.illumination.solve import Estimate

log = logging.getLogger(__name__)

STATUS_LABELS = ("ok", "sun_hidden", "sun_below_horizon", "no_sunlit_samples", "too_few_samples",
                 "ill_conditioned", "uncalibrated", "cloud_shadow")
LOOP_STATUS = {"ok": Status.VALID, "sun_hidden": Status.VALID, "ill_conditioned": Status.VALID,
               "cloud_shadow": Status.VALID,
               "sun_below_horizon": Status.NOT_VISIBLE, "no_sunlit_samples": Status.NOT_VISIBLE,
               "too_few_samples": Status.NOT_VISIBLE, "uncalibrated": Status.NOT_VISIBLE}
LUMA = np.array([0.2126, 0.7152, 0.0722])
MAX_SUN_RATE_DEG_S = 0.25 / 60.0  # the sun moves at most 0.25 deg a minute
JUMP_ALLOWANCE_DEG = 5.0  # estimate mode: a raw direction this much beyond the sun's motion is an outlier
BUILTIN = "builtin:"
JUMPS_TO_RESET = 3  # ... unless it persists for this many frames in a row (then the track restarts)


@dataclass(frozen=True, slots=True)
class IlluminationParams:
    scene: str = ""
    calibration: str = ""
    sun: Literal["known", "estimate"] = "known"
    samples: int = bounded(300, low=30, high=5000, help="sample pixels on diffuse surfaces")
    interreflection: bool = True
    search_interval_s: float = bounded(60.0, low=0.0, high=3600.0,
                                       help="estimate mode: seconds between full hemisphere searches")
    smoothing_s: float = bounded(20.0, low=0.0, high=3600.0,
                                 help="estimate mode: time constant of the sun-direction smoothing")
    calibration_frames: int = bounded(12, low=3, high=500, help="frames a calibrate_albedo capture takes")
    calibration_interval_s: float = bounded(300.0, low=0.0, high=86400.0,
                                            help="seconds between captured calibration frames")
    calibration_out: str = ""
    calibration_gauge: str = ""  # grey[:MEAN], surface:NAME, known, interreflection; "" = known or grey


def _outputs() -> tuple[OutputSpec, ...]:
    specs = []
    for kind, what in (("direct", "direct sunlight"), ("ambient", "skylight")):
        for channel in "rgb":
            specs.append(OutputSpec(f"{kind}_{channel}", "1", "float32", 0.0, 1000.0,
                                    f"{what} {channel.upper()} intensity, camera units per unit albedo"))
    return (*specs,
            OutputSpec("sun_azimuth_deg", "deg", "float32", 0.0, 360.0,
                       "sun azimuth, clockwise from true north"),
            OutputSpec("sun_elevation_deg", "deg", "float32", -90.0, 90.0, "sun elevation above the horizon"),
            OutputSpec("direct_ambient_ratio", "1", "float32", 0.0, 1000.0,
                       "direct / ambient intensity (Rec. 709 luminance weights)"),
            OutputSpec("rms_residual", "1", "float32", 0.0, 1.0, "RMS fit residual, linear camera units"),
            OutputSpec("n_lit", "", "uint16", 0, 65535, "sunlit samples used"),
            OutputSpec("n_shadow", "", "uint16", 0, 65535, "shadowed samples used"),
            OutputSpec("light_status", "", "uint16", 0, len(STATUS_LABELS) - 1, "what the fit says",
                       STATUS_LABELS))


def scene_path(text: str) -> Path:
    """A scene file path; ``builtin:NAME`` is a scene shipped in this package's ``data/NAME/``
    (the built-in simulated site's ``builtin:outdoor_site`` matches ``sim://outdoor``)."""
    if not text.startswith(BUILTIN):
        return Path(text)
    from importlib import resources

    shipped = resources.files("appliance.estimators.illumination.data")
    return Path(str(shipped.joinpath(text[len(BUILTIN):], "scene.toml")))


class IlluminationEstimator(Estimator):
    type_name = "illumination"
    inputs = {"camera": DeviceKind.CAMERA}
    outputs = _outputs()
    commands = (CommandSpec("calibrate_albedo", 0, 1,
                            "1: capture frames and self-calibrate the albedos; 0: cancel a capture"),)
    Params = IlluminationParams
    stale_after_s = 10.0

    def __init__(self, params: IlluminationParams, context: EstimatorContext) -> None:
        super().__init__(params, context)
        from appliance.estimators.illumination.calibrate import (
            START_ALBEDO,
            load_albedo_map,
            load_bounce_gain,
            load_calibration,
        )
        from appliance.estimators.illumination.pipeline import Illumination
        from appliance.estimators.illumination.scene import load_scene
        from appliance.estimators.illumination.sun import Site

        if not params.scene:
            raise ConfigError(f"estimators.{context.name}.scene: required (path to scene.toml)")
        from appliance.estimators.illumination.gauge import parse_gauge

        self._gauge = (parse_gauge(params.calibration_gauge, f"estimators.{context.name}.calibration_gauge")
                       if params.calibration_gauge else None)
        scene = load_scene(scene_path(params.scene))
        albedos = (load_calibration(Path(params.calibration), scene) if params.calibration
                   else scene.albedos())
        self.calibrated = not np.isnan(albedos[[s.diffuse for s in scene.surfaces]]).any()
        albedos[np.isnan(albedos).any(axis=1) & np.array([s.diffuse for s in scene.surfaces])] = START_ALBEDO
        site = context.site
        fallback = Site(site.latitude, site.longitude, site.altitude_m) if site is not None else None
        texture = load_albedo_map(Path(params.calibration), scene) if params.calibration else None
        gain = load_bounce_gain(Path(params.calibration)) if params.calibration else None
        self.core = Illumination(scene, albedos=albedos, site=fallback, samples=params.samples,
                                 interreflection=params.interreflection, albedo_map=texture, bounce_gain=gain)
        self._sun: np.ndarray | None = None
        self._sun_time: float | None = None
        self._jumps = 0
        self._last_search: float | None = None
        self._capture: list[tuple[np.ndarray, np.ndarray]] | None = None
        self._capture_last: float | None = None

    def command(self, name: str, value: int) -> None:
        if name != "calibrate_albedo":
            super().command(name, value)
        if value == 0:
            self._capture = None
        else:
            self._capture, self._capture_last = [], None
            log.info("%s: albedo calibration capture started (%d frames)", self.context.name,
                     self.params.calibration_frames)

    def _estimate(self, inputs: Mapping[str, Sample | None], now: float) -> Result:
        frame = inputs["camera"]
        if not isinstance(frame, Frame) or frame.image.ndim != 3:
            raise EstimatorError(f"{self.context.name}: needs colour frames")
        cam = self.core.scene.camera
        if frame.image.shape[:2] != (cam.height, cam.width):
            h, w = frame.image.shape[:2]
            raise EstimatorError(f"{self.context.name}: frame is {w}x{h}, the scene's camera "
                                 f"{cam.width}x{cam.height}")
        self._calibration_step(frame)
        estimate = self._light(frame)
        return self._result(estimate, frame.timestamp)

    def _light(self, frame: Frame) -> Estimate:
        from appliance.estimators.illumination.sun import angle_between_deg

        if self.params.sun == "known":
            return self.core.estimate(frame.image, frame.timestamp, "known")
        t = frame.timestamp
        search = self._last_search is None or t - self._last_search >= self.params.search_interval_s
        raw = self.core.estimate(frame.image, t, "estimate", prior=self._sun, search=search,
                                 prior_time=self._sun_time)
        if search:
            self._last_search = t
        if raw.status != "ok":
            return raw
        if self._sun is None or self._sun_time is None:
            self._sun, self._sun_time = raw.sun, t
            return raw
        dt = max(t - self._sun_time, 0.0)
        jump = angle_between_deg(raw.sun, self._sun) > MAX_SUN_RATE_DEG_S * dt + JUMP_ALLOWANCE_DEG
        if jump:
            self._jumps += 1
            if self._jumps < JUMPS_TO_RESET:  # keep the track; intensities for the tracked direction
                return self.core.estimate(frame.image, t, "estimate", sun=self._sun)
            self._sun, self._sun_time, self._jumps = raw.sun, t, 0
            return raw
        self._jumps = 0
        alpha = dt / (self.params.smoothing_s + dt) if self.params.smoothing_s > 0 else 1.0
        blended = (1 - alpha) * self._sun + alpha * raw.sun
        self._sun, self._sun_time = blended / np.linalg.norm(blended), t
        return self.core.estimate(frame.image, t, "estimate", sun=self._sun)

    def _result(self, estimate: Estimate, stamp: float) -> Result:
        status = estimate.status if self.calibrated else "uncalibrated"
        direct = np.nan_to_num(estimate.direct)
        ambient = np.nan_to_num(estimate.ambient)
        az, el = self.core.angles(estimate.sun)
        ratio = float(LUMA @ direct / max(float(LUMA @ ambient), 1e-9))
        values: dict[str, float | int] = {}
        for kind, rgb in (("direct", direct), ("ambient", ambient)):
            for channel, value in zip("rgb", rgb, strict=True):
                values[f"{kind}_{channel}"] = float(np.clip(value, 0, 1000))
        values.update(sun_azimuth_deg=az, sun_elevation_deg=el, direct_ambient_ratio=min(ratio, 1000.0),
                      rms_residual=float(np.clip(np.nan_to_num(estimate.rms_residual), 0, 1)),
                      n_lit=min(estimate.n_lit, 65535), n_shadow=min(estimate.n_shadow, 65535),
                      light_status=STATUS_LABELS.index(status))
        light = {"frame": "scene", "sun_direction": [float(v) for v in estimate.sun],
                 "direct_rgb": direct.tolist(), "ambient_rgb": ambient.tolist(),
                 "valid": status in ("ok", "sun_hidden")}
        extra = {"light": light, "condition": estimate.condition, "mode": estimate.mode}
        message = status
        if self._capture is not None:
            message += f"; albedo capture {len(self._capture)}/{self.params.calibration_frames}"
            extra["calibration"] = {"captured": len(self._capture), "of": self.params.calibration_frames}
        partial = ("sun_hidden", "ill_conditioned", "cloud_shadow")
        quality = 1.0 if status == "ok" else 0.5 if status in partial else 0.0
        return Result(values, LOOP_STATUS[status], quality, stamp, message, extra)

    def _calibration_step(self, frame: Frame) -> None:
        if self._capture is None:
            return
        due = self._capture_last is None or \
            frame.timestamp - self._capture_last >= self.params.calibration_interval_s
        if due:
            sun, _, el = self.core.sun_at(frame.timestamp)
            if el > 5.0:
                self._capture.append((frame.image.copy(), sun))
                self._capture_last = frame.timestamp
        if len(self._capture) >= self.params.calibration_frames:
            frames, self._capture = self._capture, None
            self._calibrate(frames)

    def _calibrate(self, frames: list[tuple[np.ndarray, np.ndarray]]) -> None:
        """Self-calibrate the albedos from the captured frames; a failure is logged and the
        estimator carries on with the albedos it had."""
        from appliance.estimators.illumination.calibrate import save_calibration
        from appliance.estimators.illumination.selfcal import self_calibrate
        from appliance.statedir import state_path

        try:
            result = self_calibrate(self._calibration_copy(), frames, gauge=self._gauge)
        except Exception as exc:
            log.error("%s: albedo calibration failed: %s", self.context.name, exc)
            return
        self.core.set_albedos(result.albedos, result.bounce_gain)
        self.calibrated = True
        if self.params.calibration_out:
            # a relative path is under the state directory, never the working directory
            save_calibration(state_path(self.params.calibration_out), self.core.scene, result.albedos,
                             "self", result.scale_source, self.params.calibration_frames,
                             albedo_sd=result.albedo_sd, gauge=result.gauge.describe(),
                             warnings=result.warnings, bounce_gain=result.bounce_gain,
                             bounce_gain_sd=result.bounce_gain_sd)
        for warning in result.warnings:
            log.warning("%s: albedo calibration: %s", self.context.name, warning)
        log.info("%s: albedos calibrated (gauge: %s)", self.context.name, result.gauge.label())

    def _calibration_copy(self) -> Illumination:
        """The solve works on a core of its own: a failed one leaves the live albedos as they were."""
        import copy

        worker = copy.copy(self.core)
        worker.set_albedos(self.core.model.albedos.copy(), self.core.bounce_gain)
        return worker
