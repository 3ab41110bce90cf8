"""Gesture recordings as CSV files: ``time_s,station,x_cm,y_cm,z_cm`` and optionally
``azimuth_deg,elevation_deg,roll_deg`` (the sensor's orientation), one row per station per time.
A training folder holds ``<label>/<name>.csv``, one gesture instance per file."""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from appliance.errors import InputError
from drivers.arm_trial import EULER, PARTS, REQUIRED, write_trial

__all__ = ["Trial", "TrialError", "parse_stations", "read_folder", "read_trial", "write_trial"]

DEFAULT_STATIONS = {"torso": 1, "shoulder": 2, "elbow": 3, "wrist": 4}


class TrialError(InputError):
    """A gesture file that cannot be read; the message names the file and line."""


def parse_stations(text: str) -> dict[str, int]:
    """``"torso=1,shoulder=2,elbow=3,wrist=4"`` -> mapping (torso may be left out)."""
    mapping: dict[str, int] = {}
    for part in filter(None, (p.strip() for p in text.split(","))):
        name, _, number = part.partition("=")
        if name not in PARTS or not number.strip().isdigit():
            raise ValueError(f"station mapping {part!r}: expected part=number with part in {PARTS}")
        mapping[name] = int(number)
    missing = [p for p in PARTS[1:] if p not in mapping]
    if missing:
        raise ValueError(f"station mapping {text!r}: missing {', '.join(missing)}")
    return mapping


@dataclass(frozen=True, slots=True)
class Trial:
    """A recording: ``times`` (n,) s, ``positions`` (n, 4, 3) cm in PARTS order (torso NaN when
    absent), ``torso_quaternion`` (n, 4) w,x,y,z or None."""

    path: str
    times: np.ndarray
    positions: np.ndarray
    torso_quaternion: np.ndarray | None


def read_trial(path: str | Path, stations: dict[str, int] | None = None) -> Trial:
    stations = stations or DEFAULT_STATIONS
    part_of = {number: PARTS.index(part) for part, number in stations.items()}
    trial = _positions_only(path, part_of, "torso" in stations)
    if trial is not None:
        return trial
    rows: dict[float, dict[int, tuple[list[float], list[float] | None]]] = {}
    try:
        with open(path, newline="", encoding="utf-8") as handle:
            reader = csv.DictReader(handle)
            header = reader.fieldnames or []
            missing = [c for c in REQUIRED if c not in header]
            if missing:
                raise TrialError(f"{path}:1: missing column(s) {', '.join(missing)}; "
                                 f"need {','.join(REQUIRED)}")
            has_euler = all(c in header for c in EULER)
            for row in reader:
                line = reader.line_num
                try:
                    t, station = float(row["time_s"]), int(row["station"])
                    xyz = [float(row[c]) for c in REQUIRED[2:]]
                    euler = [float(row[c]) for c in EULER] if has_euler and row.get(EULER[0]) else None
                except (TypeError, ValueError) as exc:
                    raise TrialError(f"{path}:{line}: not a number ({exc})") from None
                if not all(math.isfinite(v) for v in (t, *xyz, *(euler or ()))):
                    raise TrialError(f"{path}:{line}: not a finite number (NaN or infinity)")
                if station in part_of:
                    rows.setdefault(round(t, 6), {})[part_of[station]] = (xyz, euler)
    except OSError as exc:
        raise TrialError(f"{path}: {exc.strerror}") from exc
    except (UnicodeDecodeError, csv.Error) as exc:
        raise TrialError(f"{path}: not a CSV text file ({exc})") from exc
    return _assemble(str(path), rows, "torso" in stations)


def _positions_only(path: str | Path, part_of: dict[int, int], has_torso: bool) -> Trial | None:
    """A clean positions-only file parsed in one numpy call and placed by array indexing (a
    recording of a few hundred rows in well under a millisecond; a station repeated at one time:
    the last row, as the line-by-line reader); None for anything else, which the line-by-line
    reader then reads or names the bad line of."""
    try:
        with open(path, encoding="utf-8") as handle:
            if handle.readline().strip() != ",".join(REQUIRED):
                return None
            data = np.loadtxt(handle, delimiter=",", ndmin=2)
    except (OSError, UnicodeDecodeError, ValueError):
        return None
    if data.shape[1] != len(REQUIRED) or not np.isfinite(data).all() or \
            not np.array_equal(data[:, 1], np.round(data[:, 1])):
        return None
    times, slot = np.unique(np.round(data[:, 0], 6), return_inverse=True)
    positions = np.full((len(times), len(PARTS), 3), np.nan)
    present = np.zeros((len(times), len(PARTS)), bool)
    station = data[:, 1].astype(int)
    for number, part in part_of.items():
        rows = np.flatnonzero(station == number)
        positions[slot[rows], part] = data[rows, 2:5]  # repeated slots: numpy keeps the last
        present[slot[rows], part] = True
    needed = [1, 2, 3] + ([0] if has_torso else [])
    keep = present[:, needed].all(axis=1)
    if keep.sum() < 4:
        raise TrialError(f"{path}: fewer than 4 time steps with every station present")
    return Trial(str(path), times[keep], positions[keep], None)


def _assemble(path: str, rows: dict, has_torso: bool) -> Trial:
    needed = {1, 2, 3} | ({0} if has_torso else set())
    times = sorted(t for t, parts in rows.items() if needed <= set(parts))
    if len(times) < 4:
        raise TrialError(f"{path}: fewer than 4 time steps with every station present")
    positions = np.full((len(times), 4, 3), np.nan)
    quats = np.full((len(times), 4), np.nan)
    for k, t in enumerate(times):
        for part, (xyz, euler) in rows[t].items():
            positions[k, part] = xyz
            if part == 0 and euler is not None:
                rotation = Rotation.from_euler("ZYX", euler, degrees=True).as_quat()
                quats[k] = [rotation[3], rotation[0], rotation[1], rotation[2]]
    torso_q = None if np.isnan(quats).any() else quats
    return Trial(path, np.array(times), positions, torso_q)


def read_folder(folder: str | Path, stations: dict[str, int] | None = None) -> dict[str, list[Trial]]:
    """``<label>/<name>.csv`` -> {label: trials}, labels sorted."""
    root = Path(folder)
    if not root.is_dir():
        raise TrialError(f"{root}: not a folder")
    out = {d.name: [read_trial(f, stations) for f in sorted(d.glob("*.csv"))]
           for d in sorted(root.iterdir()) if d.is_dir()}
    out = {label: trials for label, trials in out.items() if trials}
    if not out:
        raise TrialError(f"{root}: no <label>/<name>.csv files")
    return out
