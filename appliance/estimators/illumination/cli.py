"""Illumination from the scene itself (paper 01): offline estimation and albedo calibration.

    fieldsense illumination estimate --scene S --frames M [--calibration CAL] [--sun known|estimate]
        --out OUT.csv
    fieldsense illumination calibrate --scene S --frames M --out CAL [--known-light L.csv] [--exposures E.csv]
        [--per-pixel]
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import os
import sys
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from appliance.batch import BadInputs, positive_int
from appliance.errors import ConfigError, FieldsenseError, InputError
from appliance.estimators.illumination import albedo_map, calibrate
from appliance.estimators.illumination.files import write_atomically
from appliance.estimators.illumination.gauge import parse_gauge
from appliance.estimators.illumination.pipeline import Illumination
from appliance.estimators.illumination.scene import Response, load_scene
from appliance.estimators.illumination.selfcal import self_calibrate
from appliance.progress import Progress, Working
from drivers.frames import read_image, read_manifest

COLUMNS = ["file", "time", "mode", "sun_azimuth_deg", "sun_elevation_deg", "direct_r", "direct_g", "direct_b",
           "ambient_r", "ambient_g", "ambient_b", "rms_residual", "n_lit", "n_shadow", "status"]


DESCRIPTION = """\
Sun and sky light from a fixed camera whose scene geometry is known. `estimate` writes the
direct and ambient light of every frame of a manifest into a CSV; `calibrate` fits the
surfaces' albedos from frames under known light or from a time-lapse, for `estimate`.
Inputs: a scene.toml (geometry, camera, site) and a manifest CSV of file,time rows.

examples:
  fieldsense illumination calibrate --scene scene.toml --frames manifest.csv --out albedo.json
  fieldsense illumination estimate --scene scene.toml --frames manifest.csv \\
      --calibration albedo.json --out light.csv
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", metavar="ACTION")
    sub.required = True
    est = sub.add_parser("estimate", help="estimate the light of every frame of a manifest into a CSV")
    _common(est)
    est.add_argument("--calibration", type=Path, help="albedo calibration file (from calibrate)")
    est.add_argument("--sun", choices=("known", "estimate"), default="known",
                     help="known: sun from time and site; estimate: sun direction from the image")
    est.add_argument("--out", required=True, type=Path, help="CSV to write")
    est.set_defaults(run=estimate_main)
    cal = sub.add_parser("calibrate", help="albedos from frames (known light or a time-lapse)")
    _common(cal)
    cal.add_argument("--known-light", type=Path, help="CSV file,direct_r,direct_g,direct_b,ambient_r,"
                     "ambient_g,ambient_b: frames with known light (else self-calibrate from the time-lapse)")
    cal.add_argument("--exposures", type=Path, help="CSV file,exposure_s of an exposure series: also "
                     "recover the camera response (OpenCV CalibrateDebevec), written next to CAL")
    cal.add_argument("--rounds", type=int, default=8, help="self-calibration rounds at most (the "
                     "bounce terms, the scale and the no-change samples are refreshed between rounds; "
                     "they stop when the scale has settled)")
    cal.add_argument("--gauge", default=None, metavar="REFERENCE", help="what fixes the albedos' "
                     "common scale per channel, which the images hardly tell: grey[:MEAN] (grey world: "
                     "the surfaces' mean albedo, default 0.5), surface:NAME (that surface keeps the "
                     "scene file's albedo), known (the scene file's albedos keep their mean; the "
                     "default when it gives any), interreflection (the bounce light's best fit)")
    cal.add_argument("--bounce", choices=("fit", "gauge"), default="fit", help="with a grey-world "
                     "gauge: fit: the bounce light's strength from the images (written as bounce_gain; "
                     "the direct/ambient ratio does not follow the grey world's mean); gauge: the bounce "
                     "made for the gauged albedos")
    cal.add_argument("--per-pixel", action="store_true", help="also a per-pixel albedo map relative "
                     "to each surface's (surfaces that are not uniform), written next to CAL")
    cal.add_argument("--out", required=True, type=Path, help="calibration file to write (JSON)")
    cal.set_defaults(run=calibrate_main)


