"""Silhouette shape figures on MPEG-7 CE-Shape-1 (instances 1-10 of its 70 classes), ours beside
the peers in the same run: height functions with dynamic-programming matching (the classifier's
descriptor), paper 15's symmetry-set strings, paper 12's attributed keypoints, Hu moments and
shape context (appliance/harness/shape_peers.py).

    fieldsense bench shapes --mpeg7 DIR       # or --datasets DIR holding shapes-mpeg7/
    fieldsense bench shapes --mpeg7 DIR --every 5 --methods height,hu   # a quick look

One distance matrix per method over all shapes; the protocols are read from it:
  1-NN: instances 1-5 the gallery, 6-10 the queries, and swapped (each shape queried once);
  bullseye: the share of a shape's 9 class-mates among its 20 nearest other shapes.
Both are scored within a fold of classes: the classes sorted by name, A the even places, B the
odd. The height functions' skip cost is chosen among ``SKIPS`` on one fold (training) and scored on
the other (held out), both ways; every other setting of every method is fixed in its module (by
reasoning, not by these data). ``all`` is every class (training for the height functions: these
classes chose the default skip). Time: CPU ms per comparison over the whole
matrix, one thread, descriptors computed beforehand (their time is given apart); the height
functions' figure is one comparison at all skips (the costs are shared, the alignment run for
each), so one skip alone takes less.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from appliance.errors import DatasetError, InputError
from appliance.estimators.objects.shapes import keypoints, symmetry
from appliance.estimators.objects.shapes.classifier import SilhouetteClassifier
from appliance.estimators.objects.shapes.contour import read_mask, shape_contour
from appliance.estimators.objects.shapes.height import HeightMatcher
from appliance.harness import shape_peers
from appliance.harness.bench import dataset_folder
from appliance.progress import show

MPEG7 = "shapes-mpeg7"
INSTANCES = 10
NEAREST = 20  # bullseye window: twice the instances of a class
DESIGN_SEEDS = (1,)  # simulated sets looked at while the simulator was written
SKIPS = (0.2, 0.3, 0.45)  # height functions: the skip costs the folds choose among


@dataclass(frozen=True)
class Method:
    label: str
    describe: Callable[[np.ndarray], Any]
    distance: Callable[[Any, Any], float]


def _heights() -> list[tuple[str, Method]]:
    """One method giving the distances at every skip of SKIPS (costs computed once a pair)."""
    matcher = HeightMatcher()
    skips = np.array(SKIPS)
    method = Method(
        "height functions + DP",
        lambda mask: matcher.describe(shape_contour(mask, matcher.settings.points)),
        lambda a, b: matcher.distances_by_skip(a, b, skips),
    )
    return [(f"height:{s:g}", replace(method, label=f"height functions + DP (skip {s:g})")) for s in SKIPS]


METHODS: dict[str, Callable[[], list[tuple[str, Method]]]] = {
    "height": _heights,
    "symmetry": lambda: [
        (
            "symmetry",
            Method(
                "symmetry-set strings (paper 15)",
                lambda m: symmetry.symmetry_string(shape_contour(m, 200)),
                symmetry.string_distance,
            ),
        )
    ],
    "keypoints": lambda: [
        ("keypoints", Method("attributed keypoints (paper 12)", keypoints.describe, keypoints.distance))
    ],
    "hu": lambda: [("hu", Method("Hu moments (peer)", shape_peers.hu_descriptor, shape_peers.hu_distance))],
    "shape-context": lambda: [
        (
            "shape-context",
            Method(
                "shape context + Hungarian (peer)",
                shape_peers.shape_context,
                shape_peers.shape_context_distance,
            ),
        )
    ],
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--mpeg7", type=Path, default=None, help=f"MPEG-7 folder; default <--datasets>/{MPEG7}"
    )
    parser.add_argument(
        "--methods", default=",".join(METHODS), help=f"comma-separated, of {', '.join(METHODS)} (default all)"
    )
    parser.add_argument(
        "--every",
        type=int,
        default=1,
        metavar="N",
        help="only every Nth class (a quick look; the folds shrink with it)",
    )
    parser.add_argument("--within-folds", action="store_true",
                        help="compare only shapes of the same fold (half the pairs; no all-classes figure)")
    parser.add_argument("--timing-pairs", type=int, default=2000, metavar="N",
                        help="random pairs each method is timed on at its default setting (default 2000)")
    parser.add_argument("--timing-only", action="store_true", help="only the timing (no distance matrices)")
    parser.add_argument("--sim-seeds", default="1,2", metavar="SEEDS",
                        help="simulated silhouette sets the built-in model is scored on (with height in "
                             "--methods; default 1,2; '' none)")
    parser.add_argument("--sim-per-class", type=int, default=20, metavar="N",
                        help="silhouettes of each class in each simulated set (default 20)")


def load_mpeg7(folder: Path, every: int) -> tuple[list[str], np.ndarray, np.ndarray, list[np.ndarray]]:
    classes = sorted(p.name for p in folder.iterdir() if p.is_dir())[::every]
    if not classes:
        raise DatasetError(f"{folder}: no class folders")
    labels, instances, masks = [], [], []
    for index, name in enumerate(classes):
        for instance in range(1, INSTANCES + 1):
            path = folder / name / f"{instance:02d}.png"
            try:
                masks.append(read_mask(str(path)))
            except InputError as exc:
                raise DatasetError(str(exc)) from None
            labels.append(index)
            instances.append(instance)
    return classes, np.array(labels), np.array(instances), masks


def distance_matrix(method: Method, masks: list[np.ndarray], name: str,
                    group: np.ndarray | None = None) -> tuple[np.ndarray, float, float]:
    """All pairwise distances (one matrix per value the distance returns: (k, n, n)), CPU ms per
    descriptor and per comparison. With ``group``, only pairs of one group are compared (the
    others are inf)."""
    started = time.process_time()
    descriptors = []
    for index, mask in enumerate(masks):
        descriptors.append(method.describe(mask))
        if index % 20 == 0:
            show(f"bench shapes: {name}: describing {index}/{len(masks)}")
    describe_ms = (time.process_time() - started) * 1e3 / len(masks)
    width = np.atleast_1d(method.distance(descriptors[0], descriptors[1])).size  # compiled before the clock
    n = len(descriptors)
    matrix = np.full((width, n, n), np.inf)
    started = time.process_time()
    pairs = 0
    for i in range(n):
        for j in range(i + 1, n):
            if group is None or group[i] == group[j]:
                matrix[:, i, j] = matrix[:, j, i] = method.distance(descriptors[i], descriptors[j])
                pairs += 1
        if i % 10 == 0:
            show(f"bench shapes: {name}: comparing {i}/{n}")
    show("")
    return matrix, describe_ms, (time.process_time() - started) * 1e3 / max(pairs, 1)


def bullseye(matrix: np.ndarray, labels: np.ndarray, subset: np.ndarray) -> tuple[float, np.ndarray]:
    """Mean share of class-mates among the NEAREST nearest other shapes of the subset; per shape."""
    sub = matrix[np.ix_(subset, subset)].copy()
    np.fill_diagonal(sub, np.inf)
    nearest = np.argsort(sub, axis=1, kind="stable")[:, : min(NEAREST, len(subset) - 1)]
    own = labels[subset]
    per_shape = (own[nearest] == own[:, None]).sum(axis=1) / (INSTANCES - 1)
    return float(per_shape.mean()), per_shape


def nearest_neighbour(
    matrix: np.ndarray, labels: np.ndarray, instances: np.ndarray, subset: np.ndarray
) -> float:
    """1-NN accuracy: gallery 1-5 / queries 6-10 and swapped, within the subset."""
    right = total = 0
    first = instances[subset] <= INSTANCES // 2
    for gallery_mask in (first, ~first):
        gallery, queries = subset[gallery_mask], subset[~gallery_mask]
        found = gallery[np.argmin(matrix[np.ix_(queries, gallery)], axis=1)]
        right += int((labels[found] == labels[queries]).sum())
        total += len(queries)
    return right / max(total, 1)


def _scores(
    matrix: np.ndarray, labels: np.ndarray, instances: np.ndarray, classes: list[str], subset: np.ndarray
) -> dict[str, Any]:
    bull, per_shape = bullseye(matrix, labels, subset)
    per_class = {
        classes[c]: round(float(per_shape[labels[subset] == c].mean()), 3) for c in np.unique(labels[subset])
    }
    return {
        "bullseye": round(bull, 4),
        "nn": round(nearest_neighbour(matrix, labels, instances, subset), 4),
        "per_class_bullseye": per_class,
    }


def simulated_figures(seeds: list[int], per_class: int, report: list[str]) -> dict[str, Any]:
    """The built-in model (height functions, nearest exemplar) and paper 12's keypoint votes over
    the same exemplars, on simulated silhouettes of seeds the model was not trained on (seed 0)."""
    from simulator.silhouettes import CLASSES, silhouette

    model = SilhouetteClassifier.builtin()
    exemplars = [(label, keypoints.describe(_contour_mask(c)))
                 for label, c in zip(model.labels, model.contours, strict=True)]
    out: dict[str, Any] = {}
    for seed in seeds:
        rng = np.random.default_rng(seed)
        right = {"height": dict.fromkeys(CLASSES, 0), "keypoints": dict.fromkeys(CLASSES, 0)}
        for label in CLASSES:
            for _ in range(per_class):
                mask = silhouette(label, rng) > 0
                right["height"][label] += model.classify(mask)[0] == label
                tally = keypoints.votes(keypoints.describe(mask), exemplars)
                right["keypoints"][label] += bool(tally) and max(tally, key=lambda k: tally[k]) == label
            show(f"bench shapes: simulated seed {seed}: {label}")
        show("")
        out[str(seed)] = {m: {c: k / per_class for c, k in r.items()} for m, r in right.items()}
        for method, per in out[str(seed)].items():
            name = "built-in model (height functions)" if method == "height" else "keypoint votes (paper 12)"
            role = "design: seen while the simulator was written" if seed in DESIGN_SEEDS else "held out"
            report.append(f"simulated silhouettes seed {seed} ({role}; the model is seed 0), "
                          f"{per_class} a class, {name}: accuracy {np.mean(list(per.values())):.3f}; "
                          + ", ".join(f"{c} {v:.2f}" for c, v in per.items()))
    return out


def _contour_mask(contour: np.ndarray) -> np.ndarray:
    """A filled mask of an exemplar contour (the model keeps contours, paper 12 needs images)."""
    points = contour - contour.min(axis=0)
    scale = 120.0 / max(float(points.max()), 1.0)
    size = (np.ceil(points.max(axis=0) * scale) + 12).astype(int)
    mask = np.zeros((size[1], size[0]), np.uint8)
    cv2.fillPoly(mask, [np.round(points * scale + 6).astype(np.int32)], 255)
    return mask > 0


def _defaults() -> dict[str, Method]:
    """Each family at its default setting (the height functions at one skip, the classifier's)."""
    matcher = HeightMatcher()
    single = Method("height functions + DP (default)",
                    lambda mask: matcher.describe(shape_contour(mask, matcher.settings.points)),
                    matcher.distance)
    return {"height": single, **{f: METHODS[f]()[0][1] for f in METHODS if f != "height"}}


def timing(families: list[str], masks: list[np.ndarray], pairs: int, report: list[str]) -> dict[str, float]:
    """CPU ms a comparison of each family at its default, the same random pairs for all, in turn."""
    rng = np.random.default_rng(0)
    chosen = rng.choice(len(masks), size=min(len(masks), 60), replace=False)
    firsts, seconds = rng.integers(len(chosen), size=(2, pairs))
    out = {}
    for family in families:
        method = _defaults()[family]
        descriptors = [method.describe(masks[k]) for k in chosen]
        method.distance(descriptors[0], descriptors[1])
        started = time.process_time()
        for i, j in zip(firsts, seconds, strict=True):
            method.distance(descriptors[i], descriptors[j])
        out[family] = round((time.process_time() - started) * 1e3 / pairs, 4)
    names = {f: "height functions + DP" if f == "height" else METHODS[f]()[0][1].label for f in out}
    report.append(f"CPU ms a comparison at the defaults, {pairs} random pairs of 60 shapes, one thread, "
                  "in turn: " + ", ".join(f"{names[f]} {ms:.3f}" for f, ms in out.items()))
    return out


def run(args: argparse.Namespace) -> dict[str, Any]:
    report: list[str] = []
    out: dict[str, Any] = {"report": report}
    chosen = [m.strip() for m in args.methods.split(",") if m.strip()]
    unknown = [m for m in chosen if m not in METHODS]
    if unknown:
        raise DatasetError(f"--methods: unknown {', '.join(unknown)} (choose from {', '.join(METHODS)})")
    seeds = [int(s) for s in args.sim_seeds.split(",") if s.strip()]
    if "height" in chosen and seeds and args.sim_per_class > 0:
        out["simulated"] = simulated_figures(seeds, args.sim_per_class, report)
    folder, skipped = dataset_folder(args, "mpeg7", MPEG7, ".")
    if folder is None:
        report.append(skipped)
        return out
    classes, labels, instances, masks = load_mpeg7(folder, args.every)
    folds = {"A": np.nonzero(labels % 2 == 0)[0], "B": np.nonzero(labels % 2 == 1)[0]}
    everything = np.arange(len(labels))
    report.append(
        f"MPEG-7 {folder}: {len(classes)} classes x instances 1-{INSTANCES}; folds of classes "
        f"A (even places by name, {len(np.unique(labels[folds['A']]))}) and B (odd, "
        f"{len(np.unique(labels[folds['B']]))}); bullseye = class-mates among {NEAREST} nearest, "
        "the query not counted; 1-NN = gallery 1-5 / queries 6-10 and swapped"
    )
    out.update({"classes": len(classes), "methods": {}})
    if args.timing_pairs > 0:
        out["timing"] = timing(chosen, masks, args.timing_pairs, report)
    if args.timing_only:
        return out
    for family in chosen:
        variants = METHODS[family]()
        results = {}
        group = labels % 2 if args.within_folds else None
        matrices, describe_ms, compare_ms = distance_matrix(variants[0][1], masks, family, group)
        for (key, method), matrix in zip(variants, matrices, strict=True):
            results[key] = {
                "label": method.label,
                "describe_ms": round(describe_ms, 2),
                "compare_ms": round(compare_ms, 4),
                "folds": {f: _scores(matrix, labels, instances, classes, s) for f, s in folds.items()},
                **({} if args.within_folds
                   else {"all": _scores(matrix, labels, instances, classes, everything)}),
            }
        print(f"bench shapes: {family} done", *(r.get("all", r["folds"]) for r in results.values()),
              file=sys.stderr)
        out["methods"].update(results)
        if len(variants) > 1:
            _choose_by_folds(family, results, out, report)
        for key, result in results.items():
            _report_method(key, result, report)
    return out


def _choose_by_folds(family: str, results: dict[str, Any], out: dict[str, Any], report: list[str]) -> None:
    """Each fold's setting chosen on the other fold (mean of bullseye and 1-NN there), scored on it."""

    def merit(key: str, fold: str) -> float:
        scores = results[key]["folds"][fold]
        return scores["bullseye"] + scores["nn"]

    chosen = {}
    for held, train in (("A", "B"), ("B", "A")):
        best = max(results, key=lambda k: merit(k, train))
        chosen[held] = best
        train_scores, held_scores = results[best]["folds"][train], results[best]["folds"][held]
        report.append(
            f"{family}: chosen on fold {train} (training: bullseye {train_scores['bullseye']:.3f}, "
            f"1-NN {train_scores['nn']:.3f}) -> {results[best]['label']}; fold {held} "
            f"(held out): bullseye {held_scores['bullseye']:.3f}, 1-NN {held_scores['nn']:.3f}"
        )
    out[f"{family}_chosen"] = chosen


def _report_method(key: str, result: dict[str, Any], report: list[str]) -> None:
    folds = "; ".join(
        f"fold {f}: bullseye {s['bullseye']:.3f}, 1-NN {s['nn']:.3f}" for f, s in result["folds"].items()
    )
    whole = result.get("all")
    scored = whole or {"per_class_bullseye": {c: v for s in result["folds"].values()
                                              for c, v in s["per_class_bullseye"].items()}}
    worst = sorted(scored["per_class_bullseye"].items(), key=lambda kv: kv[1])[:3]
    overall = f"all classes: bullseye {whole['bullseye']:.3f}, 1-NN {whole['nn']:.3f}; " if whole else ""
    report.append(
        f"  {result['label']}: {folds}; {overall}{result['compare_ms']:.3f} ms a comparison, "
        f"{result['describe_ms']:.1f} ms a descriptor; weakest classes "
        + ", ".join(f"{c} {v:.2f}" for c, v in worst)
    )
