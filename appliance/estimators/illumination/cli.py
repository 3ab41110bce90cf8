"""Illumination from the scene itself (paper 01): offline estimation and albedo calibration.

    fieldsense illumination estimate --scene S --frames M [--calibration CAL] [--sun known|estimate]
        --out OUT.csv
    fieldsense illumination calibrate --scene S --frames M --out CAL [--known-light L.csv] [--exposures E.csv]
"""

from __future__ import annotations

import argparse
import csv
import os
import tempfile
from pathlib import Path

import cv2

from appliance.batch import BadInputs, positive_int
from appliance.errors import FieldsenseError, InputError
from appliance.estimators.illumination.pipeline import Illumination
from appliance.estimators.illumination.scene import load_scene
from drivers.frames import read_image, read_manifest

COLUMNS = ["file", "time", "mode", "sun_azimuth_deg", "sun_elevation_deg", "direct_r", "direct_g", "direct_b",
           "ambient_r", "ambient_g", "ambient_b", "rms_residual", "n_lit", "n_shadow", "status"]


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
    cal.add_argument("--rounds", type=int, default=4, help="self-calibration rounds (the bounce "
                     "terms are refreshed between rounds)")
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


def write_atomically(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file in the same folder and a rename."""
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(handle, "w", encoding="utf-8", newline="") as stream:
            stream.write(text)
            stream.flush()
            os.fsync(stream.fileno())
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise


def build(args: argparse.Namespace) -> Illumination:
    from appliance.estimators.illumination.calibrate import load_calibration

    scene = load_scene(args.scene)
    albedos = None
    if getattr(args, "calibration", None):
        albedos = load_calibration(args.calibration, scene)
    return Illumination(scene, albedos=albedos, samples=args.samples, seed=args.seed,
                        interreflection=not args.no_interreflection)


def row_of(estimate, illumination: Illumination, file: str, time_text: str) -> list[str]:  # type: ignore[no-untyped-def]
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
    for image_path, time_text, epoch in manifest:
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


def calibrate_main(args: argparse.Namespace) -> int:
    from appliance.estimators.illumination.calibrate import run_calibration

    return run_calibration(args)
