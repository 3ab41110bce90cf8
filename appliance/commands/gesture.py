"""Gesture models offline: train from labelled recordings, recognise, show the primitives.

    fieldsense gesture train DATA_DIR --out MODEL.json [--primitives N]
    fieldsense gesture recognize --model MODEL.json FILE.csv ...
    fieldsense gesture primitives --model MODEL.json
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from appliance.errors import FieldsenseError
from appliance.gesture.angles import ANGLE_NAMES, frame_from_axes
from appliance.gesture.model import GestureModel, ModelParams, train_trials
from appliance.gesture.primitives import DENSITY_MODES, select_primitives
from appliance.gesture.trials import parse_stations, read_folder, read_trial


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="gesture_command", metavar="ACTION")
    sub.required = True
    train = sub.add_parser("train", help="train a model from DATA_DIR/<label>/<name>.csv")
    train.add_argument("data_dir")
    train.add_argument("--out", required=True, help="model file to write (JSON)")
    train.add_argument("--primitives", type=int, default=6, help="primitives per class (default 6)")
    train.add_argument("--samples", type=int, default=50, help="points on the t grid (default 50)")
    train.add_argument("--density", choices=DENSITY_MODES, default="inverse",
                       help="density weighting of the criterion (default inverse)")
    train.add_argument("--optimise", action="store_true", help="local position optimisation (6.1)")
    train.add_argument("--floor-deg", default="auto",
                       help="covariance floor (deg) added to each variance, or 'auto': chosen by "
                            "leave-one-person-out over file-name prefixes (default auto)")
    train.add_argument("--stations", default="torso=1,shoulder=2,elbow=3,wrist=4",
                       help="which station is which body part")
    train.add_argument("--frame", default="x,y,z",
                       help="body forward,side,down in tracker axes when there is no torso orientation")
    recognize = sub.add_parser("recognize", help="print file,start_s,end_s,label,confidence per gesture")
    recognize.add_argument("--model", required=True)
    recognize.add_argument("--stations", default=None, help="station mapping (default: the model's)")
    recognize.add_argument("files", nargs="+")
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
        raise FieldsenseError(f"--stations: {exc}") from exc


def _train(args: argparse.Namespace) -> int:
    if not 1 <= args.primitives <= args.samples - 2:
        raise FieldsenseError(f"--primitives must be 1 ... {args.samples - 2}")
    try:
        frame_from_axes(args.frame)
    except ValueError as exc:
        raise FieldsenseError(f"--frame: {exc}") from exc
    stations = _stations(args.stations)
    auto = args.floor_deg == "auto"
    try:
        floor = 4.0 if auto else float(args.floor_deg)
    except ValueError:
        raise FieldsenseError(f"--floor-deg: {args.floor_deg!r} is not a number or 'auto'") from None
    params = ModelParams(samples=args.samples, primitives=args.primitives, density=args.density,
                         optimise=args.optimise, frame=args.frame, stations=args.stations, floor_deg=floor)
    model = train_trials(read_folder(args.data_dir, stations), params, auto_floor=auto)
    model.save(args.out)
    counts = ", ".join(f"{c.label} {c.count}" for c in model.classes)
    print(f"trained {len(model.classes)} classes ({counts}), covariance floor {model.params.floor_deg:g} deg "
          f"-> {args.out}", file=sys.stderr)
    return 0


def _recognize(args: argparse.Namespace) -> int:
    model = GestureModel.load(args.model)
    stations = _stations(args.stations or model.params.stations)
    print("file,start_s,end_s,label,confidence")
    for path in args.files:
        for segment, result in model.recognize_trial(read_trial(path, stations)):
            print(f"{path},{segment.start_s:.3f},{segment.end_s:.3f},{result.label},{result.confidence:.3f}")
    return 0


def _primitives(args: argparse.Namespace) -> int:
    model = GestureModel.load(args.model)
    p = model.params
    print(f"# {len(model.classes)} classes, t grid of {p.samples} points, density={p.density}, "
          f"optimise={p.optimise}; angles {', '.join(ANGLE_NAMES)} (deg)")
    print("label,t,shoulder_lift,shoulder_side,shoulder_twist,elbow")
    grid = [k / (p.samples - 1) for k in range(p.samples)]
    for c in model.classes:
        for k in c.primitives:
            print(f"{c.label},{grid[k]:.3f}," + ",".join(f"{v:.1f}" for v in c.stats.mean[k]))
    print()
    print("label," + ",".join(f"error_{n}" for n in range(1, p.primitives + 1)) + "  # deg^2 per sample")
    for c in model.classes:
        print(f"{c.label}," + ",".join(f"{e:.2f}" for e in c.errors))
    if args.curves > 0:
        _curves(model, args.curves)
    return 0


def _curves(model: GestureModel, count: int) -> None:
    print()
    print("variant," + ",".join(f"error_{n}" for n in range(1, count + 1)) + "  # mean over classes, deg^2")
    for density, optimise in (("none", False), ("inverse", False), ("none", True), ("inverse", True)):
        errors = [select_primitives(c.stats, count, density=density, optimise=optimise).errors
                  for c in model.classes]
        name = f"{'density' if density != 'none' else 'no_density'}{'+optimised' if optimise else ''}"
        print(f"{name}," + ",".join(f"{e:.2f}" for e in np.mean(errors, axis=0)))

