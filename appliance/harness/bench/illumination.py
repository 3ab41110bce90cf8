"""Illumination figures on rendered outdoor sequences with ground truth (``fieldsense bench illumination``).

By default: rendered sequences, scored. They are rendered by Mitsuba 3 (``--renderer mitsuba``,
the default: physically based path tracing with full diffuse interreflection, none of the
estimator's model; needs the bench extra) or by the simulator's own fast renderer (``--renderer
fast``: its own ray casting and three bounces), written to ``--work`` as they go (scene.toml,
frames, manifest, truth) and reused by a later run with the same settings. For known and unknown
sun (unknown: three refined starts from a full hemisphere search on every frame, and tracking:
the previous frame's direction and the best search start refined, as the live estimator does
between full searches), and for the known-sun fit without the interreflection term (to show what
it buys): median and 95th-percentile error of the direct/ambient ratio per channel (%), of the
sun and sky chromaticity (distance in rg chromaticity), and of the sun direction (deg); and
estimates per second on this machine as a ratio to the paper's 10 per second.

``--clouds`` instead renders, for a few clear moments of the site's bench days, three Mitsuba
parts: the sky alone, the sun alone, and the sun with a cloud (a black square 25 m up) whose
shadow covers part of the view. Frames are made from them as the simulator makes its frames
(sRGB, camera noise): clear sun; thin cloud (direct x 0.3); sun hidden (direct x 0.02, a greyer,
brighter sky); and a cloud's shadow over part of the site. Reported: the status the known-sun
estimate gives each case, the direct/ambient ratio error where the status is ok or cloud_shadow,
and the self-calibration (all albedos unknown, from grey 0.5) on the site's bench sequences with
and without the clouded frames mixed in.

``--speed DIR`` instead runs known sun, unknown sun from a cold start and unknown sun tracking
each over all the frames of a sequence written by ``fieldsense simulate outdoor`` (or one kept in
``--work``), one mode after the other as the live estimator runs one (the default run interleaves
the modes per frame, so they evict each other's cached bounce terms), and reports estimates per
CPU second beside the wall rate, and the direction error.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import os
import tempfile
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from appliance.errors import DatasetError
from appliance.estimators.illumination.pipeline import Illumination
from appliance.estimators.illumination.scene import load_scene
from appliance.estimators.illumination.sun import angle_between_deg
from appliance.progress import show as show_progress
from drivers.frames import read_manifest

PAPER_RATE_HZ = 10.0
STARTS = ("2026-06-21T08:00:00+02:00", "2026-06-21T12:30:00+02:00", "2026-09-22T16:00:00+02:00")
SCORED_RATIO = 0.2  # frames whose true direct/ambient (green) is below this are scored for status only
HIDDEN_RATIO = 0.1  # ... and below this the estimator should say sun_hidden
RENDER_FORMAT = {"mitsuba": 1, "fast": 2}  # bump when a renderer changes: kept sequences are redone
RENDERED_BY = {"mitsuba": "Mitsuba 3 (path tracing, full diffuse interreflection)",
               "fast": "the simulator's fast renderer (own ray casting, three bounces)"}
# --clouds: the cloud, the cases (factors on the clear sun's direct and on the sky) and their status
CLOUD_HEIGHT_M = 25.0  # (at 60 m Mitsuba cast no shadow from the cloud for a low sun)
CLOUD_HALF_M = 30.0
CASES = {"clear": (1.0, 1.0), "thin_cloud": (0.3, 1.0), "sun_hidden": (0.02, 1.6), "cloud_shadow": (1.0, 1.0)}
EXPECTED = {"clear": ("ok",), "thin_cloud": ("ok",), "sun_hidden": ("sun_hidden",),
            "cloud_shadow": ("cloud_shadow",)}
PARTS_FORMAT = 4
MODES = ("known", "cold", "tracking", "tracking_last")  # --speed


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--frames", type=int, default=16, help="frames per sequence")
    parser.add_argument("--sequences", type=int, default=3, help=f"sequences (up to {len(STARTS)} starts)")
    parser.add_argument("--interval", type=float, default=300.0, help="seconds between frames")
    parser.add_argument("--scale", type=float, default=0.5, help="image size factor (1.0: 640x480)")
    parser.add_argument("--samples", type=int, default=300)
    parser.add_argument("--renderer", choices=("mitsuba", "fast"), default="mitsuba",
                        help="mitsuba: independent path-traced ground truth (bench extra); fast: the "
                        "simulator's own renderer (three bounces)")
    parser.add_argument("--scenario", default=None, help="outdoor (the built-in plaza) or a held-out "
                        "site: outdoor_courtyard, outdoor_street (simulator/scenarios); default outdoor, "
                        "with --clouds outdoor_courtyard")
    parser.add_argument("--no-ball-effect", action="store_true", help="skip the frames without the "
                        "moving ball (half the rendering) and the figure they give")
    parser.add_argument("--self-calibrate", action="store_true", help="also: every albedo unknown, "
                        "self-calibrated from all the frames (as illumination calibrate does), then "
                        "known sun")
    parser.add_argument("--gauge", default="grey", help="--self-calibrate: the reference that fixes "
                        "the albedos' common scale (grey[:MEAN], interreflection; as illumination "
                        "calibrate --gauge)")
    parser.add_argument("--bounce", choices=("fit", "gauge"), default="fit",
                        help="--self-calibrate: as illumination calibrate --bounce")
    parser.add_argument("--disturb", action="store_true", help="--self-calibrate: calibrate again "
                        "with a third of the frames disturbed (exposure x0.6 or x1.5, a cloud's shadow "
                        "over half the view) and report how far the albedos and the bounce gain move")
    parser.add_argument("--work", type=Path, help="folder to keep rendered sequences in and reuse "
                        "(default: a temporary folder, removed at the end; --clouds needs one)")
    what = parser.add_mutually_exclusive_group()
    what.add_argument("--clouds", action="store_true", help="score thin cloud, hidden sun and a "
                      "cloud's shadow on Mitsuba parts instead")
    what.add_argument("--speed", type=Path, metavar="DIR", help="run each mode on its own over the "
                      "sequence in DIR instead (written by fieldsense simulate outdoor, e.g. --scale "
                      "0.75 for 480x360, or kept in a --work folder)")
    parser.add_argument("--moments", type=int, default=3,
                        help="--clouds: clear moments rendered (one per bench day)")
    parser.add_argument("--no-calibration", action="store_true",
                        help="--clouds: skip the self-calibration part")
    parser.add_argument("--modes", default=",".join(MODES),
                        help=f"--speed: comma-separated of {', '.join(MODES)}")


def chromaticity(rgb: np.ndarray) -> np.ndarray:
    return np.asarray(rgb)[:2] / max(float(np.sum(rgb)), 1e-12)


def _score(estimate: Any, truth: dict[str, float]) -> dict[str, Any]:
    direct = np.array([truth[f"direct_{c}"] for c in "rgb"])
    ambient = np.array([truth[f"ambient_{c}"] for c in "rgb"])
    sun = np.array([truth[f"sun_{c}"] for c in "xyz"])
    with np.errstate(divide="ignore", invalid="ignore"):  # a fully clouded sun has a true ratio of 0
        error = 100 * np.abs((estimate.direct / estimate.ambient) / (direct / ambient) - 1)
    return {"ratio_pct": error, "true_ratio": direct[1] / ambient[1],
            "sun_chroma": float(np.linalg.norm(chromaticity(estimate.direct) - chromaticity(direct))),
            "sky_chroma": float(np.linalg.norm(chromaticity(estimate.ambient) - chromaticity(ambient))),
            "direction_deg": angle_between_deg(estimate.sun, sun), "status": estimate.status}


def render_sequence(index: int, args: argparse.Namespace, folder: Path) -> Path:
    """Render sequence ``index`` (frames with and without the moving ball, truth) into a folder, or
    reuse one rendered before with the same settings; returns the folder."""
    from simulator.outdoor import OutdoorScene, write_scene
    from simulator.scenario import load_scenario

    args.scenario = args.scenario or "outdoor"
    scenario = load_scenario(args.scenario)
    starts = scenario.scene_params.get("bench_starts", STARTS)
    start = starts[index % len(starts)]
    stamp = {"format": RENDER_FORMAT[args.renderer], "scenario": args.scenario, "renderer": args.renderer,
             "scale": args.scale, "start": start, "frames": args.frames, "interval": args.interval,
             "seed": index, "ball_effect": not args.no_ball_effect}
    out = folder / f"{Path(args.scenario).stem}-seq{index}-{args.renderer}-{args.scale:g}"
    if (out / "render.json").is_file() and json.loads((out / "render.json").read_text()) == stamp:
        return out
    scene = OutdoorScene(scenario, index, start=start, scale=args.scale, renderer=args.renderer)
    write_scene(scene, out)
    for sub in ("frames", "frames_noball"):
        (out / sub).mkdir(exist_ok=True)
    with (out / "truth.csv").open("w", newline="") as stream:
        writer = None
        for frame in range(args.frames):
            show_progress(f"rendering sequence {index + 1} ({args.renderer}): "
                          f"frame {frame + 1}/{args.frames}")
            t = frame * args.interval
            truth = scene.truth(t)
            name = f"{frame:06d}.png"
            if truth["sun_elevation_deg"] >= 2.0:
                cv2.imwrite(str(out / "frames" / name), scene.render(t, frame))
                if not args.no_ball_effect:
                    scene.ball = False
                    cv2.imwrite(str(out / "frames_noball" / name), scene.render(t, frame))
                    scene.ball = True
            if writer is None:
                writer = csv.DictWriter(stream, ["file", "time", *truth])
                writer.writeheader()
            writer.writerow({"file": f"frames/{name}", "time": f"{scene.start_epoch + t:.3f}",
                             **{k: repr(v) for k, v in truth.items()}})
    (out / "render.json").write_text(json.dumps(stamp))
    return out


def _sequence(index: int, args: argparse.Namespace, folder: Path) -> dict[str, list]:
    out = render_sequence(index, args, folder)
    loaded = load_scene(out / "scene.toml")
    runs = {"known": Illumination(loaded, samples=args.samples, seed=index),
            "known_no_bounce": Illumination(loaded, samples=args.samples, seed=index, interreflection=False)}
    runs["estimate"] = runs["estimate_tracking"] = runs["known"]
    # the peer: tracking from the last estimate as it is, not carried on to the frame's time
    runs["estimate_tracking_last"] = Illumination(loaded, samples=args.samples, seed=index)
    results: dict[str, list] = {name: [] for name in runs}
    results["ball_effect"] = []
    priors: dict[str, tuple[np.ndarray, float] | None] = {"estimate_tracking": None,
                                                          "estimate_tracking_last": None}
    rows = list(csv.DictReader((out / "truth.csv").open()))
    for frame, row in enumerate(rows):
        truth = {k: float(v) for k, v in row.items() if k != "file"}
        path = out / row["file"]
        if truth["sun_elevation_deg"] < 2.0 or not path.is_file():
            continue
        show_progress(f"estimating sequence {index + 1}: frame {frame + 1}/{len(rows)}")
        image, epoch = cv2.imread(str(path)), truth["time"]
        for name, illumination in runs.items():
            mode = "estimate" if name.startswith("estimate") else "known"
            tracking = name in priors
            prior = priors.get(name)
            start, cpu = time.perf_counter(), time.process_time()
            estimate = illumination.estimate(
                image, epoch, mode, prior=None if prior is None else prior[0], search=prior is None,
                prior_time=None if prior is None or name != "estimate_tracking" else prior[1])
            elapsed, cpu = time.perf_counter() - start, time.process_time() - cpu
            if tracking:  # a frame that is not ok sends the next one back to a full search
                priors[name] = (estimate.sun, epoch) if estimate.status == "ok" else None
            if name == "known" and not args.no_ball_effect:
                plain = cv2.imread(str(out / "frames_noball" / path.name))
                without = illumination.estimate(plain, epoch, mode)
                results["ball_effect"].append(_ball_effect(estimate, without))
            results[name].append({**_score(estimate, truth), "seconds": elapsed, "cpu_seconds": cpu})
    return results


def _self_calibrated(args: argparse.Namespace, folder: Path) -> tuple[dict[str, list], dict[str, Any]]:
    """Known- and unknown-sun scores with every albedo unknown: ``self_calibrate`` on the frames of
    all the sequences (albedos start at 0.5, as ``illumination calibrate`` starts them), then
    estimates; and the calibration's albedo errors against the truth."""
    from appliance.estimators.illumination.calibrate import START_ALBEDO
    from appliance.estimators.illumination.gauge import parse_gauge
    from appliance.estimators.illumination.selfcal import self_calibrate

    frames = []
    for index in range(min(args.sequences, len(STARTS))):
        out = render_sequence(index, args, folder)
        for row in csv.DictReader((out / "truth.csv").open()):
            truth = {k: float(v) for k, v in row.items() if k != "file"}
            if truth["sun_elevation_deg"] >= 2.0 and (out / row["file"]).is_file():
                frames.append((cv2.imread(str(out / row["file"])), truth))
    scene = load_scene(render_sequence(0, args, folder) / "scene.toml")
    diffuse = np.array([s.diffuse for s in scene.surfaces])
    start = np.where(diffuse[:, None], np.full((len(diffuse), 3), START_ALBEDO), np.nan)
    bare = dataclasses.replace(scene, surfaces=tuple(dataclasses.replace(s, albedo=None)
                                                     for s in scene.surfaces))
    illumination = Illumination(bare, albedos=start, samples=args.samples)
    show_progress("self-calibrating")
    lapse = [(image, illumination.sun_at(t["time"])[0]) for image, t in frames]
    cpu = time.process_time()
    result = self_calibrate(illumination, lapse, gauge=parse_gauge(args.gauge), bounce=args.bounce)
    cpu = time.process_time() - cpu
    illumination.set_albedos(result.albedos, result.bounce_gain)
    rows: dict[str, list] = {"known_self_calibrated": [], "estimate_self_calibrated": []}
    for n, (image, truth) in enumerate(frames):
        show_progress(f"estimating with the self-calibrated albedos: frame {n + 1}/{len(frames)}")
        for name, mode in (("known_self_calibrated", "known"), ("estimate_self_calibrated", "estimate")):
            start_s, cpu_s = time.perf_counter(), time.process_time()
            estimate = illumination.estimate(image, truth["time"], mode)
            rows[name].append({**_score(estimate, truth), "seconds": time.perf_counter() - start_s,
                               "cpu_seconds": time.process_time() - cpu_s})
    sampled = np.flatnonzero(result.samples > 0)
    moved = _disturbance(args, bare, start, frames, result, sampled) if args.disturb else None
    truth = scene.albedos()[sampled]
    error = 100 * (result.albedos[sampled] / truth - 1)
    calibration = {"frames": len(frames), "cpu_s": cpu, "scale_source": result.scale_source,
                   "gauge": result.gauge.describe(), **albedo_coverage(result, truth, sampled),
                   "changed_pct": 100 * result.changed,
                   "albedo_error_pct": {scene.surfaces[i].name: error[n].round(2).tolist()
                                        for n, i in enumerate(sampled)},
                   "albedo_sd_pct": {scene.surfaces[i].name:
                                     (100 * result.albedo_sd[i] / result.albedos[i]).round(2).tolist()
                                     for i in sampled}, "disturbed": moved}
    return rows, calibration


