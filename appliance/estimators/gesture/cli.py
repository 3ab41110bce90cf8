"""Gesture models offline: train from labelled recordings, recognise, show the primitives.

    fieldsense gesture train DATA_DIR --out MODEL.json [--primitives N] [--recogniser exemplars|mahalanobis]
    fieldsense gesture recognize --model MODEL.json FILE.csv ...
    fieldsense gesture primitives --model MODEL.json
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

import numpy as np

from appliance.batch import BadInputs
from appliance.commands.dialect import add_format, output_format, print_json
from appliance.errors import InputError
from appliance.estimators.gesture.angles import FEATURE_NAMES, frame_from_axes
from appliance.estimators.gesture.exemplars import CONTRASTS, SETTINGS_GRID, TANGENTS, ExemplarSettings
from appliance.estimators.gesture.model import (
    COMPARE_AT,
    FEATURES,
    FLOORS_DEG,
    GestureModel,
    ModelParams,
    train_trials,
)
from appliance.estimators.gesture.primitives import DENSITY_MODES, select_primitives
from appliance.estimators.gesture.trials import parse_stations, read_folder, read_trial
from appliance.progress import Working

RECOGNISERS = ("exemplars", "mahalanobis")
EXEMPLAR_DEFAULTS = ExemplarSettings()


DESCRIPTION = """\
Arm gesture models from magnetic-tracker recordings. `train` builds a model from a folder
of labelled recordings (DATA_DIR/<label>/<name>.csv), choosing its settings by
leave-one-person-out; `recognize` prints each gesture found in recordings; `primitives`
shows the movement primitives a model chose and their reconstruction errors.

