"""``fieldsense eye calibrate-confidence``: fit the confidence model on simulated sequences.

Every method's fit on every frame (found or not) gives a feature row; it counts as right when
the frame shows a pupil and the centre is within 5 px of the truth. The logistic coefficients
printed go into ``confidence.COEFFICIENTS``. Simulated data only: the real crops stay for
evaluation.
"""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np

from appliance.eye import confidence as confidence_model
from appliance.eye.tracker import make_tracker

HIT_PX = 5.0


def add_arguments(sub: argparse._SubParsersAction) -> None:
    cal = sub.add_parser("calibrate-confidence", help="fit the confidence model on simulated eyes")
    cal.add_argument("--scenarios", default="eye,eye-hard", help="comma-separated eye scenarios")
    cal.add_argument("--frames", type=int, default=150, help="frames per sequence")
    cal.add_argument("--seeds", type=int, default=3, help="sequences per scenario")
    cal.add_argument("--methods", default="dt,ac")
    cal.set_defaults(eye_main=calibrate_main)


def collect(scenario: str, seed: int, frames: int, method: str) -> tuple[list[list[float]], list[int]]:
    from simulator.eye import EyeScene
    from simulator.scenario import load_scenario

    scene = EyeScene(load_scenario(scenario), seed)
    tracker = make_tracker(method, found_threshold=0.0, seed=seed)
    rows, labels = [], []
    for index in range(frames):
        t = index / scene.fps
        truth = scene.truth(t)
        tracker.reset()
        d = tracker.track(scene.render(t, index + 1))
        if d.ellipse is None or not d.features:
            continue
        right = bool(truth["found"]) and math.hypot(d.ellipse.cx - truth["cx"],
                                                    d.ellipse.cy - truth["cy"]) <= HIT_PX
        rows.append([d.features[name] for name in confidence_model.FEATURES])
        labels.append(int(right))
    return rows, labels


def calibrate_main(args: argparse.Namespace) -> int:
    x, y = [], []
    for scenario in args.scenarios.split(","):
        for seed in range(args.seeds):
            for method in args.methods.split(","):
                rows, labels = collect(scenario.strip(), 100 + seed, args.frames, method.strip())
                x += rows
                y += labels
    x_arr, y_arr = np.array(x), np.array(y, float)
    coefficients = confidence_model.fit_logistic(x_arr, y_arr)
    p = np.array([confidence_model.confidence(dict(zip(confidence_model.FEATURES, r, strict=True)),
                                              coefficients) for r in x_arr])
    print(f"{len(y_arr)} fits, {int(y_arr.sum())} right; features {confidence_model.FEATURES}")
    for lo, hi in ((0.0, 0.2), (0.2, 0.5), (0.5, 0.8), (0.8, 0.95), (0.95, 1.01)):
        inside = (p >= lo) & (p < hi)
        if inside.any():
            share = 100 * y_arr[inside].mean()
            print(f"  confidence {lo:.2f}-{min(hi, 1):.2f}: {inside.sum()} fits, {share:.0f} % right")
    print(f"COEFFICIENTS = {coefficients}", file=sys.stdout)
    return 0
