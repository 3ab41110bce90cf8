"""An outdoor site for the illumination estimator: write frames, scene file, meshes, manifest, truth.

    fieldsense simulate outdoor --out DIR --frames N --seed S [--start ISO] [--interval S] [--renderer R]

The light is rendered by one of two renderers, neither of which is the estimator's model:
``mitsuba`` (Mitsuba 3 path tracing with full diffuse interreflection, ``simulator/site_mitsuba.py``;
the benchmark's ground truth, a bench extra) or ``fast`` (the simulator's own ray casting, sky
visibility and three bounces, ``simulator/site_rays.py``; ray-cast tables once per scene, then array
math per frame: what ``sim://outdoor`` serves live). On top of either: camera noise, the sRGB
encoding, exposure steps, passing clouds, a sky that changes colour and a moving ball (which also
casts a shadow). The sun's position is NREL SPA (pvlib), called here on its own."""

from __future__ import annotations

import argparse
import csv
import math
import time
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pandas as pd
import pvlib

from appliance.errors import SimulatorError
from drivers.frames import parse_time
from drivers.samples import Intrinsics
from simulator.outdoor_light import BALL_RADIUS, SHADOW_STEP_S, PlaneCaster, Planes, shadow_step
from simulator.scenario import Scenario, load_scenario
from simulator.site_rays import SURFACE_OFFSET_M, Bounces, SiteCamera, SiteRays
from simulator.sites import site

NOISE_BANK = 6
ENCODE_LEVELS = 16384
SUN_TABLE_S = 64  # NREL SPA is evaluated for this many whole seconds at once, then interpolated
CAMERA_UP = (0.0, 0.0, 1.0)
SUN_RGB = np.array([1.0, 0.93, 0.82]) * 1.3
SKY_CLEAR = np.array([0.16, 0.22, 0.34])
SKY_OVERCAST = np.array([0.30, 0.30, 0.31])
BALL_ALBEDO = np.array([0.75, 0.62, 0.08])
RENDERERS = ("fast", "mitsuba")


def _camera(device: dict[str, Any], scale: float, position: tuple, target: tuple) -> SiteCamera:
    width = round(int(device.get("width", 640)) * scale)
    height = round(int(device.get("height", 480)) * scale)
    fx, fy = float(device.get("fx", 520.0)) * scale, float(device.get("fy", 520.0)) * scale
    matrix = np.array([[fx, 0, width / 2.0], [0, fy, height / 2.0], [0, 0, 1]])
    distortion = np.array(device.get("distortion", [0.0] * 5), float)
    return SiteCamera(width, height, matrix, distortion, np.array(position, float), np.array(target, float),
                      np.array(CAMERA_UP))


def srgb_codes(linear: np.ndarray) -> np.ndarray:
    """IEC 61966-2-1 sRGB encoding of linear values in [0, 1] to 8-bit code values (float)."""
    linear = np.clip(linear, 0.0, 1.0)
    encoded = np.where(linear <= 0.0031308, 12.92 * linear, 1.055 * linear ** (1 / 2.4) - 0.055)
    return 255.0 * encoded