examples:
  fieldsense gesture train sim-gestures --out model.json
  fieldsense gesture recognize --model model.json session1.csv
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="gesture_command", metavar="ACTION")
    sub.required = True
    train = sub.add_parser("train", help="train a model from DATA_DIR/<label>/<name>.csv")
    train.add_argument("data_dir")
    train.add_argument("--out", required=True, help="model file to write (JSON)")
    train.add_argument("--recogniser", choices=RECOGNISERS, default="exemplars",
                       help="exemplars: nearest training gesture by DTW decides, the primitives explain "
                            "(model version 4, default); mahalanobis: the class statistics decide "
                            "(version 2)")
    train.add_argument("--velocity", default=f"{EXEMPLAR_DEFAULTS.velocity:g}",
                       help="exemplars: weight of the velocity against the positions, or auto "
                            "(1, 2, 4 by leave-one-person-out; default %(default)s)")
    train.add_argument("--window", default=str(EXEMPLAR_DEFAULTS.window),
                       help="exemplars: DTW band in samples, or auto (5, 10 by leave-one-person-out; "
                            "default %(default)s)")
    train.add_argument("--false-reject", type=float, default=EXEMPLAR_DEFAULTS.false_reject,
                       metavar="RATE",
                       help="exemplars: target share of known gestures of new people answered unknown; "
                            "the threshold is the split-conformal quantile of left-out persons' scores "
                            f"(default {EXEMPLAR_DEFAULTS.false_reject:g}; higher rejects more novel "
                            "and more known gestures)")
    train.add_argument("--angles", type=float, default=EXEMPLAR_DEFAULTS.angles,
                       help="exemplars: weight of the arm-angle trajectories against the positions "
                            f"(default {EXEMPLAR_DEFAULTS.angles:g}; 0: positions only, as version 3)")
    train.add_argument("--posture", type=float, default=EXEMPLAR_DEFAULTS.posture,
                       help="exemplars: weight of the arm angles as measured (where the arm works) in the "
                            f"decision (default {EXEMPLAR_DEFAULTS.posture:g}; 0: the shape alone)")
    train.add_argument("--tangent", default=f"{EXEMPLAR_DEFAULTS.tangent:g}",
                       help="exemplars: weight of the direction of travel in the unknown score, or auto "
                            f"({', '.join(f'{t:g}' for t in TANGENTS)} by left-out open-set rejection, "
                            "with --contrast auto together; 0: the shape alone; default %(default)s)")
    train.add_argument("--contrast", default=f"{EXEMPLAR_DEFAULTS.contrast:g}",
                       help="exemplars: exponent of the nearest over the third class distance in the "
                            f"unknown score, or auto ({', '.join(f'{c:g}' for c in CONTRASTS)}); "
                            "default %(default)s")
    train.add_argument("--nearest", type=int, default=EXEMPLAR_DEFAULTS.nearest,
                       help="exemplars: a class's distance is the mean over this many of its closest "
                            f"training gestures (default {EXEMPLAR_DEFAULTS.nearest})")
    train.add_argument("--primitives", type=int, default=6, help="primitives per class (default 6)")
    train.add_argument("--samples", type=int, default=50, help="points on the t grid (default 50)")
    train.add_argument("--density", choices=DENSITY_MODES, default="inverse",
                       help="density weighting of the criterion (default inverse)")
    train.add_argument("--optimise", action="store_true", help="local position optimisation (6.1)")
    train.add_argument("--features", choices=("auto", *FEATURES), default="auto",
                       help="arm angles, shoulder-relative elbow+wrist positions (%% of arm length), or "
                            "both; auto: chosen by leave-one-person-out over file-name prefixes (default; "
                            "with exemplars, where these settings only shape the primitives: both)")
    train.add_argument("--shrink", default="auto",
                       help="weight (0-1) of the covariance pooled over classes, or auto (0.1, 0.3, 0.6 "
                            "by leave-one-person-out; default)")
    train.add_argument("--floor-deg", default="1",
                       help="added to each variance (deg or %% of arm length; default 1), or auto "
                            f"(one of {FLOORS_DEG} by leave-one-person-out)")
    train.add_argument("--no-align", action="store_true",
                       help="linear time as in the paper instead of DTW alignment to the class means")
    train.add_argument("--reject-quantile", type=float, default=0.99,
                       help="unknown beyond this quantile of left-out persons' distances to their own "
                            "class (default 0.99; lower rejects more novel and more known gestures)")
    train.add_argument("--at", choices=COMPARE_AT, default="all",
                       help="compare at every t sample (default) or only at the primitives")
    train.add_argument("--stations", default="torso=1,shoulder=2,elbow=3,wrist=4",
                       help="which station is which body part")
    train.add_argument("--frame", default="x,y,z",
                       help="body forward,side,down in tracker axes when there is no torso orientation")
    recognize = sub.add_parser("recognize", help="print file,start_s,end_s,label,confidence per gesture")
    recognize.add_argument("--model", required=True)
    recognize.add_argument("--stations", default=None, help="station mapping (default: the model's)")
    recognize.add_argument("files", nargs="+")
    add_format(recognize, ("csv", "json"), default="csv",
               help_text="csv: one line a gesture as it is found (default); json: a list of them")
    primitives = sub.add_parser("primitives", help="the chosen primitives and reconstruction errors")
    primitives.add_argument("--model", required=True)
    primitives.add_argument("--curves", type=int, default=0, metavar="N",
                            help="also print the paper's figure 6 for 1..N primitives: reconstruction "
                                 "error without/with density, without/with optimisation")


def main(args: argparse.Namespace) -> int:
    return {"train": _train, "recognize": _recognize, "primitives": _primitives}[args.gesture_command](args)


def _stations(text: str) -> dict[str, int]:
    try:
        return parse_stations(text)
    except ValueError as exc:
        raise InputError(f"--stations: {exc}") from exc


