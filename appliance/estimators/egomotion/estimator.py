"""``egomotion``: how a stereo rig moved, live, from a ``StereoCamera`` (an OAK pair with the
device's calibration, or ``sim://stereo?route=...``).

Publishes the motion since the previous frame and since the origin (translation m, rotation
vector deg, of the left camera, in the previous / origin camera frame), speed, inliers, RMS
reprojection error, 1-sigma uncertainties from the motion covariance, the motion status
(moved / still / lost) and a latched ``camera_moved`` flag that a fixed site camera raises when it
has moved or turned beyond ``moved_m`` / ``moved_deg`` from its origin (its calibration to the
site is then no longer valid). Command ``reset_origin`` (value 1) makes the current pose the
origin and clears the flag. A step costs 14-28 ms of CPU at 640x480, so the loop runs it in a
worker thread unless the config names another worker (``default_worker``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING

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
from appliance.estimators.egomotion import Motion
from appliance.validate import bounded
from drivers.samples import DeviceKind, Sample, StereoCalibration, StereoFrame

if TYPE_CHECKING:
    from appliance.estimators.egomotion.odometry import StereoOdometry

MOTION_LABELS = tuple(m.value for m in Motion)  # start, moved, still, lost


@dataclass(frozen=True, slots=True)
class EgomotionParams:
    scaling: bool = bounded(True, help="scale constraints by 1/distance (paper 10 eq. 7-8)")
    bucket_px: int = bounded(48, low=8, high=512, help="feature bucket side (px)")
    per_bucket: int = bounded(2, low=1, high=64, help="corners kept per bucket")
    fast_threshold: int = bounded(8, low=1, high=255, help="FAST corner threshold (DN)")
    ransac_threshold_px: float = bounded(1.5, low=0.1, high=20.0,
                                         help="reprojection error (px) of a RANSAC inlier")
    min_inliers: int = bounded(12, low=4, high=10000, help="fewer inliers: status lost")
    still_px: float = bounded(0.3, low=0.0, high=20.0,
                              help="median image motion (px) below which the rig is still")
    moved_m: float = bounded(0.05, low=0.0, high=1e6,
                             help="translation from the origin (m) that raises camera_moved")
    moved_deg: float = bounded(0.5, low=0.0, high=180.0,
                               help="rotation from the origin (deg) that raises camera_moved")


OUTPUTS = (
    OutputSpec("dx_m", "m", "float32", -100.0, 100.0, "translation since the previous frame, x (right)"),
    OutputSpec("dy_m", "m", "float32", -100.0, 100.0, "translation since the previous frame, y (down)"),
    OutputSpec("dz_m", "m", "float32", -100.0, 100.0, "translation since the previous frame, z (forward)"),
    OutputSpec("drx_deg", "deg", "float32", -180.0, 180.0, "rotation vector since the previous frame, x"),
    OutputSpec("dry_deg", "deg", "float32", -180.0, 180.0, "rotation vector since the previous frame, y"),
    OutputSpec("drz_deg", "deg", "float32", -180.0, 180.0, "rotation vector since the previous frame, z"),
    OutputSpec("x_m", "m", "float32", -1e6, 1e6, "position in the origin camera frame, x (right)"),
    OutputSpec("y_m", "m", "float32", -1e6, 1e6, "position in the origin camera frame, y (down)"),
    OutputSpec("z_m", "m", "float32", -1e6, 1e6, "position in the origin camera frame, z (forward)"),
    OutputSpec("rx_deg", "deg", "float32", -180.0, 180.0, "rotation vector from the origin frame, x"),
    OutputSpec("ry_deg", "deg", "float32", -180.0, 180.0, "rotation vector from the origin frame, y"),
    OutputSpec("rz_deg", "deg", "float32", -180.0, 180.0, "rotation vector from the origin frame, z"),
    OutputSpec("speed_m_s", "m/s", "float32", 0.0, 1000.0, "speed over the last frame interval"),
    OutputSpec("inliers", "", "uint16", 0, 65535, "points supporting the motion"),
    OutputSpec("reprojection_px", "px", "float32", 0.0, 100.0, "RMS reprojection error of the inliers"),
    OutputSpec("translation_sigma_m", "m", "float32", 0.0, 1e6,
               "1-sigma translation uncertainty of the last motion estimate"),
    OutputSpec("rotation_sigma_deg", "deg", "float32", 0.0, 360.0,
               "1-sigma rotation uncertainty of the last motion estimate"),
    OutputSpec("motion", "", "uint16", 0, len(MOTION_LABELS) - 1, "what the rig did this frame",
               MOTION_LABELS),
    OutputSpec("camera_moved", "", "uint16", 0, 1,
               "1 when the camera moved beyond moved_m / moved_deg from its origin (latched)",
               ("no", "yes")),
)


def _rotvec_deg(transform: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(transform[:3, :3]).as_rotvec(degrees=True)


class Egomotion(Estimator):
    type_name = "egomotion"
    inputs = {"stereo": DeviceKind.STEREO}
    outputs = OUTPUTS
    commands = (CommandSpec("reset_origin", 0, 1,
                            "1: make the current pose the origin and clear the camera-moved flag"),)
    Params = EgomotionParams
    default_worker = "thread"  # tens of ms a pair: off the tick unless the config says otherwise

    def __init__(self, params: EgomotionParams, context: EstimatorContext) -> None:
        super().__init__(params, context)
        self._odometry: StereoOdometry | None = None
        self._calibration: StereoCalibration | None = None
        self._last_time: float | None = None
        self._moved = False

    def _odometry_for(self, frame: StereoFrame) -> StereoOdometry:
        # cv2 and scipy are imported when the first pair arrives, not with the declarations
        from appliance.estimators.egomotion.features import FeatureParams
        from appliance.estimators.egomotion.odometry import OdometryParams, StereoOdometry
        from appliance.estimators.egomotion.rig import StereoRig
        from appliance.estimators.egomotion.robust import RansacParams

        if self._odometry is None or frame.calibration != self._calibration:
            try:
                rig = StereoRig.from_calibration(frame.calibration)
            except ConfigError as exc:
                raise EstimatorError(f"{self.context.name}: stereo calibration: {exc}") from exc
            p = self.params
            params = OdometryParams(
                features=FeatureParams(fast_threshold=p.fast_threshold, bucket_px=p.bucket_px,
                                       per_bucket=p.per_bucket),
                ransac=RansacParams(threshold_px=p.ransac_threshold_px), scaling=p.scaling,
                min_inliers=p.min_inliers, still_px=p.still_px)
            self._odometry = StereoOdometry(rig, params)
            self._calibration = frame.calibration
            self._last_time = None
        return self._odometry

    def command(self, name: str, value: int) -> None:
        if name != "reset_origin":
            super().command(name, value)
        if value and self._odometry is not None:
            self._odometry.reset_origin()
        if value:
            self._moved = False

    def _estimate(self, inputs: Mapping[str, Sample | None], now: float) -> Result:
        frame = inputs["stereo"]
        if not isinstance(frame, StereoFrame):
            raise EstimatorError(f"{self.context.name}: input is not a stereo frame")
        if frame.left.shape[:2] != frame.right.shape[:2] or frame.left.ndim not in (2, 3):
            raise EstimatorError(f"{self.context.name}: left {frame.left.shape} and right "
                                 f"{frame.right.shape} images do not form a pair")
        return self._compute(frame)

    def _compute(self, frame: StereoFrame) -> Result:
        step = self._odometry_for(frame).process(frame.left, frame.right)
        dt = None if self._last_time is None else frame.timestamp - self._last_time
        self._last_time = frame.timestamp
        translation = float(np.linalg.norm(step.pose[:3, 3]))
        turned = float(np.linalg.norm(_rotvec_deg(step.pose)))
        if translation > self.params.moved_m or turned > self.params.moved_deg:
            self._moved = True
        lost = step.motion == Motion.LOST
        covariance = np.nan_to_num(step.covariance, nan=0.0, posinf=0.0)
        values: dict[str, float | int] = {
            **dict(zip(("dx_m", "dy_m", "dz_m"), map(float, step.increment[:3, 3]), strict=True)),
            **dict(zip(("drx_deg", "dry_deg", "drz_deg"), map(float, _rotvec_deg(step.increment)),
                       strict=True)),
            **dict(zip(("x_m", "y_m", "z_m"), map(float, step.pose[:3, 3]), strict=True)),
            **dict(zip(("rx_deg", "ry_deg", "rz_deg"), map(float, _rotvec_deg(step.pose)), strict=True)),
            "speed_m_s": float(np.linalg.norm(step.increment[:3, 3]) / dt) if dt and dt > 0 else 0.0,
            "inliers": min(step.inliers, 65535),
            "reprojection_px": 0.0 if lost else min(float(step.reprojection_px), 100.0),
            "translation_sigma_m": math.sqrt(max(float(np.trace(covariance[:3, :3])), 0.0)),
            "rotation_sigma_deg": math.degrees(math.sqrt(max(float(np.trace(covariance[3:, 3:])), 0.0))),
            "motion": MOTION_LABELS.index(step.motion.value),
            "camera_moved": int(self._moved),
        }
        status = Status.NOT_VISIBLE if lost else Status.VALID
        message = (f"lost: {step.inliers} inliers of {step.tracked} tracked (< {self.params.min_inliers})"
                   if lost else step.motion.value)
        quality = 0.0 if lost else min(1.0, step.inliers / max(step.tracked, 1))
        features = np.zeros((0, 2), np.float32) if lost else \
            np.asarray(self._odometry_for(frame).inlier_pixels, np.float32)
        return Result(values, status, quality, frame.timestamp, message, {"features": features})