class OutdoorScene:
    """The outdoor site. ``render(t, index)`` gives a BGR frame at scene time ``t`` (s after start)."""

    def __init__(self, scenario: Scenario, seed: int, **overrides: Any) -> None:
        device = {**scenario.device, **{k: v for k, v in overrides.items() if k in ("fps",)}}
        params = {**scenario.scene_params, **{k: v for k, v in overrides.items() if k != "fps"}}
        self.params = params
        self.fps = float(device.get("fps", 5.0))
        self.ball = bool(params.get("ball", True))  # the moving ball (set False to see its effect)
        self.renderer = str(params.get("renderer", "fast"))
        if self.renderer not in RENDERERS:
            raise SimulatorError(f"renderer: {self.renderer!r} is not one of {', '.join(RENDERERS)}")
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        self.latitude = float(params.get("latitude", 57.0488))
        self.longitude = float(params.get("longitude", 9.9217))
        self.altitude_m = float(params.get("altitude_m", 10.0))
        self.north_offset_deg = float(params.get("north_offset_deg", 0.0))
        start = params.get("start", "now")
        self.start_epoch = time.time() if start == "now" else parse_time(str(start))
        self.live_start = start == "now"  # sim:// devices set start_epoch from their clock
        self.site = site(str(params.get("site", "plaza")))
        self.camera = camera = _camera(device, float(params.get("scale", 1.0)), self.site.camera_position,
                                       self.site.camera_target)
        self.layout = self.site.layout()
        self.albedos = np.array([a for *_, a in self.layout], float)
        k = camera.matrix
        self.intrinsics = Intrinsics(k[0, 0], k[1, 1], k[0, 2], k[1, 2], camera.width, camera.height,
                                     tuple(camera.distortion))
        self._interreflection = bool(params.get("interreflection", True))
        self._tables_ready = False  # the ray-cast tables or the Mitsuba scene: see prepare()
        sigma = float(params.get("noise_dn", 1.5))
        shape = (NOISE_BANK, camera.height, camera.width, 3)
        self._noise = self.rng.normal(0, sigma, shape).astype(np.float32)
        self._events = self._plan_events()
        self._sun_tables: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # first second -> SPA angles
        # shadows and bounces cast per shadow step; after start() the next one ahead in a thread
        self.caster = PlaneCaster(self._cast_planes, lambda epoch: self.sun_position(epoch)[2])
        self._work: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        levels = np.linspace(0.0, 1.0, ENCODE_LEVELS)  # linear -> code lookup, fine enough for 8 bits
        self._encode_lut = srgb_codes(levels).astype(np.float32)

    def prepare(self) -> None:
        """Build the ray-cast tables (~6 s) or load the Mitsuba scene once, before the first frame; a
        device calls it when started, so a scene built only to check a config never pays it."""
        if self._tables_ready:
            return
        if self.renderer == "mitsuba":
            from simulator.site_mitsuba import MitsubaSite

            self._mitsuba = MitsubaSite(self.layout, self.camera,
                                        sun_spp=int(self.params.get("sun_spp", 16)),
                                        sky_spp=int(self.params.get("sky_spp", 64)),
                                        max_depth=int(self.params.get("max_depth", 6)))
        else:
            self._precompute(self._interreflection)
        self._tables_ready = True

    def _precompute(self, interreflection: bool) -> None:
        cam = self.camera
        self._view = cam.pixel_directions()
        self._view32 = self._view.astype(np.float32)
        self._rays = SiteRays([mesh for _, mesh, _, _ in self.layout])
        origins = np.tile(cam.position, (len(self._view), 1))
        points, normals, surface = self._rays.first_hit(origins, self._view)
        self._hit = np.flatnonzero(surface >= 0)
        self._points, self._normals = points[self._hit], normals[self._hit]
        self._k = self.albedos[surface[self._hit]].astype(np.float32)
        self._depth = np.full(len(self._view), np.inf)
        self._depth[self._hit] = np.linalg.norm(self._points - cam.position, axis=1)
        self._offset_points = (self._points + self._normals * SURFACE_OFFSET_M).astype(np.float32)
        self._sky = self._rays.open_sky(self._points, self._normals, 48).astype(np.float32)
        self._bounce: Bounces | None = None
        if interreflection:  # gathered at one pixel of each 2x2 block, shared by the block
            us, vs = np.meshgrid(np.arange(cam.width), np.arange(cam.height))
            block = (vs // 2 * 2 * cam.width + us // 2 * 2).ravel()[self._hit]
            blocks, self._block_of = np.unique(block, return_inverse=True)
            first = np.zeros(len(blocks), int)
            first[self._block_of] = np.arange(len(self._hit))  # one hit pixel of each block
            self._bounce = Bounces(self._rays, self._points[first], self._normals[first])

    def _plan_events(self) -> dict[str, np.ndarray]:
        p, rng = self.params, np.random.default_rng(self.seed + 11)
        span = 3 * 86400.0
        cloud_period = float(p.get("cloud_period_s", 2400.0))
        clouds = np.cumsum(rng.exponential(cloud_period, int(span / cloud_period) + 2))
        exposure_period = float(p.get("exposure_period_s", 1800.0))
        steps = np.cumsum(rng.exponential(exposure_period, int(span / exposure_period) + 2))
        return {"cloud_t": clouds, "cloud_depth": rng.uniform(0.3, 1.05, len(clouds)),
                "cloud_width": rng.uniform(0.08, 0.2, len(clouds)) * cloud_period,
                "exposure_t": steps, "exposure": rng.choice([0.7, 0.85, 1.0, 1.15, 1.3], len(steps)),
                "sky_phase": rng.uniform(0, 2 * np.pi, 3)}

    def sun_position(self, epoch: float) -> tuple[float, float, np.ndarray]:
        """(azimuth deg from north, apparent elevation deg, scene unit vector) by NREL SPA (pvlib),
        standard atmosphere at the site's altitude, 12 C. SPA runs for ``SUN_TABLE_S`` whole
        seconds at a time (tables start at multiples of it; the last two are kept, so a frame
        and the shadow step ahead of it do not take turns rebuilding one); between two seconds
        the angles are interpolated linearly (the sun moves ~0.004 deg a second, so the error
        is far below 1e-6 deg)."""
        second = math.floor(epoch)
        first = second - second % SUN_TABLE_S
        table = self._sun_tables.get(first)
        if table is None:
            table = self._spa(first + np.arange(SUN_TABLE_S + 1.0))
            self._sun_tables = {**{k: v for k, v in self._sun_tables.items() if k == first - SUN_TABLE_S
                                   or k == first + SUN_TABLE_S}, first: table}
        azimuths, elevations = table
        k, w = second - first, epoch - second
        step = (azimuths[k + 1] - azimuths[k] + 180.0) % 360.0 - 180.0  # across north
        azimuth = float((azimuths[k] + w * step) % 360.0)
        elevation = float(elevations[k] + w * (elevations[k + 1] - elevations[k]))
        bearing, up = math.radians(azimuth + self.north_offset_deg), math.radians(elevation)
        vector = np.array([math.sin(bearing) * math.cos(up), math.cos(bearing) * math.cos(up), math.sin(up)])
        return azimuth, elevation, vector

    def _spa(self, epochs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Azimuths and apparent elevations (deg) at ``epochs`` (s) by NREL SPA."""
        times = pd.DatetimeIndex(pd.to_datetime(epochs, unit="s", utc=True))
        frame = pvlib.solarposition.spa_python(times, self.latitude, self.longitude, altitude=self.altitude_m,
                                               pressure=float(pvlib.atmosphere.alt2pres(self.altitude_m)),
                                               temperature=12.0, delta_t=67.0)
        return frame["azimuth"].to_numpy(float), frame["apparent_elevation"].to_numpy(float)

    def conditions(self, t: float) -> dict[str, Any]:
        """Sun direction, intensities (radiometric, before exposure), exposure and cloud at time t."""
        epoch = self.start_epoch + t
        azimuth, elevation, sun = self.sun_position(epoch)
        ev = self._events
        dips = ev["cloud_depth"] * np.exp(-((t - ev["cloud_t"]) / ev["cloud_width"]) ** 2)
        cloud = float(np.clip(1.0 - float(np.sum(dips)), 0.0, 1.0))
        height = max(0.0, math.sin(math.radians(elevation)))
        direct = SUN_RGB * cloud * height**0.3 * np.array([1.0, 0.97 + 0.03 * height, 0.9 + 0.1 * height])
        period = float(self.params.get("sky_period_s", 5400.0))
        drift = 1.0 + 0.18 * np.sin(2 * np.pi * t / period + ev["sky_phase"])
        sky = (SKY_CLEAR * cloud + SKY_OVERCAST * (1 - cloud)) * drift * (0.3 + 0.7 * height**0.5)
        step = np.searchsorted(ev["exposure_t"], t)
        exposure = 1.0 if step == 0 else float(ev["exposure"][step - 1])
        return {"epoch": epoch, "azimuth": azimuth, "elevation": elevation, "sun": sun,
                "direct": direct, "ambient": sky, "exposure": exposure, "cloud": cloud}

    def shadow_sun(self, t: float) -> np.ndarray | None:
        """The sun a frame at scene time ``t`` is shaded for (shadows, bounces and the ball's
        shadow): the sun of its shadow step, within SHADOW_REUSE_RAD of its own; None at night."""
        epoch = self.start_epoch + t
        if self.sun_position(epoch)[2][2] <= 0:
            return None
        return self.sun_position(shadow_step(epoch) * SHADOW_STEP_S)[2]

    def start(self) -> None:
        """A live device's scene (the device calls it when started): from now on the next
        shadow step is cast ahead in a thread, until ``close``."""
        self.caster.start()

    def close(self) -> None:
        """Stop casting ahead (the device calls it when closed)."""
        self.caster.close()

    def counters(self) -> dict[str, float]:
        """Shadow casts so far: on the rendering thread, ahead in the caster's thread, and the
        wall ms the rendering thread spent casting or waiting for a cast."""
        c = self.caster
        return {"casts_inline": c.cast_inline, "casts_ahead": c.cast_ahead,
                "casts_ahead_taken": c.ahead_taken, "cast_wait_ms": c.inline_s * 1e3}

    def ball_centre(self, t: float) -> np.ndarray:
        angle = 2 * np.pi * t / float(self.params.get("ball_period_s", 1200.0))
        x, y, rx, ry = self.site.ball_path
        return np.array([x + rx * math.cos(angle), y + ry * math.sin(angle), BALL_RADIUS])

    def linear(self, t: float, index: int = 0) -> np.ndarray:
        """The noiseless linear RGB image (H, W, 3) in camera units at time t (``index`` seeds the
        Mitsuba renderer's sampler)."""
        cam = self.camera
        return self._bgr(t, index, 1.0, np.empty((cam.height, cam.width, 3), np.float32))[..., ::-1]

    def _bgr(self, t: float, index: int, gain: float, out: np.ndarray) -> np.ndarray:
        """The noiseless linear image times ``gain``, BGR (H, W, 3) float32, written into ``out``."""
        self.prepare()
        c = self.conditions(t)
        # the exposure (and the gain) scale the light here rather than the whole image afterwards
        direct = (c["direct"] * c["exposure"] * gain).astype(np.float32)
        ambient = (c["ambient"] * c["exposure"] * gain).astype(np.float32)
        centre = self.ball_centre(t)
        if self.renderer == "mitsuba":
            ball = (centre, BALL_RADIUS, BALL_ALBEDO) if self.ball else None
            sun_part, sky_part = self._mitsuba.parts(c["sun"], ball, self.seed * 100_003 + index)
            out[:] = (sun_part * direct + sky_part * ambient)[..., ::-1]
            return out
        return self._fast_linear(c["epoch"], c["sun"], direct, ambient, centre, out)

    def _fast_linear(self, epoch: float, sun: np.ndarray, direct: np.ndarray, ambient: np.ndarray,
                     centre: np.ndarray, out: np.ndarray) -> np.ndarray:
        """BGR linear image (H, W, 3) float32: ``A ambient + D direct`` with the planes of the
        frame's shadow step (:class:`Planes`), the ball's shadow taken out of D where it falls
        and the ball drawn over. Every term is linear in the light (RGB ``direct`` and
        ``ambient``)."""
        planes = self.caster.planes(epoch, bool(sun[2] > 0))
        bgr_direct, bgr_ambient = direct[::-1].copy(), ambient[::-1].copy()
        light = np.zeros((6, 3), np.float32)  # (A | D) @ light = A ambient + D direct, per channel
        light[[0, 1, 2], [0, 1, 2]], light[[3, 4, 5], [0, 1, 2]] = bgr_ambient, bgr_direct
        flat = out.reshape(-1, 3)
        np.matmul(planes.shares, light, out=flat)
        if planes.up and self.ball:
            shadowed = planes.ball_shadow(centre)
            flat[self._hit[shadowed]] -= planes.sunlit_k[shadowed] * bgr_direct
        if self.ball:
            self._draw_ball(flat, centre, sun, bgr_direct, bgr_ambient, BALL_ALBEDO[::-1])
        return out

    def _cast_planes(self, sun: np.ndarray, up: bool) -> Planes:
        """The planes for ``sun`` (the sky only when not ``up``): shadow rays, bounces, shares.
        It only reads the scene's tables, so the caster may run it in a thread of its own."""
        shade = (self._rays.sunlit(self._points, self._normals, sun).astype(np.float32) if up
                 else np.zeros(len(self._points), np.float32))
        cam = self.camera
        ambient = np.ones((cam.width * cam.height, 3), np.float32)  # the sky seen directly
        direct = np.zeros((cam.width * cam.height, 3), np.float32)
        sky, lit = self._k * self._sky[:, None], self._k * shade[:, None]
        if self._bounce is not None:
            beta_a, beta_d = self._bounce.terms(self.albedos, sun if up else None)
            ambient[self._hit] = self._k * (self._sky[:, None] + beta_a.astype(np.float32)[self._block_of])
            direct[self._hit] = self._k * (shade[:, None] + beta_d.astype(np.float32)[self._block_of])
        else:
            ambient[self._hit], direct[self._hit] = sky, lit
        shares = np.concatenate([ambient[:, ::-1], direct[:, ::-1]], axis=1)  # BGR
        return Planes(sun.copy(), up, shares, np.ascontiguousarray(lit[:, ::-1]), self._offset_points)

    def _draw_ball(self, image: np.ndarray, centre: np.ndarray, sun: np.ndarray, direct: np.ndarray,
                   ambient: np.ndarray, albedo: np.ndarray) -> None:
        """Draw the ball into ``image`` (H*W, 3; ``direct``, ``ambient`` and ``albedo`` in its
        channel order). Only pixels whose view ray passes near the ball are intersected."""
        origin = self.camera.position
        offset = origin - centre
        distance_c = float(np.linalg.norm(offset))
        if distance_c <= BALL_RADIUS:
            return
        towards = (-offset / distance_c).astype(np.float32)
        cos_edge = math.sqrt(1.0 - (BALL_RADIUS / distance_c) ** 2)
        near = np.flatnonzero(self._view32 @ towards > cos_edge - 1e-4)
        b = self._view[near] @ offset
        disc = b**2 - (offset @ offset - BALL_RADIUS**2)
        keep = disc > 0
        near, b, disc = near[keep], b[keep], disc[keep]
        distance = -b - np.sqrt(disc)
        front = (distance > 0) & (distance < self._depth[near])
        inside, distance = near[front], distance[front]
        normal = (origin + self._view[inside] * distance[:, None] - centre) / BALL_RADIUS
        lit = np.maximum(0.0, normal @ sun) if sun[2] > 0 else 0.0
        sky_part = (0.5 + 0.5 * normal[:, 2:3]) * ambient
        image[inside] = albedo * (sky_part + np.asarray(lit)[..., None] * direct)

    def render(self, t: float, index: int) -> np.ndarray:
        """An 8-bit BGR frame: linear light, sRGB-encoded, camera noise added, quantised (both
        roundings to the nearest, by OpenCV's saturating conversions)."""
        if self._work is None:  # scratch images, reused frame after frame
            shape = (self.camera.height, self.camera.width, 3)
            self._work = (np.empty(shape, np.float32), np.empty(shape, np.uint16),
                          np.empty(shape, np.float32))
        light, levels, codes = self._work
        cv2.add(self._bgr(t, index, ENCODE_LEVELS - 1, light), (0.0, 0.0, 0.0, 0.0), dst=levels,
                dtype=cv2.CV_16U)
        np.minimum(levels, ENCODE_LEVELS - 1, out=levels)
        np.take(self._encode_lut, levels, out=codes)
        return cv2.add(codes, self._noise[index % NOISE_BANK], dtype=cv2.CV_8U)

    def encode(self, linear: np.ndarray, index: int) -> np.ndarray:
        """An 8-bit BGR frame of linear RGB light: sRGB, the camera noise of frame ``index``."""
        linear = np.clip(linear, 0.0, 1.0)
        linear *= ENCODE_LEVELS - 1
        linear += 0.5
        codes = np.take(self._encode_lut, linear[..., ::-1].astype(np.int32))  # RGB -> BGR
        codes += self._noise[index % NOISE_BANK]
        codes += 0.5
        return np.clip(codes, 0, 255).astype(np.uint8)

    def truth(self, t: float) -> dict[str, float]:
        c = self.conditions(t)
        row = {"sun_azimuth_deg": c["azimuth"], "sun_elevation_deg": c["elevation"],
               "sun_x": c["sun"][0], "sun_y": c["sun"][1], "sun_z": c["sun"][2]}
        for name in ("direct", "ambient"):
            for channel, value in zip("rgb", c[name] * c["exposure"], strict=True):
                row[f"{name}_{channel}"] = float(value)
        row.update(exposure=c["exposure"], cloud=c["cloud"])
        return {key: float(value) for key, value in row.items()}


def write_scene(scene: OutdoorScene, out: Path, with_albedo: bool = True) -> Path:
    """Meshes (PLY) and scene.toml in the issue's format; returns the scene file path."""
    (out / "meshes").mkdir(parents=True, exist_ok=True)
    cam = scene.camera
    k = cam.matrix
    lines = ["# written by fieldsense simulate outdoor", f"north_offset_deg = {scene.north_offset_deg!r}",
             "[camera]", f"width = {cam.width}", f"height = {cam.height}", f"fx = {float(k[0, 0])!r}",
             f"fy = {float(k[1, 1])!r}", f"cx = {float(k[0, 2])!r}", f"cy = {float(k[1, 2])!r}",
             f"distortion = {[float(v) for v in cam.distortion]}",
             f"position = {[float(v) for v in cam.position]}", f"look_at = {[float(v) for v in cam.target]}",
             f"up = {[float(v) for v in cam.up]}", 'response = "srgb"', "[site]",
             f"latitude = {scene.latitude!r}", f"longitude = {scene.longitude!r}",
             f"altitude_m = {scene.altitude_m!r}"]
    for name, mesh, diffuse, albedo in scene.layout:
        mesh.export(out / "meshes" / f"{name}.ply")
        lines += ["[[surfaces]]", f'name = "{name}"', f'mesh = "meshes/{name}.ply"',
                  f"diffuse = {'true' if diffuse else 'false'}"]
        if with_albedo:
            lines.append(f"albedo = {[float(v) for v in albedo]}")
    path = out / "scene.toml"
    path.write_text("\n".join(lines) + "\n", "utf-8")
    return path


def add_simulate_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, type=Path, help="folder to write")
    parser.add_argument("--scenario", default="outdoor", help="shipped scenario name or .toml path")
    parser.add_argument("--frames", type=int, default=24, help="number of frames")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--start", help="time of the first frame, ISO-8601 with offset "
                        "(default: the scenario's sequence_start)")
    parser.add_argument("--interval", type=float, help="seconds between frames (default: the scenario's)")
    parser.add_argument("--scale", type=float, default=1.0, help="image size factor (0.5: 320x240)")
    parser.add_argument("--no-albedo", action="store_true", help="leave albedos out of scene.toml "
                        "(to exercise calibration)")
    parser.add_argument("--renderer", choices=RENDERERS, default="fast", help="fast: the simulator's own "
                        "ray casting, three bounces; mitsuba: Mitsuba 3 path tracing (needs the bench extra)")


def write_sequence(out: Path, frames: int, seed: int = 0, *, scenario: str = "outdoor",
                   start: str | None = None, interval: float | None = None, scale: float = 1.0,
                   with_albedo: bool = True, renderer: str = "fast") -> OutdoorScene:
    """Write scene.toml, meshes, frames/*.png, manifest.csv (file,time) and truth.csv."""
    spec = load_scenario(scenario)
    start = start or str(spec.scene_params.get("sequence_start", "2026-06-21T08:00:00+02:00"))
    try:
        parse_time(start)
    except ValueError as exc:
        raise SimulatorError(f"--start: {exc}") from None
    scene = OutdoorScene(spec, seed, start=start, scale=scale, renderer=renderer)
    step = float(interval if interval is not None else spec.scene_params.get("frame_interval_s", 300.0))
    write_scene(scene, out, with_albedo)
    (out / "frames").mkdir(exist_ok=True)
    with (out / "manifest.csv").open("w", newline="") as m, (out / "truth.csv").open("w", newline="") as g:
        manifest, truth_writer = csv.writer(m), None
        manifest.writerow(["file", "time"])
        for index in range(frames):
            t = index * step
            name = f"frames/{index:06d}.png"
            if not cv2.imwrite(str(out / name), scene.render(t, index)):
                raise SimulatorError(f"cannot write {out / name}")
            stamp = datetime.fromtimestamp(scene.start_epoch + t, UTC).isoformat().replace("+00:00", "Z")
            manifest.writerow([name, stamp])
            truth = scene.truth(t)
            if truth_writer is None:
                truth_writer = csv.DictWriter(g, ["file", "time", *truth])
                truth_writer.writeheader()
            truth_writer.writerow({"file": name, "time": stamp, **{k: f"{v:.6g}" for k, v in truth.items()}})
    return scene


def simulate_main(args: argparse.Namespace) -> int:
    write_sequence(args.out, args.frames, args.seed, scenario=args.scenario, start=args.start,
                   interval=args.interval, scale=args.scale, with_albedo=not args.no_albedo,
                   renderer=args.renderer)
    print(f"wrote {args.frames} frames, scene.toml, manifest.csv and truth.csv to {args.out}")
    return 0
