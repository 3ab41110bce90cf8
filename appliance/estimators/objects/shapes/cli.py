"""Silhouette shapes offline: name shapes by trained exemplars, rank shapes against each other.

fieldsense shapes classify --train DIR --shapes FILES --out CSV   (DIR/<class>/*.png)
fieldsense shapes classify --model MODEL.npz --shapes FILES --out CSV
fieldsense shapes retrieve --shapes DIR --top K --out CSV
fieldsense shapes train DIR --out MODEL.npz
"""

from __future__ import annotations

import argparse
import csv
import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from appliance.batch import BadInputs, open_output, positive_int
from appliance.errors import InputError
from appliance.progress import Progress

if TYPE_CHECKING:
    from appliance.estimators.objects.shapes.classifier import SilhouetteClassifier

SUFFIXES = (".png", ".bmp", ".pgm", ".tif", ".tiff")

DESCRIPTION = """\
Binary silhouettes (0 background, nonzero shape; the largest shape's outline is used) compared
by height functions matched with dynamic programming: invariant to position, rotation, scale
and mirroring, tolerant of articulation and ragged edges. `classify` names each file by its
nearest training silhouette (CSV file,label,distance); `retrieve` ranks every shape of a folder
against all the others (CSV query,rank,match,distance); `train` writes a model file for
`classify --model`. Without --train or --model, classify uses the built-in model (person,
vehicle, cyclist, other, from simulated silhouettes). Distances are dimensionless, 0 identical.

examples:
  fieldsense shapes classify --train examples/ --shapes new/*.png --out labels.csv
  fieldsense shapes retrieve --shapes mpeg7/ --top 20 --out ranks.csv
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="shapes_command", metavar="ACTION")
    sub.required = True
    classify = sub.add_parser("classify", help="label each silhouette by its nearest training one")
    source = classify.add_mutually_exclusive_group()
    source.add_argument("--train", help="training folder DIR/<class>/*.png")
    source.add_argument("--model", help="model file written by `shapes train` (default: built-in)")
    classify.add_argument("--shapes", nargs="+", required=True, metavar="FILE", help="silhouettes to name")
    classify.add_argument("--out", required=True, help="CSV to write (file,label,distance)")
    retrieve = sub.add_parser("retrieve", help="rank every silhouette of DIR against the others")
    retrieve.add_argument("--shapes", required=True, metavar="DIR", help="folder of silhouettes (recursive)")
    retrieve.add_argument(
        "--top", type=positive_int, default=10, metavar="K", help="matches listed a query (default 10)"
    )
    retrieve.add_argument("--out", required=True, help="CSV to write (query,rank,match,distance)")
    train = sub.add_parser("train", help="write a model from DIR/<class>/*.png")
    train.add_argument("data_dir")
    train.add_argument("--out", required=True, help="model file to write (.npz)")


def image_files(folder: str) -> list[str]:
    """Image files under ``folder`` (recursive, sorted), each as ``folder`` joined with its path."""
    if not Path(folder).is_dir():
        raise InputError(f"{folder}: no such folder")
    found = sorted(
        str(p.relative_to(folder))
        for p in Path(folder).rglob("*")
        if p.is_file() and p.suffix.lower() in SUFFIXES
    )
    return [os.path.join(folder, rel) for rel in found]


def read_training(folder: str) -> dict[str, list[np.ndarray]]:
    """Masks by class from DIR/<class>/*; InputError naming the file that cannot be used."""
    from appliance.estimators.objects.shapes.contour import read_mask

    if not Path(folder).is_dir():
        raise InputError(f"--train {folder}: no such folder")
    examples: dict[str, list[np.ndarray]] = {}
    for class_dir in sorted(p for p in Path(folder).iterdir() if p.is_dir()):
        files = [p for p in sorted(class_dir.iterdir()) if p.suffix.lower() in SUFFIXES]
        if files:
            examples[class_dir.name] = [read_mask(str(p)) for p in files]
    if not examples:
        raise InputError(f"--train {folder}: no class folders with silhouettes ({folder}/<class>/*.png)")
    return examples


def _model(args: argparse.Namespace) -> SilhouetteClassifier:
    from appliance.estimators.objects.shapes.classifier import SilhouetteClassifier

    if args.train:
        return SilhouetteClassifier.train(read_training(args.train))
    if args.model:
        return SilhouetteClassifier.load(args.model)
    return SilhouetteClassifier.builtin()


def _classify(args: argparse.Namespace) -> int:
    from appliance.estimators.objects.shapes.contour import read_mask

    model = _model(args)
    bad = BadInputs("silhouettes")
    progress = Progress(len(args.shapes), "shapes classify")
    with open_output(args.out) as stream:
        writer = csv.writer(stream)
        writer.writerow(["file", "label", "distance"])
        for done, path in enumerate(args.shapes, 1):
            try:
                label, distance = model.classify(read_mask(path))
            except InputError as exc:
                bad.skip(path, exc)
            else:
                writer.writerow([path, label, f"{distance:.5f}"])
            progress.update(done)
    progress.close()
    bad.check(len(args.shapes))
    return 0


def _retrieve(args: argparse.Namespace) -> int:
    from appliance.estimators.objects.shapes.contour import read_mask, shape_contour
    from appliance.estimators.objects.shapes.height import HeightMatcher

    files = image_files(args.shapes)
    if not files:
        raise InputError(f"--shapes {args.shapes}: no silhouette images ({', '.join(SUFFIXES)}) there")
    stream = open_output(args.out)  # an unwritable --out fails before the comparisons, not after
    matcher = HeightMatcher()
    bad = BadInputs("silhouettes")
    names, descriptors = [], []
    for path in files:
        try:
            descriptors.append(matcher.describe(shape_contour(read_mask(path), matcher.settings.points)))
            names.append(path)
        except InputError as exc:
            bad.skip(path, exc)
    n = len(names)
    matrix = np.zeros((n, n))
    progress = Progress(n * (n - 1) // 2, "shapes retrieve: comparisons")
    done = 0
    for i in range(n):
        for j in range(i + 1, n):
            matrix[i, j] = matrix[j, i] = matcher.distance(descriptors[i], descriptors[j])
        done += n - 1 - i
        progress.update(done)
    progress.close()
    np.fill_diagonal(matrix, np.inf)
    with stream:
        writer = csv.writer(stream)
        writer.writerow(["query", "rank", "match", "distance"])
        for i in range(n):
            for rank, j in enumerate(np.argsort(matrix[i], kind="stable")[: min(args.top, n - 1)], 1):
                writer.writerow([names[i], rank, names[j], f"{matrix[i, j]:.5f}"])
    bad.check(len(files))
    return 0


def _train(args: argparse.Namespace) -> int:
    from appliance.estimators.objects.shapes.classifier import SilhouetteClassifier

    model = SilhouetteClassifier.train(read_training(args.data_dir))
    model.save(args.out)
    counts = {c: model.labels.count(c) for c in model.classes}
    print(
        f"{args.out}: {len(model.labels)} exemplars, " + ", ".join(f"{c} {k}" for c, k in counts.items()),
        file=sys.stderr,
    )
    return 0


def main(args: argparse.Namespace) -> int:
    return {"classify": _classify, "retrieve": _retrieve, "train": _train}[args.shapes_command](args)