def _train(args: argparse.Namespace) -> int:
    if not 1 <= args.primitives <= args.samples - 2:
        raise InputError(f"--primitives must be 1 ... {args.samples - 2}")
    try:
        frame_from_axes(args.frame)
    except ValueError as exc:
        raise InputError(f"--frame: {exc}") from exc
    stations = _stations(args.stations)
    grid = _mahalanobis_grid(args)
    exemplars, exemplar_grid, tangents, contrasts = _exemplar_settings(args)
    params = ModelParams(samples=args.samples, primitives=args.primitives, density=args.density,
                         optimise=args.optimise, frame=args.frame, stations=args.stations,
                         align=not args.no_align, at=args.at,
                         reject_quantile=_number("--reject-quantile", str(args.reject_quantile), 0.5, 1.0),
                         **grid[0])
    with Working("gesture train") as working:
        working.stage = "reading the recordings"
        trials = read_folder(args.data_dir, stations)
        working.stage = f"training on {sum(map(len, trials.values()))} recordings of {len(trials)} classes"
        model = train_trials(trials, params, auto=len(grid) > 1, grid=grid, exemplars=exemplars,
                             exemplar_grid=exemplar_grid, exemplar_tangents=tangents,
                             exemplar_contrasts=contrasts)
    model.save(args.out)
    counts = ", ".join(f"{c.label} {c.count}" for c in model.classes)
    p = model.params
    decides = ""
    if (e := model.exemplars) is not None:
        decides = (f"; decided by exemplars: velocity {e.settings.velocity:g}, window {e.settings.window}, "
                   f"angles {e.settings.angles:g}, posture {e.settings.posture:g}, "
                   f"nearest {e.settings.nearest}, "
                   f"tangent {e.settings.tangent:g}, contrast {e.settings.contrast:g}, "
                   f"threshold {e.threshold:.3f} (false_reject {e.settings.false_reject:g}, "
                   f"{_calibrated(e)}), "
                   f"temperature {e.temperature:.3g}")
    print(f"trained {len(model.classes)} classes ({counts}), features {p.features}, shrink {p.shrink:g}, "
          f"floor {p.floor_deg:g}, align {p.align}, at {p.at}, temperature {p.temperature:.3g}{decides} "
          f"-> {args.out}", file=sys.stderr)
    return 0


def _calibrated(exemplars) -> str:
    c = exemplars.calibration
    if not c:
        return "uncalibrated"
    body = (f", with body motion (novelty / {c.novelty_scale:.3g}, body / {c.body_scale:.3g})"
            if c.body_scale is not None else "")
    return f"conformal over {len(c.scores)} left-out scores of {c.persons} persons{body}"


def _mahalanobis_grid(args: argparse.Namespace) -> tuple[dict, ...]:
    """The version 2 settings searched (one entry: fixed; ``auto`` means the default with exemplars,
    where these settings shape only the explaining primitives)."""
    defaults = ModelParams()
    search = args.recogniser == "mahalanobis"
    features = ((tuple(FEATURES) if search else (defaults.features,)) if args.features == "auto"
                else (args.features,))
    shrinks = (((0.1, 0.3, 0.6) if search else (defaults.shrink,)) if args.shrink == "auto"
               else (_number("--shrink", args.shrink, 0.0, 1.0),))
    floors = ((FLOORS_DEG if search else (defaults.floor_deg,)) if args.floor_deg == "auto"
              else (_number("--floor-deg", args.floor_deg, 0.0, 90.0),))
    return tuple({"features": f, "shrink": a, "floor_deg": b}
                 for f in features for a in shrinks for b in floors)


