"""Enrolment crops of the kiosk simulator's synthetic identities, written as users' files."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from appliance.estimators.visitor import face
from simulator.kiosk import face_frame


def crops(identity: int, count: int, seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng((seed, identity))
    out = []
    while len(out) < count:
        frame = face_frame(identity, rng, 640, 480, 220.0)
        boxes = face.detect_faces(frame, 40)
        if boxes:
            out.append(face.face_crop(frame, boxes[0]))
    return out


def write_people(folder: Path, identities: list[int], count: int = 5, seed: int = 0) -> Path:
    """folder/person<i>/<n>.png crops for each identity; returns folder."""
    for identity in identities:
        person = folder / f"person{identity}"
        person.mkdir(parents=True, exist_ok=True)
        for n, crop in enumerate(crops(identity, count, seed)):
            cv2.imwrite(str(person / f"{n:02d}.png"), crop)
    return folder