def _common(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scene", required=True, type=Path, help="scene.toml")
    parser.add_argument("--frames", required=True, type=Path,
                        help="manifest CSV file,time (or file,timestamp)")
    parser.add_argument("--samples", type=positive_int, default=300, help="sample pixels")
    parser.add_argument("--seed", type=int, default=0, help="sample selection seed")
    parser.add_argument("--no-interreflection", action="store_true", help="two-term model only")


def main(args: argparse.Namespace) -> int:
    return int(args.run(args) or 0)


def build(args: argparse.Namespace) -> Illumination:
    scene = load_scene(args.scene)
    albedos = texture = gain = None
    if getattr(args, "calibration", None):
        albedos = calibrate.load_calibration(args.calibration, scene)
        texture = calibrate.load_albedo_map(args.calibration, scene)
        gain = calibrate.load_bounce_gain(args.calibration)
    return Illumination(scene, albedos=albedos, samples=args.samples, seed=args.seed,
                        interreflection=not args.no_interreflection, albedo_map=texture, bounce_gain=gain)


def row_of(estimate: Any, illumination: Illumination, file: str, time_text: str) -> list[str]:
    az, el = illumination.angles(estimate.sun)
    values = [az, el, *estimate.direct, *estimate.ambient, estimate.rms_residual]
    return [file, time_text, estimate.mode, *(f"{v:.6g}" for v in values), str(estimate.n_lit),
            str(estimate.n_shadow), estimate.status]


def estimate_main(args: argparse.Namespace) -> int:
    illumination = build(args)
    manifest = read_manifest(args.frames)
    lines = [",".join(COLUMNS)]
    prior = None
    bad = BadInputs("frames")
    camera = illumination.scene.camera
    progress = Progress(len(manifest), "illumination estimate")
    for done, (image_path, time_text, epoch) in enumerate(manifest, start=1):
        progress.update(done - 1, Path(image_path).name)
        try:
            image = read_image(image_path)
            if image.shape[:2] != (camera.height, camera.width):
                raise InputError(f"{image.shape[1]}x{image.shape[0]}, the scene's camera is "
                                 f"{camera.width}x{camera.height}")
            estimate = illumination.estimate(image, epoch, args.sun, prior=prior)
        except (FieldsenseError, ValueError, cv2.error) as exc:
            bad.skip(str(image_path), exc)
            continue
        if args.sun == "estimate" and estimate.status == "ok":
            prior = estimate.sun
        relative = os.path.relpath(image_path, args.frames.parent)
        lines.append(_csv_line(row_of(estimate, illumination, relative, time_text)))
    progress.close()
    write_atomically(args.out, "\n".join(lines) + "\n")
    print(f"wrote {len(lines) - 1} estimates to {args.out} ({illumination.geometry.engine} ray "
          f"engine, {len(illumination.samples)} samples)")
    bad.check(len(manifest))
    return 0


def _csv_line(cells: list[str]) -> str:
    import io

    buffer = io.StringIO()
    csv.writer(buffer, lineterminator="").writerow(cells)
    return buffer.getvalue()


def _known_light(path: Path) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    table = {}
    try:
        rows = list(csv.DictReader(path.read_text("utf-8").splitlines()))
    except OSError as exc:
        raise ConfigError(f"cannot read: {exc.strerror}", str(path)) from exc
    for number, row in enumerate(rows, start=2):
        try:
            direct = np.array([float(row[f"direct_{c}"]) for c in "rgb"])
            ambient = np.array([float(row[f"ambient_{c}"]) for c in "rgb"])
            table[row["file"].strip()] = (direct, ambient)
        except (KeyError, TypeError, ValueError) as exc:
            raise ConfigError(f"line {number}: expected file,direct_r,direct_g,direct_b,ambient_r,"
                              f"ambient_g,ambient_b ({exc})", str(path)) from None
    return table


def calibrate_main(args: argparse.Namespace) -> int:
    with Working("illumination calibrate") as working:
        return _calibrate(args, working)


def _calibrate(args: argparse.Namespace, working: Working) -> int:
    working.stage = "loading the scene"
    scene = load_scene(args.scene)
    response_name = None
    if args.exposures:
        table = calibrate.camera_response(args.exposures)
        response_path = args.out.with_suffix(".response.csv")
        lines = ["code,r,g,b"] + [f"{i},{r:.6g},{g:.6g},{b:.6g}" for i, (r, g, b) in enumerate(table)]
        write_atomically(response_path, "\n".join(lines) + "\n")
        response_name = response_path.name
        camera = dataclasses.replace(scene.camera, response=Response(table, str(response_path)))
        scene = dataclasses.replace(scene, camera=camera)
    start = scene.albedos()
    unknown = np.isnan(start).any(axis=1) & np.array([s.diffuse for s in scene.surfaces])
    start[unknown] = calibrate.START_ALBEDO
    illumination = Illumination(scene, albedos=start, samples=args.samples, seed=args.seed,
                                interreflection=not args.no_interreflection)
    manifest = read_manifest(args.frames)
    working.stage = f"fitting albedos to {len(manifest)} frames"
    if args.known_light:
        light = _known_light(args.known_light)
        known: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
        for image_path, _, epoch in manifest:
            key = str(Path(image_path).relative_to(args.frames.parent))
            if key in light:
                known.append((read_image(image_path), illumination.sun_at(epoch)[0], *light[key]))
        if not known:
            raise ConfigError("no frame of the manifest is listed in the known-light file",
                              str(args.known_light))
        albedos, method, scale = calibrate.calibrate_known(illumination, known), "known_light", "absolute"
        sd, lights = None, np.array([[f[2], f[3]] for f in known])
        frames = [(f[0], f[1]) for f in known]
    else:
        frames = [(read_image(p), illumination.sun_at(epoch)[0]) for p, _, epoch in manifest]
        gauge = None if args.gauge is None else parse_gauge(args.gauge)
        result = self_calibrate(illumination, frames, args.rounds, gauge, args.bounce)
        albedos, sd, method, scale = result.albedos, result.albedo_sd, "self", result.scale_source
        lights = result.light
    map_name = None
    working.stage = "writing the calibration"
    if args.per_pixel:
        ratio = albedo_map.pixel_ratios(illumination, frames, albedos, lights)
        map_name = albedo_map.save_map(args.out, illumination, ratio)
    for i, surface in enumerate(scene.surfaces):
        if not surface.diffuse and scene.surfaces[i].albedo is None:
            albedos[i] = np.nan
    selfcal = None if args.known_light else result
    calibrate.save_calibration(args.out, scene, albedos, method, scale, len(frames), response_name, sd,
                               map_name, None if selfcal is None else selfcal.gauge.describe(),
                               () if selfcal is None else selfcal.warnings,
                               None if selfcal is None else selfcal.bounce_gain,
                               None if selfcal is None else selfcal.bounce_gain_sd)
    working.done()
    print(f"wrote {args.out}: {method} calibration from {len(frames)} frames (scale: {scale}"
          + ("" if selfcal is None else f", gauge: {selfcal.gauge.label()}") + ")")
    for warning in () if selfcal is None else selfcal.warnings:
        print(f"warning: {warning}", file=sys.stderr)
    if map_name is not None:
        print(f"  per-pixel albedo map: {map_name} ({len(ratio)} pixels, ratio median "
              f"{np.median(ratio):.3f}, 5-95 % {np.percentile(ratio, 5):.3f}-{np.percentile(ratio, 95):.3f})")
    if sd is not None:
        print(f"  {100 * result.changed:.1f} % of the frame samples failed the no-change test")
    for i, surface in enumerate(scene.surfaces):
        if surface.diffuse:
            spread = "" if sd is None else " (no samples: the start value, not calibrated)" \
                if np.isnan(sd[i]).any() else f" +- {np.round(sd[i], 3).tolist()}"
            print(f"  {surface.name}: albedo {np.round(albedos[i], 3).tolist()}{spread}")
    return 0
