"""The enrolment file: per enrolled person, the features of their enrolment faces (LTP
histograms of the aligned faces, never the images), and nothing else. The person models and
the stranger threshold are rebuilt from it on load, so removing a person is deleting their rows.

The file is a NumPy ``.npz`` (no pickles) written with mode 0600 through a temporary file in
the same folder and an atomic rename: a crash leaves the old file or the new one, never a part.
"""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from appliance.errors import InputError, OutputError
from appliance.estimators.visitor import models

FORMAT = "fieldsense-visitor-2"  # names the feature too: a file of another feature is refused (enrol again)
FILE_MODE = 0o600


@dataclass(frozen=True)
class Enrolment:
    """Enrolled people's names and the features of their faces (row i is ``labels[i]``'s)."""

    names: tuple[str, ...]
    features: np.ndarray  # (n, d) float32
    labels: np.ndarray  # (n,) index into names

    def add(self, name: str, rows: np.ndarray) -> Enrolment:
        """This enrolment with ``name``'s faces replaced by (or set to) ``rows``."""
        base = self.remove(name) if name in self.names else self
        names = (*base.names, name)
        features = rows if not len(base.features) else np.concatenate([base.features, rows])
        labels = np.concatenate([base.labels, np.full(len(rows), len(names) - 1, np.int64)])
        return Enrolment(names, features.astype(np.float32), labels)

    def put(self, index: int, rows: np.ndarray, name: str = "") -> Enrolment:
        """This enrolment with person ``index`` (0-based, enrolment order) given ``rows``: an
        enrolled index keeps its name and place, the next free index adds a person (named
        ``name`` or ``person<index>``)."""
        if index < len(self.names):
            keep = self.labels != index
            features = np.concatenate([self.features[keep], rows]).astype(np.float32)
            labels = np.concatenate([self.labels[keep], np.full(len(rows), index, np.int64)])
            return Enrolment(self.names, features, labels)
        if index > len(self.names):
            raise InputError(f"person index {index}: {len(self.names)} enrolled, the next is "
                             f"{len(self.names)}")
        name = name or f"person{index}"
        if name in self.names:
            raise InputError(f"{name!r} is already enrolled")
        return self.add(name, rows)

    def remove_at(self, index: int) -> Enrolment:
        """This enrolment without person ``index`` (the later ones move down one)."""
        if not 0 <= index < len(self.names):
            raise InputError(f"person index {index}: {len(self.names)} enrolled")
        return self.remove(self.names[index])

    def remove(self, name: str) -> Enrolment:
        if name not in self.names:
            raise InputError(f"{name!r} is not enrolled (enrolled: {', '.join(self.names) or 'nobody'})")
        index = self.names.index(name)
        keep = self.labels != index
        labels = self.labels[keep]
        return Enrolment(tuple(n for n in self.names if n != name), self.features[keep],
                         np.where(labels > index, labels - 1, labels))

    def recogniser(self) -> tuple[models.PersonModels, models.Rejection]:
        """The person models and the stranger fit for these people."""
        person_models = models.fit(self.features, self.labels, self.names)
        scores = models.impostor_scores(self.features, self.labels, len(self.names))
        return person_models, models.Rejection.from_scores(scores)


EMPTY = Enrolment((), np.empty((0, 0), np.float32), np.empty(0, np.int64))


def save(enrolment: Enrolment, path: Path) -> None:
    """Write ``enrolment`` to ``path`` (mode 0600, atomically)."""
    meta = json.dumps({"format": FORMAT, "names": list(enrolment.names)})
    folder = path.parent if str(path.parent) else Path(".")
    try:
        handle, temporary = tempfile.mkstemp(prefix=f".{path.name}.", dir=folder)
    except OSError as exc:
        raise OutputError(f"{path}: {exc.strerror}") from exc
    try:
        os.fchmod(handle, FILE_MODE)
        with os.fdopen(handle, "wb") as stream:
            np.savez(stream, meta=np.array(meta), features=enrolment.features, labels=enrolment.labels)
        os.replace(temporary, path)
    except OSError as exc:
        Path(temporary).unlink(missing_ok=True)
        raise OutputError(f"{path}: {exc.strerror}") from exc


def erase(path: Path) -> None:
    """Overwrite the enrolment file with zeros, flush it to disk and delete it."""
    try:
        size = path.stat().st_size
        with path.open("r+b") as stream:
            stream.write(b"\0" * size)
            stream.flush()
            os.fsync(stream.fileno())
        path.unlink()
    except OSError as exc:
        raise OutputError(f"{path}: {exc.strerror}") from exc


def load(path: Path, label: str = "--model") -> Enrolment:
    """Read an enrolment file; a missing or foreign file is an InputError naming it."""
    try:
        with np.load(path, allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
            features, labels = data["features"], data["labels"]
    except FileNotFoundError as exc:
        raise InputError(f"{label} {path}: no such file") from exc
    except (OSError, ValueError, KeyError) as exc:
        raise InputError(f"{label} {path}: not a visitor enrolment file ({exc})") from exc
    if meta.get("format") != FORMAT:
        raise InputError(f"{label} {path}: format {meta.get('format')!r}, expected {FORMAT!r}")
    names = tuple(meta["names"])
    if len(features) != len(labels) or (len(labels) and labels.max() >= len(names)):
        raise InputError(f"{label} {path}: features and names disagree")
    return Enrolment(names, features.astype(np.float32), labels.astype(np.int64))
