"""What devices deliver: frames, stereo pairs and tracker records (immutable)."""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np


class DeviceKind(StrEnum):
    CAMERA = "camera"
    STEREO = "stereo"
    TRACKER = "tracker"


@dataclass(frozen=True, slots=True)
class Intrinsics:
    """Pinhole intrinsics in pixels; ``distortion`` in OpenCV order, 4, 5, 8, 12 or 14 terms
    (k1 k2 p1 p2 [k3 [k4 k5 k6 [s1 s2 s3 s4 [tx ty]]]]); an OAK gives all 14."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    distortion: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)

    def matrix(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])


@dataclass(frozen=True, slots=True)
class StereoCalibration:
    """A rectified pair: both images share ``intrinsics``; the right camera sits ``baseline_m``
    metres along the left camera's +x axis."""

    intrinsics: Intrinsics
    baseline_m: float

    def projection_matrices(self) -> tuple[np.ndarray, np.ndarray]:
        """KITTI-style 3x4 projection matrices P0 (left) and P1 (right)."""
        k = self.intrinsics.matrix()
        p0 = np.hstack([k, np.zeros((3, 1))])
        p1 = np.hstack([k, np.array([[-self.intrinsics.fx * self.baseline_m], [0.0], [0.0]])])
        return p0, p1


@dataclass(frozen=True, slots=True)
class Frame:
    """One camera image: BGR ``uint8`` HxWx3 or grey HxW; ``timestamp`` epoch seconds."""

    image: np.ndarray
    timestamp: float
    sequence: int
    intrinsics: Intrinsics | None = None
    source: str = ""


@dataclass(frozen=True, slots=True)
class StereoFrame:
    """A synchronised, rectified left/right pair with its calibration."""

    left: np.ndarray
    right: np.ndarray
    timestamp: float
    sequence: int
    calibration: StereoCalibration
    source: str = ""


@dataclass(frozen=True, slots=True)
class TrackerRecord:
    """One station's record: position in ``units`` (cm or in), orientation as a unit
    quaternion (w, x, y, z) when the output list has one, Euler angles in degrees otherwise."""

    station: int
    position: tuple[float, float, float]
    timestamp: float
    quaternion: tuple[float, float, float, float] | None = None
    euler_deg: tuple[float, float, float] | None = None
    status: str = " "
    units: str = "cm"


@dataclass(frozen=True, slots=True)
class TrackerBatch:
    """The records that arrived since the previous read, oldest first, and the latest per station."""

    records: tuple[TrackerRecord, ...]
    latest: dict[int, TrackerRecord] = field(default_factory=dict)
    timestamp: float = 0.0
    sequence: int = 0
    dropped: int = 0


Sample = Frame | StereoFrame | TrackerBatch