def _exemplar_settings(args: argparse.Namespace) -> tuple[ExemplarSettings | None, tuple[dict, ...],
                                                          tuple[float, ...], tuple[float, ...]]:
    """Version 4 settings, the grid searched over ``auto`` ones and the tangent weights and
    contrasts searched (None: version 2)."""
    if args.recogniser != "exemplars":
        return None, (), (), ()
    tangents = TANGENTS if args.tangent == "auto" else (_number("--tangent", args.tangent, 0.0, 10.0),)
    contrasts = (CONTRASTS if args.contrast == "auto"
                 else (_number("--contrast", args.contrast, 0.0, 4.0),))
    velocities = (tuple(sorted({e["velocity"] for e in SETTINGS_GRID})) if args.velocity == "auto"
                  else (_number("--velocity", args.velocity, 0.0, 100.0),))
    windows = (tuple(sorted({e["window"] for e in SETTINGS_GRID})) if args.window == "auto"
               else (int(_number("--window", args.window, 1, 1000)),))
    loss = _number("--false-reject", str(args.false_reject), 0.001, 0.5)
    angles = _number("--angles", str(args.angles), 0.0, 10.0)
    nearest = int(_number("--nearest", str(args.nearest), 1, 100))
    posture = _number("--posture", str(args.posture), 0.0, 10.0)
    grid: tuple[dict[str, Any], ...] = tuple({"velocity": v, "window": w}
                                             for v in velocities for w in windows)
    return ExemplarSettings(false_reject=loss, angles=angles, nearest=nearest, posture=posture,
                            tangent=tangents[0], contrast=contrasts[0], **grid[0]), grid, tangents, contrasts


def _number(option: str, text: str, low: float, high: float) -> float:
    try:
        value = float(text)
    except ValueError:
        raise InputError(f"{option}: {text!r} is not a number or 'auto'") from None
    if not low <= value <= high:
        raise InputError(f"{option}: {value:g} is not in [{low:g}, {high:g}]")
    return value


def _recognize(args: argparse.Namespace) -> int:
    model = GestureModel.load(args.model)
    stations = _stations(args.stations or model.params.stations)
    as_json = output_format(args) == "json"
    if not as_json:
        print("file,start_s,end_s,label,confidence")
    bad = BadInputs("files")
    gestures = []
    for path in args.files:
        try:
            found = model.recognize_trial(read_trial(path, stations))
        except (InputError, ValueError) as exc:
            bad.skip(path, exc)
            continue
        for segment, result in found:
            if as_json:
                gestures.append({"file": path, "start_s": round(segment.start_s, 3),
                                 "end_s": round(segment.end_s, 3), "label": result.label,
                                 "confidence": round(result.confidence, 3)})
            else:
                print(f"{path},{segment.start_s:.3f},{segment.end_s:.3f},{result.label},"
                      f"{result.confidence:.3f}")
    if as_json:
        print_json(gestures)
    bad.check(len(args.files))
    return 0


def _primitives(args: argparse.Namespace) -> int:
    model = GestureModel.load(args.model)
    p = model.params
    names = FEATURE_NAMES[FEATURES[p.features]]
    print(f"# {len(model.classes)} classes, t grid of {p.samples} points, density={p.density}, "
          f"optimise={p.optimise}, features {p.features} (angles deg, positions % of arm length)")
    print("label,t," + ",".join(names))
    grid = [k / (p.samples - 1) for k in range(p.samples)]
    for c in model.classes:
        for k in c.primitives:
            print(f"{c.label},{grid[k]:.3f}," + ",".join(f"{v:.1f}" for v in c.stats.mean[k]))
    print()
    errors = ",".join(f"error_{n}" for n in range(1, p.primitives + 1))
    print(f"label,{errors}  # squared units per sample")
    for c in model.classes:
        print(f"{c.label}," + ",".join(f"{e:.2f}" for e in c.errors))
    if args.curves > 0:
        _curves(model, args.curves)
    return 0


def _curves(model: GestureModel, count: int) -> None:
    print()
    print("variant," + ",".join(f"error_{n}" for n in range(1, count + 1)) + "  # mean over classes, deg^2")
    for density, optimise in (("none", False), ("inverse", False), ("none", True), ("inverse", True)):
        dims = model.classes[0].stats.mean.shape[1]
        errors = [select_primitives(c.stats, count, density=density, optimise=optimise,
                                    weights=tuple(np.full(dims, 1.0 / dims))).errors for c in model.classes]
        name = f"{'density' if density != 'none' else 'no_density'}{'+optimised' if optimise else ''}"
        print(f"{name}," + ",".join(f"{e:.2f}" for e in np.mean(errors, axis=0)))

