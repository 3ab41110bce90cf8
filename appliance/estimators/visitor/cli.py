"""Kiosk visitors offline: enrol people, remove one, recognise faces.

    fieldsense visitor enroll --people DIR --out MODEL   # DIR/<person>/<images>; adds to MODEL if it exists
    fieldsense visitor remove --model MODEL --person NAME
    fieldsense visitor erase --model MODEL               # every person: the file overwritten and deleted
    fieldsense visitor recognize --model MODEL --faces FILES --out CSV [--far 0.1]
    fieldsense visitor recognize --model MODEL --frames FILES --out CSV   # find the faces first
    fieldsense visitor recognize --config deploy/kiosk.toml --faces ... # model_file and far from a config

The model file keeps, per person, the LTP features of their enrolment faces and nothing else:
no image is written anywhere (docs/visitor.md). ``recognize`` writes ``file,label,confidence``:
the path as given, the person's folder name or ``unknown``, and the probability that a
stranger's face scores lower (0-1). Example:

    fieldsense visitor enroll --people staff/ --out /var/lib/fieldsense/visitors.npz
    fieldsense visitor recognize --model /var/lib/fieldsense/visitors.npz --faces 'crops/*.png' --out who.csv
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

import cv2
import numpy as np

from appliance.batch import BadInputs, open_output
from appliance.errors import ConfigError, FrameSourceError, InputError
from appliance.estimators.visitor import face, store
from appliance.estimators.visitor.models import DEFAULT_FAR
from appliance.estimators.visitor.recognizer import Recognizer, enrolment_features
from appliance.progress import Progress
from drivers.frames import list_images, read_image

DESCRIPTION = """\
Kiosk visitors offline. `enroll` adds every person of a folder (DIR/<person>/<images>) to a
model file that keeps only the features recognition needs (no image); `remove` deletes one
person, `erase` every one (the file overwritten, then deleted); `recognize` labels face crops
(or the largest face in each frame) as an enrolled person's folder name or `unknown`, in a CSV
`file,label,confidence`.

examples:
  fieldsense visitor enroll --people staff/ --out /var/lib/fieldsense/visitors.npz
  fieldsense visitor remove --model /var/lib/fieldsense/visitors.npz --person alice
  fieldsense visitor recognize --model /var/lib/fieldsense/visitors.npz --faces 'crops/*.png' --out who.csv
"""

COLUMNS = ("file", "label", "confidence")
RAW = argparse.RawDescriptionHelpFormatter
FORMATS, FORMAT_HELP = ("text", "json"), "summary on stdout as text (default) or one JSON object"


def far_value(text: str) -> float:
    """argparse type: a false-accept rate strictly between 0 and 1."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not 0.0 < value < 1.0:
        raise argparse.ArgumentTypeError(f"{value} is not between 0 and 1 (exclusive)")
    return value


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="visitor_command", metavar="ACTION")
    sub.required = True
    enroll = sub.add_parser(
        "enroll", formatter_class=RAW, help="add people to a model file from DIR/<person>/<face images>",
        description="Enrol every sub-folder of --people as a person (its name is the label); a person "
                    "already in --out is replaced. Writes only features (mode 0600), never images.\n"
                    "example: fieldsense visitor enroll --people staff/ --out visitors.npz")
    enroll.add_argument("--people", required=True, type=Path,
                        help="folder of per-person folders of face crops")
    enroll.add_argument("--out", required=True, type=Path, help="model file to write (added to if it exists)")
    enroll.add_argument("--format", choices=FORMATS, default="text", help=FORMAT_HELP)
    enroll.set_defaults(visitor_main=enroll_main)
    remove = sub.add_parser(
        "remove", formatter_class=RAW, help="erase one person from a model file",
        description="Delete every feature of --person from --model (rewritten in place, mode 0600).\n"
                    "example: fieldsense visitor remove --model visitors.npz --person alice")
    _model_arguments(remove)
    remove.add_argument("--person", required=True, help="the person's name (their folder name at enrolment)")
    remove.add_argument("--format", choices=FORMATS, default="text", help=FORMAT_HELP)
    remove.set_defaults(visitor_main=remove_main)
    erase = sub.add_parser(
        "erase", formatter_class=RAW, help="delete a model file (every enrolled person)",
        description="Overwrite --model with zeros and delete it: nobody stays enrolled.\n"
                    "example: fieldsense visitor erase --model visitors.npz")
    _model_arguments(erase)
    erase.add_argument("--format", choices=FORMATS, default="text", help=FORMAT_HELP)
    erase.set_defaults(visitor_main=erase_main)
    recognize = sub.add_parser(
        "recognize", formatter_class=RAW, help="who each face is: file,label,confidence to a CSV",
        description="Label each face crop (--faces) or the largest face found in each frame "
                    "(--frames) with a person's name or 'unknown'.\n"
                    "output: CSV file,label,confidence (the path as given; the person's folder name "
                    "or unknown;\n  the probability that a stranger's face scores lower, 0-1)\n"
                    "example: fieldsense visitor recognize --model visitors.npz "
                    "--faces 'crops/*.png' --out who.csv")
    _model_arguments(recognize)
    source = recognize.add_mutually_exclusive_group(required=True)
    source.add_argument("--faces", help="face crops: folder, glob pattern or one image")
    source.add_argument("--frames", help="whole frames: folder, glob or one image; faces found first")
    recognize.add_argument("--far", type=far_value, default=None,
                           help=f"target false-accept rate for strangers (default: the config's, "
                                f"else {DEFAULT_FAR})")
    recognize.add_argument("--out", required=True, type=Path, help="CSV to write")
    recognize.add_argument("--format", choices=FORMATS, default="text", help=FORMAT_HELP)
    recognize.set_defaults(visitor_main=recognize_main)