DISTURBANCES = (("exposure", 0.6), ("cloud_left", 0.3), ("exposure", 1.5), ("cloud_right", 0.3))


def disturb(image: np.ndarray, kind: str, factor: float) -> np.ndarray:
    """An sRGB frame with its exposure times ``factor`` or, over the left or right half of the
    view, its light times ``factor`` (a cloud's shadow where the sun dominates), in linear light."""
    code = image.astype(float) / 255.0
    linear = np.where(code <= 0.04045, code / 12.92, ((code + 0.055) / 1.055) ** 2.4)
    if kind == "exposure":
        linear = linear * factor
    else:
        half = slice(0, image.shape[1] // 2) if kind == "cloud_left" else slice(image.shape[1] // 2, None)
        linear[:, half] *= factor
    linear = np.clip(linear, 0.0, 1.0)
    encoded = np.where(linear <= 0.0031308, 12.92 * linear, 1.055 * linear ** (1 / 2.4) - 0.055)
    return np.round(encoded * 255.0).astype(np.uint8)


def _disturbance(args: argparse.Namespace, bare: Any, start: np.ndarray, frames: list,
                 clean: Any, sampled: np.ndarray) -> dict[str, Any]:
    """The self-calibration again with every third frame disturbed (``DISTURBANCES`` in turn):
    the albedos' and the bounce gain's change against the clean calibration (%)."""
    from appliance.estimators.illumination.gauge import parse_gauge
    from appliance.estimators.illumination.selfcal import self_calibrate

    illumination = Illumination(bare, albedos=start, samples=args.samples)
    lapse, changed = [], []
    for n, (image, truth) in enumerate(frames):
        if n % 3 == 1:
            kind, factor = DISTURBANCES[(n // 3) % len(DISTURBANCES)]
            image = disturb(image, kind, factor)
            changed.append(f"{n}:{kind} x{factor:g}")
        lapse.append((image, illumination.sun_at(truth["time"])[0]))
    show_progress("self-calibrating with disturbed frames")
    result = self_calibrate(illumination, lapse, gauge=parse_gauge(args.gauge), bounce=args.bounce)
    move = 100 * (result.albedos[sampled] / clean.albedos[sampled] - 1)
    return {"frames": changed, "albedo_change_pct_max": float(np.abs(move).max()),
            "albedo_change_pct": move.round(2).tolist(),
            "gain_change_pct": (100 * (result.bounce_gain / clean.bounce_gain - 1)).round(2).tolist(),
            "changed_pct": 100 * result.changed}


def albedo_coverage(result: Any, truth: np.ndarray, sampled: np.ndarray) -> dict[str, Any]:
    """The calibrated albedos against the truth after the calibration's gauge (the truth put on
    the same per-channel scale: its mean over the calibrated surfaces made the estimate's), and
    the share of surface-channels whose error lies within 1 and 2 reported sd."""
    estimate, sd = result.albedos[sampled], result.albedo_sd[sampled]
    gauged = truth * estimate.mean(axis=0) / truth.mean(axis=0)
    error = estimate - gauged
    z = np.abs(error) / np.maximum(sd, 1e-12)
    return {"gauged_error_pct": (100 * error / gauged).round(2).tolist(),
            "z": z.round(2).tolist(), "within_1sd": float(np.mean(z <= 1.0)),
            "within_2sd": float(np.mean(z <= 2.0)), "cells": int(z.size)}


def _ball_effect(with_ball: Any, without: Any) -> dict[str, Any]:
    """Relative change of the known-sun estimate when the moving ball (and its shadow) is removed."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return {"direct_pct": 100 * np.abs(with_ball.direct / without.direct - 1),
                "ambient_pct": 100 * np.abs(with_ball.ambient / without.ambient - 1),
                "ok": with_ball.status == without.status == "ok"}


def _ball_summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    rows = [r for r in rows if r["ok"]]
    if not rows:
        return {"frames": 0}
    direct = np.concatenate([r["direct_pct"] for r in rows])
    ambient = np.concatenate([r["ambient_pct"] for r in rows])
    return {"frames": len(rows),
            "direct_median_pct": float(np.median(direct)), "direct_p95_pct": float(np.percentile(direct, 95)),
            "ambient_median_pct": float(np.median(ambient)),
            "ambient_p95_pct": float(np.percentile(ambient, 95))}


def _summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    sunny = [r for r in rows if r["true_ratio"] >= SCORED_RATIO]
    scored = [r for r in sunny if r["status"] == "ok"]
    hidden = [r for r in rows if r["true_ratio"] < HIDDEN_RATIO]
    out: dict[str, Any] = {"frames": len(rows), "scored": len(scored),
                           "sunny_not_ok": len(sunny) - len(scored),
                           "hidden_frames": len(hidden),
                           "hidden_flagged": sum(r["status"] == "sun_hidden" for r in hidden)}
    if scored:
        ratio = np.array([r["ratio_pct"] for r in scored])
        for i, channel in enumerate("rgb"):
            out[f"ratio_{channel}_median_pct"] = float(np.median(ratio[:, i]))
            out[f"ratio_{channel}_p95_pct"] = float(np.percentile(ratio[:, i], 95))
        out["ratio_median_pct"] = float(np.median(ratio))  # over the frames and channels together
        out["ratio_p95_pct"] = float(np.percentile(ratio, 95))
        for key in ("sun_chroma", "sky_chroma", "direction_deg"):
            values = np.array([r[key] for r in scored])
            out[f"{key}_median"] = float(np.median(values))
            out[f"{key}_p95"] = float(np.percentile(values, 95))
    seconds = np.array([r["seconds"] for r in rows])
    out["estimates_per_s"] = float(1.0 / np.median(seconds)) if len(seconds) else 0.0
    out["ratio_to_paper"] = out["estimates_per_s"] / PAPER_RATE_HZ
    cpu = np.array([r["cpu_seconds"] for r in rows])
    out["estimates_per_cpu_s"] = float(1.0 / max(np.median(cpu), 1e-9)) if len(cpu) else 0.0
    return out


def _pct(value: float) -> str:
    return f"{value:.2f}" if value < 1000 else ">1000"


def run(args: argparse.Namespace) -> dict[str, Any]:
    if args.speed is not None:
        return speed(args)
    args.scenario = args.scenario or ("outdoor_courtyard" if args.clouds else "outdoor")
    if args.clouds:
        return clouds(args)
    combined: dict[str, list] = {}
    with tempfile.TemporaryDirectory(prefix="fieldsense-illum-") as temporary:
        folder = args.work or Path(temporary)
        for index in range(min(args.sequences, len(STARTS))):
            for name, rows in _sequence(index, args, folder).items():
                combined.setdefault(name, []).extend(rows)
        calibration = None
        if args.self_calibrate:
            calibrated, calibration = _self_calibrated(args, folder)
            combined.update(calibrated)
    show_progress("")
    ball = _ball_summary(combined.pop("ball_effect"))
    figures = {name: _summary(rows) for name, rows in combined.items()}
    load = os.getloadavg()[0]
    report = [f"machine: {os.cpu_count()} cores, load average {load:.1f} at the end; "
              f"scenario {args.scenario}, {min(args.sequences, len(STARTS))} rendered sequences x "
              f"{args.frames} frames, {args.interval:g} s apart, image scale {args.scale:g}, "
              f"{args.samples} samples; frames rendered by {RENDERED_BY[args.renderer]}, sRGB, noise, "
              f"exposure steps, clouds, sky colour drift and a moving ball"]
    for name, f in figures.items():
        report.append(f"{name}: {f['scored']} of {f['frames']} frames scored (true direct/ambient >= "
                      f"{SCORED_RATIO:g} and status ok; {f['sunny_not_ok']} such frames not ok); sun hidden "
                      f"(true ratio < {HIDDEN_RATIO:g}) in {f['hidden_frames']}, flagged sun_hidden in "
                      f"{f['hidden_flagged']}")
        if f["scored"]:
            ratio = ", ".join(f"{c} {_pct(f[f'ratio_{c}_median_pct'])}/{_pct(f[f'ratio_{c}_p95_pct'])}"
                              for c in "rgb")
            report.append(f"  direct/ambient ratio error % median/p95: {ratio}; all channels "
                          f"{_pct(f['ratio_median_pct'])}/{_pct(f['ratio_p95_pct'])}")
            report.append(f"  sun chromaticity error median/p95: {f['sun_chroma_median']:.4f}/"
                          f"{f['sun_chroma_p95']:.4f}; sky: {f['sky_chroma_median']:.4f}/"
                          f"{f['sky_chroma_p95']:.4f}")
            report.append(f"  sun direction error deg median/p95: {f['direction_deg_median']:.3f}/"
                          f"{f['direction_deg_p95']:.3f}")
        report.append(f"  {f['estimates_per_s']:.1f} estimates/s (median wall time) = "
                      f"{f['ratio_to_paper']:.2f} x the paper's 10/s; "
                      f"{f['estimates_per_cpu_s']:.1f} per CPU second")
    if ball["frames"]:
        report.append(f"moving ball (and its shadow) removed, known sun, {ball['frames']} frames: direct "
                      f"changes {ball['direct_median_pct']:.2f}/{ball['direct_p95_pct']:.2f} % (median/p95 "
                      f"over frames and channels), ambient {ball['ambient_median_pct']:.2f}/"
                      f"{ball['ambient_p95_pct']:.2f} %")
    if calibration:
        worst = max(abs(v) for e in calibration["albedo_error_pct"].values() for v in e)
        report.append(f"self-calibration from {calibration['frames']} frames "
                      f"({calibration['cpu_s']:.1f} CPU s, "
                      f"scale: {calibration['scale_source']}, {calibration['changed_pct']:.1f} % of frame "
                      f"samples out by the no-change test): albedo error % per surface "
                      f"{calibration['albedo_error_pct']} (largest {worst:.2f} %); reported sd % "
                      f"{calibration['albedo_sd_pct']}")
        report.append(f"  after the gauge ({calibration['gauge']}): albedo error % "
                      f"{calibration['gauged_error_pct']}; within 1 sd {calibration['within_1sd']:.2f}, "
                      f"2 sd {calibration['within_2sd']:.2f} of {calibration['cells']} surface-channels")
        if calibration["disturbed"]:
            moved = calibration["disturbed"]
            report.append(f"  frames disturbed {moved['frames']}: albedos move "
                          f"{moved['albedo_change_pct']} % "
                          f"(largest {moved['albedo_change_pct_max']:.2f} %), bounce gain "
                          f"{moved['gain_change_pct']} %, {moved['changed_pct']:.1f} % of frame samples "
                          f"out by the no-change test")
    return {**figures, "ball_effect": ball, "self_calibration": calibration, "report": report}


# ---- clouds (--clouds)

def _parts(scenario_name: str, moment: int, args: argparse.Namespace) -> tuple[Path, dict[str, Any]]:
    """Render (or reuse) the sky, sun and clouded-sun parts of one moment; returns (folder, info)."""
    from simulator.outdoor import OutdoorScene, write_scene
    from simulator.scenario import load_scenario

    scenario = load_scenario(scenario_name)
    starts = scenario.scene_params.get("bench_starts", STARTS)
    start = starts[moment % len(starts)]
    out = args.work / f"{Path(scenario_name).stem}-clouds{moment}-{args.scale:g}"
    stamp = {"format": PARTS_FORMAT, "scenario": scenario_name, "start": start, "scale": args.scale,
             "cloud_height_m": CLOUD_HEIGHT_M, "cloud_half_m": CLOUD_HALF_M,
             "placement": "half the sunlit samples"}
    if (out / "parts.json").is_file() and json.loads((out / "parts.json").read_text()).get("stamp") == stamp:
        return out, json.loads((out / "parts.json").read_text())
    scene = OutdoorScene(scenario, 50 + moment, start=start, scale=args.scale, renderer="mitsuba")
    scene.ball = False
    write_scene(scene, out)
    scene.prepare()
    c = scene.conditions(0.0)
    sun = c["sun"]
    centre = _cloud_centre(Illumination(load_scene(out / "scene.toml")), sun,
                           np.subtract(scene.site.camera_position, scene.site.camera_target))
    show_progress(f"rendering cloud moment {moment + 1}: sky")
    sky = scene._mitsuba.sky_part(None, 7 * moment + 1)
    show_progress(f"rendering cloud moment {moment + 1}: sun")
    clear = scene._mitsuba.sun_part(sun, None, 7 * moment + 2)
    show_progress(f"rendering cloud moment {moment + 1}: clouded sun")
    clouded = scene._mitsuba.sun_part(sun, None, 7 * moment + 2, ((centre, CLOUD_HALF_M),))
    np.savez_compressed(out / "parts.npz", sky=sky, clear=clear, clouded=clouded)
    clear_direct = c["direct"] / max(c["cloud"], 1e-3)  # the conditions' sun without its cloud
    info = {"stamp": stamp, "time": scene.start_epoch, "sun": sun.tolist(),
            "direct": clear_direct.tolist(), "ambient": c["ambient"].tolist(),
            "overcast": (np.mean(c["ambient"]) * np.ones(3)).tolist()}
    (out / "parts.json").write_text(json.dumps(info))
    return out, info


def _cloud_centre(illumination: Illumination, sun: np.ndarray, view: np.ndarray) -> np.ndarray:
    """Where the cloud goes so that its shadow covers half of the sunlit sample points seen: their
    points carried up the sun's ray to the cloud's height, and the cloud's edge through their
    median across the view (the right half, as the camera sees it, in shadow)."""
    samples = illumination.samples
    lit = illumination.geometry.sun_visible(samples.points, samples.normals, sun)
    points = samples.points[lit]
    up = points + sun * ((CLOUD_HEIGHT_M - points[:, 2]) / sun[2])[:, None]
    right = np.cross([0.0, 0.0, 1.0], view)
    right /= max(float(np.linalg.norm(right)), 1e-9)
    middle = np.median(up, axis=0)
    middle += right * (np.median(up @ right) - middle @ right)
    return middle + right * CLOUD_HALF_M


def _cloud_frames(folder: Path, info: dict[str, Any], scenario_name: str, moment: int
            ) -> list[tuple[str, Any, dict]]:
    """(case, BGR frame, truth) for each case of one moment."""
    from simulator.outdoor import OutdoorScene
    from simulator.scenario import load_scenario

    parts = np.load(folder / "parts.npz")
    encoder = OutdoorScene(load_scenario(scenario_name), 50 + moment, scale=json.loads(
        (folder / "parts.json").read_text())["stamp"]["scale"])
    direct, ambient = np.array(info["direct"]), np.array(info["ambient"])
    out = []
    for n, (case, (sun_factor, sky_factor)) in enumerate(CASES.items()):
        d = direct * sun_factor
        a = ambient if sky_factor == 1.0 else sky_factor * np.array(info["overcast"])
        sun_part = parts["clouded"] if case == "cloud_shadow" else parts["clear"]
        image = encoder.encode(sun_part * d + parts["sky"] * a, n)
        truth = {"time": info["time"], **{f"sun_{c}": v for c, v in zip("xyz", info["sun"], strict=True)},
                 **{f"direct_{c}": v for c, v in zip("rgb", d, strict=True)},
                 **{f"ambient_{c}": v for c, v in zip("rgb", a, strict=True)}}
        out.append((case, image, truth))
    return out


def _calibration(args: argparse.Namespace, clouded: list[tuple[np.ndarray, dict]]) -> dict[str, Any]:
    """Self-calibration on the bench sequences with and without the clouded frames mixed in."""
    from appliance.estimators.illumination.selfcal import self_calibrate

    seq_args = argparse.Namespace(scenario=args.scenario, renderer="mitsuba", scale=args.scale, frames=6,
                                  interval=300.0, no_ball_effect=True)
    frames = []
    for index in range(3):
        out = render_sequence(index, seq_args, args.work)
        for row in csv.DictReader((out / "truth.csv").open()):
            truth = {k: float(v) for k, v in row.items() if k != "file"}
            if truth["sun_elevation_deg"] >= 2.0 and (out / row["file"]).is_file():
                frames.append((cv2.imread(str(out / row["file"])), truth))
    scene = load_scene(render_sequence(0, seq_args, args.work) / "scene.toml")
    diffuse = np.array([s.diffuse for s in scene.surfaces])
    start = np.where(diffuse[:, None], np.full((len(diffuse), 3), 0.5), np.nan)
    bare = dataclasses.replace(scene, surfaces=tuple(dataclasses.replace(s, albedo=None)
                                                     for s in scene.surfaces))
    results = {}
    for label, extra in (("clear sequences", []), ("with clouded frames", clouded)):
        show_progress(f"self-calibrating ({label})")
        illumination = Illumination(bare, albedos=start.copy(), samples=args.samples)
        lapse = [(image, illumination.sun_at(t["time"])[0]) for image, t in frames + extra]
        result = self_calibrate(illumination, lapse)
        illumination.set_albedos(result.albedos, result.bounce_gain)
        sampled = np.flatnonzero(result.samples > 0)  # the error after the calibration's gauge
        error = np.abs(albedo_coverage(result, scene.albedos()[sampled], sampled)["gauged_error_pct"])
        scores = [_score(illumination.estimate(image, t["time"], "known"), t) for image, t in frames]
        scored = np.array([s["ratio_pct"] for s in scores if s["true_ratio"] >= SCORED_RATIO
                           and s["status"] == "ok"])
        results[label] = {"frames": len(lapse), "albedo_error_max_pct": float(error.max()),
                          "albedo_error_median_pct": float(np.median(error)),
                          "ratio_median_pct": np.median(scored, axis=0).round(2).tolist(),
                          "ratio_p95_pct": np.percentile(scored, 95, axis=0).round(2).tolist(),
                          "changed_pct": 100 * result.changed}
    return results


def clouds(args: argparse.Namespace) -> dict[str, Any]:
    """Statuses and ratio errors of the cloud cases, and self-calibration with clouded frames."""
    if args.work is None:
        raise DatasetError("bench illumination --clouds: --work DIR is needed "
                           "(the Mitsuba parts are kept there)")
    args.work.mkdir(parents=True, exist_ok=True)
    cases: dict[str, list] = {case: [] for case in CASES}
    clouded_frames = []
    illumination = None
    for moment in range(args.moments):
        folder, info = _parts(args.scenario, moment, args)
        if illumination is None:
            illumination = Illumination(load_scene(folder / "scene.toml"), samples=args.samples)
        for case, image, truth in _cloud_frames(folder, info, args.scenario, moment):
            show_progress(f"estimating cloud moment {moment + 1}: {case}")
            estimate = illumination.estimate(image, truth["time"], "known")
            score = _score(estimate, truth)
            cases[case].append(score)
            if case in ("cloud_shadow", "sun_hidden"):
                clouded_frames.append((image, truth))
    show_progress("")
    report = [f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}; scenario "
              f"{args.scenario}, {args.moments} moments rendered by Mitsuba 3 (sky, sun, sun under a "
              f"{2 * CLOUD_HALF_M:g} m cloud {CLOUD_HEIGHT_M:g} m up), image scale {args.scale:g}"]
    figures: dict[str, Any] = {}
    for case, rows in cases.items():
        statuses = [r["status"] for r in rows]
        right = sum(s in EXPECTED[case] for s in statuses)
        scored = [r["ratio_pct"] for r in rows if r["status"] in ("ok", "cloud_shadow")
                  and r["true_ratio"] >= SCORED_RATIO]
        figures[case] = {"statuses": statuses, "expected": right, "frames": len(rows),
                         "ratio_pct": [np.round(s, 2).tolist() for s in scored]}
        ratio = f"; ratio error % R/G/B per frame {figures[case]['ratio_pct']}" if scored else ""
        report.append(f"{case}: status {statuses} ({right} of {len(rows)} as expected: "
                      f"{'/'.join(EXPECTED[case])}){ratio}")
    if not args.no_calibration:
        calibration = _calibration(args, clouded_frames)
        figures["self_calibration"] = calibration
        for label, c in calibration.items():
            report.append(f"self-calibration, {label} ({c['frames']} frames, {c['changed_pct']:.1f} % of "
                          f"frame samples out by the no-change test): albedo error after the gauge "
                          f"median/max {c['albedo_error_median_pct']:.2f}/{c['albedo_error_max_pct']:.2f} %; "
                          f"known-sun ratio error on the clear sequences median {c['ratio_median_pct']}, p95 "
                          f"{c['ratio_p95_pct']} %")
    return {**figures, "report": report}


# ---- one mode at a time (--speed)

def _speed_frames(folder: Path) -> list[tuple[np.ndarray, float, np.ndarray]]:
    """(image, epoch, true sun) per frame: the manifest's files and times, or (a sequence the
    illumination bench rendered) truth.csv's ``file`` and epoch ``time``."""
    truth = list(csv.DictReader((folder / "truth.csv").open()))
    if (folder / "manifest.csv").is_file():
        listed = [(path, epoch) for path, _, epoch in read_manifest(folder / "manifest.csv")]
    else:
        listed = [(folder / row["file"], float(row["time"])) for row in truth]
    return [(cv2.imread(str(path)), epoch, np.array([float(row[f"sun_{c}"]) for c in "xyz"]))
            for (path, epoch), row in zip(listed, truth, strict=True) if Path(path).is_file()]


def _mode(illumination: Illumination, frames: list, mode: str) -> dict[str, Any]:
    """``tracking``: the last estimate carried on to the frame's time (``Illumination.predict``)
    as the prior; ``tracking_last``: the last estimate as it is (the peer)."""
    predict = mode == "tracking"
    cpu, wall, error = [], [], []
    prior, prior_time = None, None
    for n, (image, epoch, sun) in enumerate(frames):
        show_progress(f"{mode}: frame {n + 1}/{len(frames)}")
        start_cpu, start_wall = time.process_time(), time.perf_counter()
        if mode == "known":
            estimate = illumination.estimate(image, epoch, "known")
        elif mode == "cold":
            estimate = illumination.estimate(image, epoch, "estimate")
        else:
            estimate = illumination.estimate(image, epoch, "estimate", prior=prior, search=prior is None,
                                             prior_time=prior_time if predict else None)
        cpu.append(time.process_time() - start_cpu)
        wall.append(time.perf_counter() - start_wall)
        prior, prior_time = (estimate.sun, epoch) if estimate.status == "ok" else (None, None)
        error.append(angle_between_deg(estimate.sun, sun))
    cpu_a, wall_a = np.array(cpu[1:]), np.array(wall[1:])
    return {"per_cpu_s_median": float(1 / np.median(cpu_a)),
            "per_cpu_s_mean": float(len(cpu_a) / cpu_a.sum()),
            "per_wall_s_median": float(1 / np.median(wall_a)),
            "direction_median_deg": float(np.median(error)),
            "direction_p95_deg": float(np.percentile(error, 95))}


def speed(args: argparse.Namespace) -> dict[str, Any]:
    """Estimates per CPU second and direction error of each mode, one mode at a time."""
    scene = load_scene(args.speed / "scene.toml")
    illumination = Illumination(scene, samples=args.samples)
    frames = _speed_frames(args.speed)
    illumination.estimate(frames[0][0], frames[0][1], "known")  # warm the caches once
    modes = [m.strip() for m in args.modes.split(",") if m.strip()]
    unknown = sorted(set(modes) - set(MODES))
    if unknown:
        raise DatasetError(f"--modes: unknown {', '.join(unknown)} (choose from {', '.join(MODES)})")
    figures = {mode: _mode(illumination, frames, mode) for mode in modes}
    show_progress("")
    height, width = frames[0][0].shape[:2]
    report = [f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}; {len(frames)} frames "
              f"{width}x{height} from {args.speed}, {args.samples} samples, one mode at a time"]
    for mode, f in figures.items():
        report.append(f"{mode}: {f['per_cpu_s_median']:.1f} per CPU s (median; mean "
                      f"{f['per_cpu_s_mean']:.1f}), "
                      f"wall {f['per_wall_s_median']:.1f}/s; direction error median/p95 "
                      f"{f['direction_median_deg']:.2f}/{f['direction_p95_deg']:.2f} deg")
    return {**figures, "report": report}
