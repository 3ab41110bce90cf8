"""A textured 3-D world seen by a moving rectified stereo rig with known poses.

The world is a set of textured quads (ground tiles, walls, boxes, billboards); each is drawn with
one ``cv2.warpPerspective`` of its texture by the plane's homography into its bounding box,
far to near (painter's order), picking a texture pyramid level against aliasing. Quads crossing
the near plane are clipped. Routes (paper 10's cases and a site camera):

- ``motorway``: a KITTI-like rig (1241x376, fx 718, 0.54 m, 10 Hz) at 27-33 m/s on a motorway as
  hard as a real one (``simulator/motorway.py``: low-texture asphalt, lane dashes and guard-rail
  posts, a backdrop 200-1000 m away, vehicles moving both ways),
- ``road``: the earlier easy road, 20 m/s with a lane change, roadside boxes every 9 m and a
  backdrop 250-400 m away (3 m - 400 m deep), 640x400, fx 450,
- ``lab``: a slow walk with turns in a room with boxes (1 m - 6 m deep),
- ``pole``: a camera 6 m up a pole over a yard; it sways and is bumped once at ``bump_s``.

Camera axes are OpenCV's (x right, y down, z forward); poses are KITTI's: left camera to the
first frame's camera frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from appliance.errors import SimulatorError
from drivers.samples import Intrinsics, StereoCalibration
from simulator.motorway import motorway_quads, motorway_textures
from simulator.stereo_scenes import TEXTURE_PX, Quad, lab_quads, make_textures, pole_quads, road_quads

NEAR_M = 0.2
NOISE_BANK = 8
SKY_DN = 170
MIN_AREA_PX = 2.0  # quads smaller than this (px^2) are not drawn
MAX_LEVEL = 5  # coarsest texture pyramid level used (256 >> 5 = 8 px)


@dataclass(frozen=True)
class Route:
    fps: float
    frames: int
    baseline_m: float
    fx: float = 450.0
    width: int = 640
    height: int = 400
    params: dict[str, float] = field(default_factory=dict)


# The camera's faults a real rig has, measured on the KITTI 06 excerpt (see
# docs/egomotion.md, "The simulated motorway"): optics blur (px, Gaussian sigma), frame-to-frame
# exposure steps (sd of the log gain), the right camera's gain against the left's (sd per frame),
# sensor noise (DN) and the rectification's disparity bias (px: the right image sits this much
# right of where the calibration says, so disparities measure short).
CAMERA_FAULTS = {"blur_px": 0.0, "exposure_step": 0.0, "right_gain_sd": 0.0, "noise_dn": 1.5,
                 "disparity_bias_px": 0.0}
PIXEL_FAULTS = ("blur_px", "disparity_bias_px")  # scale with the focal length (px)
KITTI_CAMERA = {"blur_px": 0.5, "exposure_step": 0.025, "right_gain_sd": 0.018, "noise_dn": 2.5,
                "disparity_bias_px": 0.2}

ROUTES: dict[str, Route] = {
    "motorway": Route(10.0, 80, 0.54, fx=718.0, width=1241, height=376,
                      params={"speed_m_s": 30.0, "speed_swing_m_s": 3.0} | KITTI_CAMERA),
    "road": Route(10.0, 60, 0.54, params={"speed_m_s": 20.0}),
    "lab": Route(30.0, 90, 0.12, params={"speed_m_s": 0.6}),
    "pole": Route(30.0, 180, 0.3, params={"bump_s": 3.0, "sway_deg": 0.15, "sway_m": 0.01}),
}


class StereoWorld:
    """A route: quads, trajectory, calibration and renderer. Deterministic for a seed."""

    def __init__(self, route: str, seed: int = 0, **overrides: Any) -> None:
        if route not in ROUTES:
            raise SimulatorError(f"stereo route {route!r} is not one of {', '.join(ROUTES)}")
        spec = ROUTES[route]
        self.route = route
        self.fps = float(overrides.get("fps", spec.fps))
        self.frames = int(overrides.get("frames", spec.frames))
        self.params = {**CAMERA_FAULTS, **spec.params, **{
            k: float(v) for k, v in overrides.items() if k in spec.params or k in CAMERA_FAULTS}}
        width, height = int(overrides.get("width", spec.width)), int(overrides.get("height", spec.height))
        fx = float(overrides.get("fx", spec.fx))
        for name in PIXEL_FAULTS:  # the route's own camera at another resolution: same optics
            if name not in overrides:
                self.params[name] *= fx / spec.fx
        self.intrinsics = Intrinsics(fx, fx, (width - 1) / 2.0, (height - 1) / 2.0, width, height)
        self.calibration = StereoCalibration(self.intrinsics, float(overrides.get("baseline_m",
                                                                                  spec.baseline_m)))
        rng = np.random.default_rng(seed)
        self.textures = make_textures(rng, 6)
        length = self.params.get("speed_m_s", 0.0) * self.frames / self.fps
        if route == "motorway":
            base = len(self.textures)
            self.textures += motorway_textures(rng)
        builders = {"motorway": lambda: motorway_quads(rng, length, self.params["speed_m_s"], base),
                    "road": lambda: road_quads(rng, length), "lab": lambda: lab_quads(rng),
                    "pole": lambda: pole_quads(rng)}
        self.quads: list[Quad] = builders[route]()
        self._corners = np.array([q.corners() for q in self.quads])  # (Q, 4, 3)
        self._fronts = np.array([np.cross(q.u, q.v) for q in self.quads])  # (Q, 3)
        self._origins = np.array([q.origin for q in self.quads])
        self._us = np.array([q.u for q in self.quads])
        self._vs = np.array([q.v for q in self.quads])
        self._velocities = np.array([q.velocity for q in self.quads])  # (Q, 3) m/s
        self._noise = rng.normal(0, self.params["noise_dn"], (NOISE_BANK, 2, height, width)
                                 ).astype(np.float32) - 0.5
        self._gains = self._exposure(np.random.default_rng([seed, 1]))  # (frames, 2) left, right
        self._origin = self.world_pose(0.0)

    def _exposure(self, rng: np.random.Generator) -> np.ndarray:
        """Per frame, the left and right images' gains: an exposure random walk (pulled back to
        1) and the right camera's own gain wobble around the left's."""
        count = max(self.frames, 1)
        steps = rng.normal(0.0, self.params["exposure_step"], count)
        log_gain = np.zeros(count)
        for i in range(1, count):
            log_gain[i] = 0.8 * log_gain[i - 1] + steps[i]
        right = log_gain + rng.normal(0.0, self.params["right_gain_sd"], count)
        return np.exp(np.stack([log_gain, right], axis=1))

    @classmethod
    def for_route(cls, route: str, seed: int = 0, **overrides: Any) -> StereoWorld:
        return cls(route, seed, **overrides)

    # trajectories: camera-to-world 4x4 at time t (s)
    def world_pose(self, t: float) -> np.ndarray:
        p = self.params
        if self.route == "motorway":
            return self._motorway_pose(t)
        if self.route == "road":
            z = p["speed_m_s"] * t
            x = 1.5 * math.sin(2 * math.pi * t / 6.0)  # a lane change and back
            yaw = math.atan2(1.5 * 2 * math.pi / 6.0 * math.cos(2 * math.pi * t / 6.0), p["speed_m_s"])
            rotvec = [0.004 * math.sin(2 * math.pi * 1.3 * t), yaw, 0.002 * math.sin(2 * math.pi * 0.7 * t)]
            position = [x, -0.02 * math.sin(2 * math.pi * 1.3 * t), z]
        elif self.route == "lab":
            s = p["speed_m_s"] * t
            rotvec = [0.05 * math.sin(1.1 * t), 0.35 * math.sin(0.9 * t), 0.03 * math.sin(0.7 * t)]
            position = [0.8 * math.sin(0.6 * t), 0.1 * math.sin(1.3 * t), s]
        else:  # pole: tilted down, swaying, bumped once (a step that stays)
            sway = math.radians(p["sway_deg"])
            bump = min(max((t - p["bump_s"]) * 15.0, 0.0), 1.0)  # over ~2 frames at 30 fps
            rotvec = [math.radians(-15.0) + sway * math.sin(2 * math.pi * 0.5 * t)
                      - math.radians(0.6) * bump,
                      sway * math.sin(2 * math.pi * 0.37 * t + 1.0) + math.radians(1.5) * bump, 0.0]
            position = [p["sway_m"] * math.sin(2 * math.pi * 0.5 * t) + 0.03 * bump, 0.0, 0.0]
        pose = np.eye(4)
        pose[:3, :3] = Rotation.from_rotvec(rotvec).as_matrix()
        pose[:3, 3] = position
        return pose

    def _motorway_pose(self, t: float) -> np.ndarray:
        """Speed swinging by ``speed_swing_m_s`` over 9 s, weaving 0.3 m in the lane, pitching and
        rolling on the suspension."""
        p = self.params
        mean, swing, period = p["speed_m_s"], p["speed_swing_m_s"], 9.0
        z = mean * t + swing * period / (2 * math.pi) * (1.0 - math.cos(2 * math.pi * t / period))
        speed = mean + swing * math.sin(2 * math.pi * t / period)
        x = 0.3 * math.sin(2 * math.pi * t / 7.0)
        yaw = math.atan2(0.3 * 2 * math.pi / 7.0 * math.cos(2 * math.pi * t / 7.0), speed)
        pitch = 0.003 * math.sin(2 * math.pi * 1.3 * t) + 0.0015 * math.sin(2 * math.pi * 2.9 * t + 1.0)
        roll = 0.002 * math.sin(2 * math.pi * 0.7 * t)
        pose = np.eye(4)
        pose[:3, :3] = Rotation.from_rotvec([pitch, yaw, roll]).as_matrix()
        pose[:3, 3] = [x, -0.02 * math.sin(2 * math.pi * 1.3 * t), z]
        return pose

    def camera_pose(self, index: int) -> np.ndarray:
        """KITTI pose of the left camera at frame ``index`` in the first frame's camera frame."""
        origin_inverse = np.linalg.inv(self._origin)
        return origin_inverse @ self.world_pose(index / self.fps)

    def render_index(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        return self.render(index / self.fps, index)

    def render(self, t: float, index: int) -> tuple[np.ndarray, np.ndarray]:
        """Grey (left, right) uint8 images at time ``t`` (s); ``index`` picks the noise."""
        pose = self.world_pose(t)
        right = pose.copy()
        right[:3, 3] = pose[:3, 3] + pose[:3, 0] * self.calibration.baseline_m
        noise = self._noise[index % NOISE_BANK]  # less 0.5: OpenCV's saturating add rounds, we floor
        gains = self._gains[index % len(self._gains)]
        bias, blur = self.params["disparity_bias_px"], self.params["blur_px"]
        images = []
        for camera, (p, shift) in enumerate(((pose, 0.0), (right, bias))):
            image = self.draw(p, t, shift)
            if blur > 0 or gains[camera] != 1.0:
                image = image.astype(np.float32) * np.float32(gains[camera])
                if blur > 0:
                    image = cv2.GaussianBlur(image, (0, 0), blur)
            images.append(cv2.add(image, noise[camera], dtype=cv2.CV_8U))
        return images[0], images[1]

    def truth(self, t: float) -> dict[str, float]:
        pose = np.linalg.inv(self._origin) @ self.world_pose(t)
        rotvec = Rotation.from_matrix(pose[:3, :3]).as_rotvec(degrees=True)
        return {"x_m": pose[0, 3], "y_m": pose[1, 3], "z_m": pose[2, 3],
                "rx_deg": rotvec[0], "ry_deg": rotvec[1], "rz_deg": rotvec[2]}

    def draw(self, pose: np.ndarray, t: float = 0.0, cx_shift: float = 0.0) -> np.ndarray:
        """Render the quads, moved to where they are at ``t`` (s), from a camera with
        camera-to-world ``pose`` and its principal point ``cx_shift`` px right of the calibration's."""
        k = self.intrinsics
        width, height = k.width, k.height
        image = np.full((height, width), SKY_DN, np.uint8)
        rotation, centre = pose[:3, :3].T, pose[:3, 3]
        shift = self._velocities * t  # (Q, 3): where the moving quads have gone
        corners, origins = self._corners + shift[:, None, :], self._origins + shift
        camera = (corners - centre) @ rotation.T  # (Q, 4, 3)
        depth = camera[..., 2]
        facing = np.einsum("qi,qi->q", self._fronts, centre - origins) > 0
        ahead = depth.min(axis=1) > NEAR_M
        safe = np.where(depth > NEAR_M, depth, NEAR_M)[..., None]
        pixels = np.clip(camera[..., :2] / safe * k.fx + [k.cx + cx_shift, k.cy], -1e6, 1e6)
        low = np.floor(np.nan_to_num(pixels.min(axis=1))).astype(int)
        high = np.ceil(np.nan_to_num(pixels.max(axis=1))).astype(int) + 1
        low, high = np.maximum(low, 0), np.minimum(high, [width, height])
        x, y = pixels[..., 0], pixels[..., 1]
        after = [1, 2, 3, 0]  # each corner's next one
        area = 0.5 * np.abs(np.sum(x * y[:, after] - x[:, after] * y, axis=1))
        drawn = facing & (depth.max(axis=1) > NEAR_M) & ~(ahead & (
            (low[:, 0] >= high[:, 0]) | (low[:, 1] >= high[:, 1]) | (area < MIN_AREA_PX)))
        levels = np.clip(0.5 * np.log2(TEXTURE_PX**2 / np.maximum(area, 1.0)), 0, MAX_LEVEL).astype(int)
        levels[~ahead] = 0
        sizes = TEXTURE_PX >> levels
        kmat = k.matrix()
        kmat[0, 2] += cx_shift
        planes = np.stack([self._us @ rotation.T / sizes[:, None], self._vs @ rotation.T / sizes[:, None],
                           (origins - centre) @ rotation.T], axis=2)  # (Q, 3, 3) columns
        homographies = kmat @ planes
        homographies[:, 0] -= low[:, 0, None] * homographies[:, 2]
        homographies[:, 1] -= low[:, 1, None] * homographies[:, 2]
        distance = np.linalg.norm(camera.mean(axis=1), axis=1)
        for q in np.nonzero(drawn)[0][np.argsort(-distance[drawn])]:
            texture = self.textures[self.quads[q].texture][levels[q]]  # MAX_LEVEL < pyramid size
            if ahead[q]:
                (x0, y0), (x1, y1) = low[q], high[q]
                roi = np.ascontiguousarray(image[y0:y1, x0:x1])
                cv2.warpPerspective(texture, homographies[q], (x1 - x0, y1 - y0), dst=roi,
                                    flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_TRANSPARENT)
                image[y0:y1, x0:x1] = roi
            else:
                self._draw_clipped(image, camera[q], texture, planes[q], kmat)
        return image

    @staticmethod
    def _draw_clipped(image: np.ndarray, corners: np.ndarray, texture: np.ndarray, plane: np.ndarray,
                      kmat: np.ndarray) -> None:
        """Draw the part of a quad in front of the near plane, through a polygon mask."""
        height, width = image.shape
        polygon = _clip_near(corners)
        if len(polygon) < 3:
            return
        pixels = polygon @ kmat.T
        pixels = pixels[:, :2] / pixels[:, 2:3]
        x0, y0 = np.maximum(np.floor(pixels.min(axis=0)).astype(int), 0)
        x1, y1 = np.minimum(np.ceil(pixels.max(axis=0)).astype(int) + 1, [width, height])
        if x0 >= x1 or y0 >= y1:
            return
        homography = np.array([[1, 0, -x0], [0, 1, -y0], [0, 0, 1.0]]) @ kmat @ plane
        roi = image[y0:y1, x0:x1].copy()
        warped = cv2.warpPerspective(texture, homography, (x1 - x0, y1 - y0), dst=roi.copy(),
                                     flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_TRANSPARENT)
        mask = np.zeros_like(roi)
        cv2.fillConvexPoly(mask, np.round(pixels - [x0, y0]).astype(np.int32), 1)
        image[y0:y1, x0:x1] = np.where(mask > 0, warped, roi)


def _clip_near(corners: np.ndarray) -> np.ndarray:
    """The part of a polygon (camera coordinates) in front of the near plane (Sutherland-Hodgman)."""
    out = []
    for i in range(len(corners)):
        a, b = corners[i], corners[(i + 1) % len(corners)]
        a_in, b_in = a[2] >= NEAR_M, b[2] >= NEAR_M
        if a_in:
            out.append(a)
        if a_in != b_in:
            s = (NEAR_M - a[2]) / (b[2] - a[2])
            out.append(a + s * (b - a))
    return np.array(out)


class StereoRouteScene(StereoWorld):
    """The ``stereo_world`` scene for ``sim://`` devices: the route comes from the URL option
    ``route`` or the scenario's ``scene_params.route``; time wraps at the route's end (the pose
    then jumps back to the start)."""

    def __init__(self, scenario: Any, seed: int, **overrides: Any) -> None:
        params = {**scenario.device, **scenario.scene_params,
                  **{k: v for k, v in overrides.items() if v is not None}}
        route = str(params.pop("route", "motorway"))
        super().__init__(route, seed, **params)
        self.duration_s = self.frames / self.fps

    def render(self, t: float, index: int) -> tuple[np.ndarray, np.ndarray]:
        return super().render(t % self.duration_s, index)

    def truth(self, t: float) -> dict[str, float]:
        return super().truth(t % self.duration_s)