def _model_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--model", type=Path, help="model file (default: the config's model_file)")
    parser.add_argument("--config", type=Path, metavar="FILE",
                        help="take --model (and --far) from this config's visitor estimator")


def main(args: argparse.Namespace) -> int:
    cv2.setNumThreads(1)  # small images: OpenCV's threads cost more than they save
    if hasattr(args, "config"):
        _from_config(args)
    return int(args.visitor_main(args) or 0)


def _from_config(args: argparse.Namespace) -> None:
    """Fill --model and --far from ``--config``'s visitor estimator where not given."""
    params = None
    if args.config is not None:
        from appliance import config as config_module

        site = config_module.load(args.config, check_devices=False)
        visitors = [e for e in site.estimators.values() if e.type == "visitor"]
        if not visitors:
            raise ConfigError(f"--config {args.config}: no visitor estimator in it")
        params = visitors[0].params
    if args.model is None:
        if params is None or not params.model_file:
            raise ConfigError("--model is needed (or --config naming a visitor estimator with a model_file)")
        args.model = Path(params.model_file)
    if getattr(args, "far", DEFAULT_FAR) is None:
        args.far = params.far if params is not None else DEFAULT_FAR


def _summary(args: argparse.Namespace, text: str, figures: dict[str, object]) -> None:
    print(json.dumps(figures) if args.format == "json" else text)


def person_folders(people: Path) -> list[Path]:
    if not people.is_dir():
        raise InputError(f"--people {people}: not a folder")
    folders = sorted(p for p in people.iterdir() if p.is_dir() and not p.name.startswith("."))
    if not folders:
        raise InputError(f"--people {people}: no person folders in it (expected DIR/<person>/<images>)")
    return folders


def enroll_main(args: argparse.Namespace) -> int:
    folders = person_folders(args.people)
    enrolment = store.load(args.out, "--out") if args.out.exists() else store.EMPTY
    files = {folder.name: list_images(folder, f"--people {folder.name}") for folder in folders}
    progress = Progress(sum(len(v) for v in files.values()), "enrolling faces")
    bad = BadInputs("face images")
    done = 0
    for name, images in files.items():
        rows = []
        for path in images:
            try:
                rows.append(enrolment_features(read_image(path, "grey")))
            except FrameSourceError as exc:
                bad.skip(str(path), exc)
            done += 1
            progress.update(done, name)
        if not rows:
            raise InputError(f"--people {args.people}/{name}: no readable face image")
        enrolment = enrolment.add(name, np.concatenate(rows))
    progress.close()
    Recognizer(enrolment)  # refuses too few people before anything is written
    store.save(enrolment, args.out)
    _summary(args, f"enrolled {', '.join(files)}; {args.out} holds {len(enrolment.names)} people",
             {"enrolled": list(files), "people": list(enrolment.names), "model": str(args.out)})
    bad.check(done)
    return 0


def remove_main(args: argparse.Namespace) -> int:
    enrolment = store.load(args.model).remove(args.person)
    store.save(enrolment, args.model)
    _summary(args, f"removed {args.person}; {args.model} holds {len(enrolment.names)} people",
             {"removed": args.person, "people": list(enrolment.names), "model": str(args.model)})
    return 0


def erase_main(args: argparse.Namespace) -> int:
    people = store.load(args.model).names  # refuses a file that is not an enrolment
    store.erase(args.model)
    _summary(args, f"erased {args.model} ({len(people)} people)",
             {"erased": str(args.model), "people": len(people)})
    return 0


def _face_of_frame(grey: np.ndarray) -> np.ndarray | None:
    boxes = face.detect_faces(grey)
    if not boxes:
        return None
    return face.face_crop(grey, boxes[0])


def recognize_main(args: argparse.Namespace) -> int:
    recognizer = Recognizer(store.load(args.model), args.far)
    spec, option = (args.faces, "--faces") if args.faces is not None else (args.frames, "--frames")
    paths = list_images(spec, option)
    bad = BadInputs("images")
    progress = Progress(len(paths), "recognising")
    counts = {"faces": 0, "unknown": 0, "no_face": 0}
    with open_output(args.out) as handle:
        writer = csv.DictWriter(handle, COLUMNS)
        writer.writeheader()
        for done, path in enumerate(paths, 1):
            try:
                grey = read_image(path, "grey")
            except FrameSourceError as exc:
                bad.skip(str(path), exc)
                continue
            crop = grey if args.faces is not None else _face_of_frame(grey)
            if crop is None:
                counts["no_face"] += 1
                writer.writerow({"file": str(path), "label": "unknown", "confidence": "0.000"})
                continue
            progress.update(done)
            answer = recognizer.identify(crop)
            label = recognizer.label(answer)
            counts["faces"] += 1
            counts["unknown"] += label == "unknown"
            writer.writerow({"file": str(path), "label": label, "confidence": f"{answer.confidence:.3f}"})
    progress.close()
    _summary(args, f"{counts['faces']} faces, {counts['unknown']} unknown, {counts['no_face']} frames "
                   f"without a face; wrote {args.out}", {**counts, "out": str(args.out)})
    bad.check(len(paths))
    return 0

