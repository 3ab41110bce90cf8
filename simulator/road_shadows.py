"""A motorway seen from a pole camera: vehicles and their attached cast shadows on asphalt.

The camera stands ``camera_height_m`` up beside the carriageway (``camera_offset_m`` across),
looks along the road (``camera_yaw_deg`` off it) pitched ``camera_pitch_deg`` down; a pinhole of
``fx`` px. Vehicles are boxes (a body and a cabin or a lorry's box) of several sizes and colours,
dark ones included (a dark car over asphalt is nearly its own shadow's colour), in four lanes
with both directions of traffic at ``speed_m_s``, ``gap_m`` apart on average. A box's shadow on
the road is the convex hull of its corners pushed along the sun's rays onto the ground: hard,
attached at the wheels, cast sideways or ahead by a low sun. Light is the surveillance scene's
(paper 02: Planckian sun and sky, a face gets albedo x (sun cos(i) / sin(elevation) + sky x its
sky view), a shadow albedo x sky); a ``cloud`` passes over the road now and then, dimming the
sun where it is. Ground truth: 255 object, 50 shadow (where the sun reaches, outside objects),
170 a 1-px band round each object's outline (CDnet's unknown), 0 the rest.

    fieldsense simulate surveillance --scenario road-noon --out DIR [--frames 300] [--seed 0]
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from appliance.errors import SimulatorError
from drivers.samples import Intrinsics
from simulator.scenario import Scenario
from simulator.surveillance import OBJECT, SHADOW, SurveillanceScene

UNKNOWN = 170
TREE_CELL_M = 0.2  # grid of the tree shade pattern on the ground (m)
LANES_M = (-5.6, -1.9, 1.9, 5.6)  # lane centres across the road (x, m); x < 0 drives away
# kind -> (length, width, height of the body; cabin height over it, cabin length share)
KINDS: dict[str, tuple[float, float, float, float, float]] = {
    "car": (4.4, 1.8, 0.8, 0.6, 0.55),
    "small": (3.6, 1.6, 0.8, 0.65, 0.6),
    "van": (5.2, 2.0, 2.0, 0.0, 0.0),
    "lorry": (12.0, 2.5, 3.4, 0.0, 0.0),
}
# B, G, R albedos: black, dark grey, dark blue, silver, white, red, dark green, yellow
COLOURS = ((0.035, 0.035, 0.04), (0.07, 0.07, 0.07), (0.14, 0.05, 0.04), (0.45, 0.45, 0.44),
           (0.72, 0.72, 0.70), (0.06, 0.07, 0.50), (0.06, 0.12, 0.05), (0.05, 0.45, 0.60))


@dataclass(frozen=True, slots=True)
class Vehicle:
    lane: float  # x of the lane centre (m)
    y0: float  # position along the road at t = 0 (m)
    speed: float  # m/s along y (sign: direction)
    kind: str
    albedo: tuple[float, float, float]


class RoadScene(SurveillanceScene):
    """Renders frames and CDnet labels; light, camera noise and clip writing are the
    surveillance scene's."""

    def __init__(self, scenario: Scenario, seed: int, **overrides: Any) -> None:
        device = {**scenario.device, **overrides}
        self.params = dict(scenario.scene_params)
        width, height = int(device.get("width", 320)), int(device.get("height", 240))
        if width < 64 or height < 48:
            raise SimulatorError(f"road scene: {width}x{height} is too small (>= 64x48)")
        fx = float(device.get("fx", 400.0)) * width / 320.0
        self.intrinsics = Intrinsics(fx, fx, width / 2.0, height / 2.0, width, height)
        self.fps = float(device.get("fps", 25.0))
        self._rng = np.random.default_rng(seed)
        self._noise_seed = seed
        self._rotation, self._centre = self._camera_pose()
        self._xy, self._on_ground = self._ground_points(height, width)
        self._ground = self._make_road(height, width)
        self._sunlit = np.ones((height, width), np.float32)
        self._vehicles = self._traffic()
        self._trees = self._tree_canopy()

    # --- geometry --------------------------------------------------------------------------
    def _camera_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """World -> camera rotation and the camera centre. World: x across the road, y along
        it, z up; camera: x right, y down, z forward."""
        p = self.params
        pitch, yaw = math.radians(float(p.get("camera_pitch_deg", 12.0))), \
            math.radians(float(p.get("camera_yaw_deg", 0.0)))
        forward = np.array([math.sin(yaw) * math.cos(pitch), math.cos(yaw) * math.cos(pitch),
                            -math.sin(pitch)])
        right = np.array([math.cos(yaw), -math.sin(yaw), 0.0])
        down = np.cross(forward, right)
        centre = np.array([float(p.get("camera_offset_m", 0.0)), 0.0, float(p.get("camera_height_m", 10.0))])
        return np.stack([right, down, forward]), centre

    def _project(self, points: np.ndarray) -> np.ndarray:
        """World points (N x 3) -> image points (N x 2, px); points behind are pushed to z 0.1."""
        cam = (points - self._centre) @ self._rotation.T
        z = np.maximum(cam[:, 2], 0.1)
        k = self.intrinsics
        return np.stack([k.fx * cam[:, 0] / z + k.cx, k.fy * cam[:, 1] / z + k.cy], axis=1)

    def _pixel_box(self, points: np.ndarray) -> tuple[slice, slice]:
        """Rows and columns that can show ``points`` (the whole frame when some are behind)."""
        h, w = self._on_ground.shape
        if (((points - self._centre) @ self._rotation[2]) < 0.5).any():
            return slice(0, h), slice(0, w)
        image = self._project(points)
        x0, y0 = np.clip(np.floor(image.min(axis=0)).astype(int) - 1, 0, (w, h))
        x1, y1 = np.clip(np.ceil(image.max(axis=0)).astype(int) + 2, 0, (w, h))
        return slice(y0, y1), slice(x0, x1)

    def _ground_points(self, h: int, w: int) -> tuple[np.ndarray, np.ndarray]:
        """Each pixel's ray met with the ground: x, y (m) per pixel, and whether it meets it."""
        k = self.intrinsics
        us, vs = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
        rays = np.stack([(us - k.cx) / k.fx, (vs - k.cy) / k.fy, np.ones_like(us)], axis=-1) @ self._rotation
        down = rays[..., 2] < -1e-6
        t = np.where(down, -self._centre[2] / np.where(down, rays[..., 2], -1.0), 0.0)
        return self._centre[:2] + t[..., None] * rays[..., :2], down & (t < 400.0)

    def _make_road(self, h: int, w: int) -> np.ndarray:
        """Albedo of what the camera sees behind the traffic: asphalt with lane markings,
        verges of grass, a hazy far field above the horizon."""
        ground = self._on_ground
        x, y = self._xy[..., 0], self._xy[..., 1]
        rng = self._rng
        grain = cv2.resize(rng.normal(0, 1, (h // 2, w // 2)).astype(np.float32), (w, h))
        patches = cv2.resize(rng.normal(0, 1, (8, 8)).astype(np.float32), (w, h),
                             interpolation=cv2.INTER_CUBIC)
        grain_share = float(self.params.get("asphalt_grain", 0.04))
        grey = float(self.params.get("asphalt_albedo", 0.16)) * (1.0 + grain_share * grain + 0.08 * patches)
        albedo = np.repeat(grey[..., None], 3, axis=2) * np.array([1.0, 1.0, 1.03], np.float32)
        paint = np.zeros((h, w), bool)
        for edge in (-7.5, 7.5):
            paint |= np.abs(x - edge) < 0.12
        for lane_line in (-3.75, 3.75):
            paint |= (np.abs(x - lane_line) < 0.08) & ((y % 12.0) < 3.0)
        albedo[paint] = 0.65
        verge = np.abs(x) > 8.0
        albedo[verge] = np.array([0.06, 0.20, 0.12], np.float32) * (1.0 + 0.2 * grain[verge, None])
        albedo[~ground] = np.array([0.55, 0.50, 0.45], np.float32)
        return np.clip(albedo, 0.01, 0.9).astype(np.float32)

    def _traffic(self) -> list[Vehicle]:
        """Vehicles on a loop of ``loop_m`` per lane, spaced ``gap_m`` on average."""
        p, rng = self.params, self._rng
        speed, gap, loop = float(p.get("speed_m_s", 25.0)), float(p.get("gap_m", 40.0)), self._loop()
        kinds = list(KINDS)
        weights = np.array([float(v) for v in p.get("kind_weights", (0.5, 0.2, 0.2, 0.1))])
        dark = float(p.get("dark_share", 0.35))
        out = []
        for lane in LANES_M:
            y = rng.uniform(0, gap)
            while y < loop:
                kind = kinds[int(rng.choice(len(kinds), p=weights / weights.sum()))]
                colour = COLOURS[int(rng.integers(0, 3))] if rng.random() < dark else \
                    COLOURS[int(rng.integers(3, len(COLOURS)))]
                lane_speed = speed * rng.uniform(0.85, 1.1) * (1.0 if lane < 0 else -1.0)
                out.append(Vehicle(lane + rng.uniform(-0.3, 0.3), y, lane_speed, kind, colour))
                y += KINDS[kind][0] + gap * rng.uniform(0.4, 1.6)
        return out

    def _truth_id_of(self, vehicle: Vehicle, t: float) -> int:
        """1000 x (the vehicle's number + 1) + its laps of the loop (each pass is a new object)."""
        laps = int((vehicle.y0 + vehicle.speed * t) // self._loop())
        return 1000 * (self._vehicles.index(vehicle) + 1) + laps % 1000

    def _loop(self) -> float:
        return float(self.params.get("loop_m", 500.0))

    # --- light -----------------------------------------------------------------------------
    def sun_vector(self) -> np.ndarray:
        """Unit vector towards the sun in road coordinates (the road runs along compass
        ``camera_heading_deg``, the camera looking along it)."""
        p = self.params
        az = math.radians(float(p["sun_azimuth_deg"]) - float(p.get("camera_heading_deg", 0.0)))
        el = math.radians(float(p["sun_elevation_deg"]))
        return np.array([math.sin(az) * math.cos(el), math.cos(az) * math.cos(el), math.sin(el)])

    def sun_angles(self) -> tuple[float, float]:
        return float(self.params["sun_azimuth_deg"]), float(self.params["sun_elevation_deg"])

    def shadow_geometry(self) -> tuple[float, float]:
        az = float(self.params["sun_azimuth_deg"]) - float(self.params.get("camera_heading_deg", 0.0))
        away = math.radians(az + 180.0)
        return math.degrees(math.atan2(-math.cos(away), math.sin(away))) % 360.0, \
            1.0 / math.tan(math.radians(float(self.params["sun_elevation_deg"])))

    def _cloud(self, t: float, h: int, w: int) -> np.ndarray:
        """Share of the sun that reaches each pixel: a soft cloud shadow drifting across the
        frame during [start, start + duration) of ``cloud_s`` (1 elsewhere and without one)."""
        cloud = self.params.get("cloud_s")
        if not cloud:
            return self._sunlit
        start, duration = (float(v) for v in cloud)
        phase = (t - start) / duration
        if not 0.0 <= phase < 1.0:
            return self._sunlit
        ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
        cx, radius = -0.6 * w + 2.2 * w * phase, 0.7 * w
        blob = np.exp(-(((xs - cx) / radius) ** 2 + ((ys - 0.5 * h) / (0.8 * h)) ** 2) * 2.0)
        return (1.0 - float(self.params.get("cloud_depth", 0.85)) * blob).astype(np.float32)

    def _tree_canopy(self) -> np.ndarray | None:
        """Leafy shade on the ground along one side (``tree_shadows = [x from, x to]`` m across
        the road): a thresholded smooth noise on a 0.2 m grid along the first 150 m."""
        band = self.params.get("tree_shadows")
        if not band:
            return None
        x0, x1 = (float(v) for v in band)
        cells = (int(150.0 / TREE_CELL_M), max(int((x1 - x0) / TREE_CELL_M), 2))
        noise = cv2.resize(self._rng.normal(0, 1, (cells[0] // 6 + 2, cells[1] // 6 + 2)).astype(np.float32),
                           cells[::-1], interpolation=cv2.INTER_CUBIC)
        return cv2.GaussianBlur((noise > 0.2).astype(np.float32), (0, 0), 0.8)

    def _tree_shade(self, t: float) -> np.ndarray:
        """Share of the sun the swaying trees take from each ground pixel at ``t`` (static
        background in the labels: no moving object casts it)."""
        if self._trees is None:
            return np.zeros(self._on_ground.shape, np.float32)
        x0 = float(self.params["tree_shadows"][0])
        sway = 0.35 * math.sin(2 * math.pi * t / 2.3) + 0.15 * math.sin(2 * math.pi * t / 0.9 + 1.0)
        col = ((self._xy[..., 0] - x0 - sway) / TREE_CELL_M).astype(np.float32)
        row = (self._xy[..., 1] / TREE_CELL_M).astype(np.float32)
        shade = cv2.remap(self._trees, col, row, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                          borderValue=0)
        return np.where(self._on_ground, shade, 0.0).astype(np.float32)

    # --- rendering -------------------------------------------------------------------------
    def _boxes(self, vehicle: Vehicle, t: float) -> list[tuple[np.ndarray, np.ndarray, float]]:
        """The vehicle's boxes at ``t``: (min corner, max corner, albedo scale), world m."""
        length, width, height, cabin_h, cabin_share = KINDS[vehicle.kind]
        loop = self._loop()
        y = (vehicle.y0 + vehicle.speed * t) % loop - 0.1 * loop
        lo = np.array([vehicle.lane - width / 2, y - length / 2, 0.25 if height < 1.0 else 0.35])
        hi = np.array([vehicle.lane + width / 2, y + length / 2, lo[2] + height])
        boxes = [(lo, hi, 1.0)]
        if cabin_h > 0:
            c_lo = np.array([lo[0] + 0.1, y - cabin_share * length / 2 - 0.3 * np.sign(vehicle.speed), hi[2]])
            c_hi = np.array([hi[0] - 0.1, c_lo[1] + cabin_share * length, hi[2] + cabin_h])
            boxes.append((c_lo, c_hi, 0.5))  # windows: darker than the paint
        if self.params.get("under_body", "object") == "object":  # the gap under the body: dark object
            wheels_lo, wheels_hi = lo.copy(), hi.copy()
            wheels_lo[2], wheels_hi[2] = 0.0, lo[2]
            wheels_lo[:2] += 0.15
            wheels_hi[:2] -= 0.15
            boxes.append((wheels_lo, wheels_hi, 0.15))
        return boxes

    def _layout(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``_draw`` at ``t``, kept for the next call at the same time (labels, then render)."""
        cached = getattr(self, "_cached", None)
        if cached is None or cached[0] != t:
            self._cached = (t, self._draw(t))
        return self._cached[1]

    def _draw(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Per pixel: face shading factor (sun part of the irradiance; -1: ground), albedo,
        object mask, cast-shadow mask."""
        h, w = self._ground.shape[:2]
        albedo = self._ground.copy()
        sun_share = np.full((h, w), -1.0, np.float32)
        objects = np.zeros((h, w), np.uint8)
        shadow = np.zeros((h, w), np.uint8)
        near = np.zeros((h, w), np.uint8)
        under = np.zeros((h, w), np.uint8)
        s = self.sun_vector()
        placed = []
        for vehicle in self._vehicles:
            boxes = self._boxes(vehicle, t)
            corners = np.vstack([_corners(lo, hi) for lo, hi, _ in boxes])
            depth = (corners - self._centre) @ self._rotation[2]
            if depth.min() > 0.5 and depth.max() < float(self.params.get("far_m", 250.0)):
                placed.append((vehicle, boxes))
        for _, boxes in placed:  # shadows on the ground first, tested in road coordinates
            for lo, hi, _ in boxes:
                corners = _corners(lo, hi)
                on_ground = corners - (corners[:, 2:3] / s[2]) * s[None, :]
                _ground_hull(shadow, self._xy, on_ground[:, :2], self._pixel_box(on_ground))
            lo, hi = boxes[0][0].copy(), boxes[0][1].copy()  # ground within 1.2 m sees less sky
            lo[:2] -= 1.2
            hi[:2] += 1.2
            footprint = _corners(lo, hi) * np.array([1.0, 1.0, 0.0])
            _ground_hull(near, self._xy, footprint[:, :2], self._pixel_box(footprint))
            body = _corners(boxes[0][0], boxes[0][1]) * np.array([1.0, 1.0, 0.0])
            _ground_hull(under, self._xy, body[:, :2], self._pixel_box(body))
        distance = [float(np.hypot(*(b[0][0][:2] - self._centre[:2]))) for _, b in placed]
        self._ids = np.zeros((h, w), np.int32)  # per pixel: the truth id of the vehicle seen there
        self._full = {}
        for index in np.argsort(distance)[::-1]:  # far to near
            vehicle, boxes = placed[index]
            own = np.zeros((h, w), np.uint8)
            for lo, hi, scale in boxes:
                colour = np.array(vehicle.albedo, np.float32) * scale
                if scale == 0.5 and self.params.get("vehicle_detail", False):
                    colour = np.array((0.10, 0.09, 0.08), np.float32)  # glass: dark, sky reflected
                self._draw_box(lo, hi, colour, s, albedo, sun_share, own, colour_is_glass=scale == 0.5)
            objects |= own
            truth_id = self._truth_id_of(vehicle, t)
            self._ids[own > 0] = truth_id
            self._full[truth_id] = ("vehicle", int(own.sum()), cv2.boundingRect(own))
        obj = objects.astype(bool)
        self._sky_seen = 1.0 - float(self.params.get("occlusion", 0.3)) * cv2.GaussianBlur(
            near.astype(np.float32), (0, 0), 2.0)
        self._sky_seen[under.astype(bool)] = 1.0 - float(self.params.get("under_occlusion", 0.8))
        return sun_share, albedo, obj, shadow.astype(bool) & ~obj & self._on_ground

    def _draw_box(self, lo: np.ndarray, hi: np.ndarray, colour: np.ndarray, sun: np.ndarray,
                  albedo: np.ndarray, sun_share: np.ndarray, objects: np.ndarray,
                  colour_is_glass: bool = False) -> None:
        """Paint the box's faces that face the camera, each with its sun incidence; with
        ``vehicle_detail`` each face carries a vehicle's structure (see ``_face_detail``)."""
        centre = (lo + hi) / 2
        for axis in range(3):
            for side in (-1.0, 1.0):
                normal = np.zeros(3)
                normal[axis] = side
                face_point = centre.copy()
                face_point[axis] = hi[axis] if side > 0 else lo[axis]
                if np.dot(self._centre - face_point, normal) <= 0 or (axis == 2 and side < 0):
                    continue
                polygon = self._project(_face(lo, hi, axis, side))
                x0, y0 = np.floor(polygon.min(axis=0)).astype(int)
                x1, y1 = np.ceil(polygon.max(axis=0)).astype(int) + 1
                x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, objects.shape[1]), min(y1, objects.shape[0])
                if x0 >= x1 or y0 >= y1:
                    continue
                mask = np.zeros((y1 - y0, x1 - x0), np.uint8)
                local = np.round((polygon - (x0, y0)) * 16).astype(np.int32)
                cv2.fillConvexPoly(mask, local, 1, cv2.LINE_8, 4)
                inside = mask.astype(bool)
                albedo[y0:y1, x0:x1][inside] = colour
                if self.params.get("vehicle_detail", False):
                    detail = _face_detail(polygon - (x0, y0), mask.shape, axis, glass=colour_is_glass)
                    albedo[y0:y1, x0:x1][inside] *= detail[inside, None]
                sun_share[y0:y1, x0:x1][inside] = max(0.0, float(np.dot(normal, sun))) / sun[2]
                objects[y0:y1, x0:x1] |= mask

    def labels(self, t: float) -> np.ndarray:
        _, _, objects, shadow = self._layout(t)
        h, w = objects.shape
        out = np.zeros((h, w), np.uint8)
        out[shadow & (self._cloud(t, h, w) > 0.5) & (self._tree_shade(t) < 0.5)] = SHADOW  # where sun reaches
        out[objects] = OBJECT
        rim = cv2.morphologyEx(objects.view(np.uint8), cv2.MORPH_GRADIENT, np.ones((3, 3), np.uint8)) > 0
        out[rim] = UNKNOWN
        return out

    def render(self, t: float, index: int) -> np.ndarray:
        sun_share, albedo, objects, shadow = self._layout(t)
        albedo = albedo.copy()
        h, w = objects.shape
        sun, sky = self.illuminants(t)
        ground = sun_share < 0
        lit = np.where(ground, 1.0 - cv2.GaussianBlur(shadow.astype(np.float32), (3, 3), 0.6),
                       np.maximum(sun_share, 0.0)).astype(np.float32)
        lit *= self._cloud(t, h, w)
        lit = np.where(ground, lit * (1.0 - self._tree_shade(t)), lit)
        # faces see part of the sky; ground beside a vehicle less of it than open road
        sky_view = np.where(objects, 0.7, self._sky_seen).astype(np.float32)
        radiance = albedo * (sun[None, None, :] * lit[..., None] + sky[None, None, :] * sky_view[..., None])
        specular = objects & (albedo.mean(axis=2) > 0.3)  # a glint on light paint
        radiance[specular] += 0.02
        linear = np.clip(radiance * float(self.params.get("exposure", 1.6)), 0.0, 1.0)
        image = self._camera(cv2.GaussianBlur(linear, (3, 3), 0.5), index)
        quality = int(self.params.get("jpeg_quality", 0))  # CDnet's frames are JPEG files
        if quality > 0:
            ok, data = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, quality])
            image = cv2.imdecode(data, cv2.IMREAD_COLOR) if ok else image
        return image


def _face_detail(polygon: np.ndarray, shape: tuple[int, int], axis: int, glass: bool) -> np.ndarray:
    """Albedo factor over a face's bounding box (polygon: its 4 corners in box pixels, in
    ``_face`` order): the structure that gives a real vehicle's image edges inside it. Side,
    front and back faces: a dark sill or bumper along the bottom quarter, a bright trim line,
    lamps at the corners; the roof and bonnet: the sky's reflection brightening towards the
    far edge; glass: a sky reflection graded bottom to top with dark pillars at the ends."""
    unit = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], np.float32)
    to_face = cv2.getPerspectiveTransform(polygon.astype(np.float32), unit)
    ys, xs = np.mgrid[0:shape[0], 0:shape[1]].astype(np.float32)
    uv = cv2.perspectiveTransform(np.stack([xs + 0.5, ys + 0.5], axis=-1).reshape(-1, 1, 2), to_face)
    u, v = uv[:, 0, 0].reshape(shape), uv[:, 0, 1].reshape(shape)
    out = np.ones(shape, np.float32)
    if glass:
        out = 0.7 + 1.6 * np.clip(v, 0, 1)
        out[(u < 0.12) | (u > 0.88)] = 0.5
        return out
    if axis == 2:  # roof or bonnet
        return (0.9 + 0.5 * np.clip(u, 0, 1)).astype(np.float32)
    out[v < 0.25] = 0.35
    out[(v > 0.55) & (v < 0.62)] = 1.8
    if axis == 1:  # front or back: lamps at the corners
        out[((u < 0.18) | (u > 0.82)) & (v > 0.35) & (v < 0.55)] = 4.0
    return out


def _corners(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    return np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])


def _face(lo: np.ndarray, hi: np.ndarray, axis: int, side: float) -> np.ndarray:
    """The four corners of a box face in order round it."""
    fixed = hi[axis] if side > 0 else lo[axis]
    a, b = [i for i in range(3) if i != axis]
    out = []
    for ua, ub in ((0, 0), (1, 0), (1, 1), (0, 1)):
        point = np.empty(3)
        point[axis] = fixed
        point[a] = (lo[a], hi[a])[ua]
        point[b] = (lo[b], hi[b])[ub]
        out.append(point)
    return np.array(out)


def _ground_hull(mask: np.ndarray, xy: np.ndarray, points: np.ndarray, box: tuple[slice, slice]) -> None:
    """Set ``mask`` inside ``box`` where the pixel's ground point ``xy`` (m) is inside the
    convex hull of ``points`` (N x 2, m)."""
    hull = cv2.convexHull(points.astype(np.float32)).reshape(-1, 2).astype(np.float64)
    lo, hi = hull.min(axis=0), hull.max(axis=0)
    sub = xy[box]
    near = (sub[..., 0] >= lo[0]) & (sub[..., 0] <= hi[0]) & (sub[..., 1] >= lo[1]) & (sub[..., 1] <= hi[1])
    ys, xs = np.nonzero(near)
    if len(ys) == 0:
        return
    p = sub[ys, xs]
    ys, xs = ys + box[0].start, xs + box[1].start
    inside = np.ones(len(ys), bool)
    area = float(np.sum(hull[:, 0] * np.roll(hull[:, 1], -1) - np.roll(hull[:, 0], -1) * hull[:, 1]))
    for a, b in zip(hull, np.roll(hull, -1, axis=0), strict=True):
        cross = (b[0] - a[0]) * (p[:, 1] - a[1]) - (b[1] - a[1]) * (p[:, 0] - a[0])
        inside &= cross * np.sign(area) >= 0
    mask[ys[inside], xs[inside]] = 1
