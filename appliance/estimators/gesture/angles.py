"""Four arm angles from the torso, shoulder, elbow and wrist positions (paper 04, section 2).

Body frame: x forward, y toward the gesturing arm's side, z down (a FASTRAK's own axes when the
transmitter faces the person's front). The torso sensor's orientation gives that frame when it
is known; otherwise the tracker frame is used, mapped by ``frame`` (rows = body axes in tracker
coordinates, see :func:`frame_from_axes`).

The angles, degrees:
  0 ``shoulder_lift``  } the shoulder swing that takes "arm pointing forward" to the upper arm's
  1 ``shoulder_side``  } direction, as a rotation vector (its two non-zero components: about the
                         body's y and z axes). Continuous everywhere but straight back.
                         Arm hanging: (-90, 0); forward: (0, 0); sideways out: (0, 90); up: (90, 0).
  2 ``shoulder_twist`` rotation of the forearm about the upper arm, from the swung body "up",
                       scaled by sin(elbow) so it fades out as the arm straightens (and the twist
                       loses its meaning).
  3 ``elbow``          elbow flexion: 0 straight, 90 at a right angle.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

ANGLE_NAMES = ("shoulder_lift", "shoulder_side", "shoulder_twist", "elbow")
POSITION_NAMES = ("elbow_x", "elbow_y", "elbow_z", "wrist_x", "wrist_y", "wrist_z")
FEATURE_NAMES = ANGLE_NAMES + POSITION_NAMES
AXIS_NAMES = {"x": 0, "y": 1, "z": 2}


def frame_from_axes(text: str) -> np.ndarray:
    """``"forward,side,down"`` in tracker axes, e.g. ``"x,y,z"`` (FASTRAK) or ``"-z,x,-y"``
    (a Kinect facing the person, mirrored skeleton) -> 3x3 matrix, body = M @ tracker."""
    parts = [p.strip() for p in text.split(",")]
    if len(parts) != 3:
        raise ValueError(f"frame {text!r}: expected three axes like x,y,z or -z,x,-y")
    rows = []
    for part in parts:
        sign = -1.0 if part.startswith("-") else 1.0
        name = part.lstrip("+-")
        if name not in AXIS_NAMES:
            raise ValueError(f"frame {text!r}: {part!r} is not an axis (x, y, z with an optional sign)")
        row = np.zeros(3)
        row[AXIS_NAMES[name]] = sign
        rows.append(row)
    matrix = np.array(rows)
    if abs(np.linalg.det(matrix) - 1.0) > 1e-9:
        raise ValueError(f"frame {text!r}: the axes must form a right-handed frame")
    return matrix


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def torso_rotation(torso_quaternion: np.ndarray | Rotation) -> Rotation:
    """Tracker -> body rotation(s) from (n, 4) torso quaternions (w, x, y, z); a Rotation from
    here passes through, so callers that need it several times convert once."""
    if isinstance(torso_quaternion, Rotation):
        return torso_quaternion
    q = np.asarray(torso_quaternion, float)
    return Rotation.from_quat(q[:, [1, 2, 3, 0]]).inv()  # from_quat: sensor -> tracker


def to_body(vectors: np.ndarray, torso_quaternion: np.ndarray | Rotation | None,
            frame: np.ndarray) -> np.ndarray:
    """(n, 3) tracker-frame vectors in the body frame."""
    if torso_quaternion is None:
        return vectors @ frame.T
    return torso_rotation(torso_quaternion).apply(vectors)


def arm_angles(positions: np.ndarray, torso_quaternion: np.ndarray | Rotation | None = None,
               frame: np.ndarray | None = None) -> np.ndarray:
    """(n, 4, 3) positions of torso, shoulder, elbow, wrist -> (n, 4) angles in degrees."""
    positions = np.asarray(positions, float)
    frame = np.eye(3) if frame is None else frame
    upper = _unit(to_body(positions[:, 2] - positions[:, 1], torso_quaternion, frame))
    fore = _unit(to_body(positions[:, 3] - positions[:, 2], torso_quaternion, frame))
    sin_swing = np.hypot(upper[:, 1], upper[:, 2])
    swing = np.arctan2(sin_swing, upper[:, 0])
    scale = np.where(sin_swing > 1e-9, swing / np.maximum(sin_swing, 1e-12), 1.0)
    rotvec = np.stack([np.zeros(len(upper)), -upper[:, 2] * scale, upper[:, 1] * scale], axis=1)
    reference = Rotation.from_rotvec(rotvec).apply(np.array([0.0, 0.0, -1.0]))
    fore_across = fore - np.sum(fore * upper, axis=1, keepdims=True) * upper
    twist = np.arctan2(np.sum(np.cross(reference, fore_across) * upper, axis=1),
                       np.sum(reference * fore_across, axis=1))
    elbow = np.arccos(np.clip(np.sum(upper * fore, axis=1), -1.0, 1.0))
    return np.degrees(np.stack([rotvec[:, 1], rotvec[:, 2], twist * np.sin(elbow), elbow], axis=1))


def hang_angle(positions: np.ndarray, torso_quaternion: np.ndarray | Rotation | None = None,
               frame: np.ndarray | None = None) -> np.ndarray:
    """(n,) degrees between the upper arm and straight down (0: arm hanging)."""
    frame = np.eye(3) if frame is None else frame
    upper = _unit(to_body(np.asarray(positions, float)[:, 2] - positions[:, 1], torso_quaternion, frame))
    return np.degrees(np.arccos(np.clip(upper[:, 2], -1.0, 1.0)))


def arm_positions(positions: np.ndarray, torso_quaternion: np.ndarray | Rotation | None = None,
                  frame: np.ndarray | None = None) -> np.ndarray:
    """(n, 4, 3) positions -> (n, 6): elbow and wrist relative to the shoulder in the body frame, in
    percent of the arm's length (upper arm + forearm, per sample): free of body size and of the
    angles' singular poses (what the DTW peer compares, normalised)."""
    positions = np.asarray(positions, float)
    frame = np.eye(3) if frame is None else frame
    upper = to_body(positions[:, 2] - positions[:, 1], torso_quaternion, frame)
    wrist = to_body(positions[:, 3] - positions[:, 1], torso_quaternion, frame)
    length = np.linalg.norm(upper, axis=1) + np.linalg.norm(positions[:, 3] - positions[:, 2], axis=1)
    return 100.0 * np.concatenate([upper, wrist], axis=1) / np.maximum(length, 1e-9)[:, None]


def arm_features(positions: np.ndarray, torso_quaternion: np.ndarray | Rotation | None = None,
                 frame: np.ndarray | None = None) -> np.ndarray:
    """(n, 4, 3) positions -> (n, 10) FEATURE_NAMES: the four angles (deg), then arm_positions (%)."""
    if torso_quaternion is not None:
        torso_quaternion = torso_rotation(torso_quaternion)
    return np.concatenate([arm_angles(positions, torso_quaternion, frame),
                           arm_positions(positions, torso_quaternion, frame)], axis=1)


# -- one pose at a time (the live estimator's step: plain floats, no array set-up per sample) ------
Vector = tuple[float, float, float]


def quaternion_frame(quaternion: tuple[float, float, float, float]) -> tuple[Vector, Vector, Vector]:
    """A torso sensor's (w, x, y, z) -> the rows of the tracker -> body matrix (as ``torso_rotation``:
    the transpose of the sensor's rotation; the quaternion need not be unit length)."""
    w, x, y, z = (float(c) for c in quaternion)
    n = w * w + x * x + y * y + z * z
    if not n > 0.0:
        raise ValueError(f"torso quaternion {quaternion} has no length")
    s = 2.0 / n
    return ((1 - s * (y * y + z * z), s * (x * y + w * z), s * (x * z - w * y)),
            (s * (x * y - w * z), 1 - s * (x * x + z * z), s * (y * z + w * x)),
            (s * (x * z + w * y), s * (y * z - w * x), 1 - s * (x * x + y * y)))


def _rotate(frame, v: Vector) -> Vector:
    return tuple(r[0] * v[0] + r[1] * v[1] + r[2] * v[2] for r in frame)


def _dot(a: Vector, b: Vector) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _cross(a: Vector, b: Vector) -> Vector:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _scaled(v: Vector, k: float) -> Vector:
    return (v[0] * k, v[1] * k, v[2] * k)


def pose_features(shoulder: Vector, elbow: Vector, wrist: Vector, frame) -> tuple[list[float], float]:
    """One pose (tracker-frame positions, cm) -> (``arm_features`` as a list of 10 floats, ``hang_angle``
    deg), the same numbers as the array functions for one sample; ``frame``: 3 rows, tracker -> body
    (``frame_from_axes`` or ``quaternion_frame``)."""
    upper_b = _rotate(frame, (elbow[0] - shoulder[0], elbow[1] - shoulder[1], elbow[2] - shoulder[2]))
    fore_t = (wrist[0] - elbow[0], wrist[1] - elbow[1], wrist[2] - elbow[2])
    wrist_b = _rotate(frame, (wrist[0] - shoulder[0], wrist[1] - shoulder[1], wrist[2] - shoulder[2]))
    upper_len, fore_len = math.sqrt(_dot(upper_b, upper_b)), math.sqrt(_dot(fore_t, fore_t))
    upper = _scaled(upper_b, 1.0 / max(upper_len, 1e-12))
    fore = _scaled(_rotate(frame, fore_t), 1.0 / max(fore_len, 1e-12))
    sin_swing = math.hypot(upper[1], upper[2])
    swing = math.atan2(sin_swing, upper[0])
    scale = swing / max(sin_swing, 1e-12) if sin_swing > 1e-9 else 1.0
    rotvec = (0.0, -upper[2] * scale, upper[1] * scale)
    reference = _rodrigues(rotvec, (0.0, 0.0, -1.0))
    along = _dot(fore, upper)
    across = (fore[0] - along * upper[0], fore[1] - along * upper[1], fore[2] - along * upper[2])
    twist = math.atan2(_dot(_cross(reference, across), upper), _dot(reference, across))
    bend = math.acos(min(1.0, max(-1.0, _dot(upper, fore))))
    percent = 100.0 / max(upper_len + fore_len, 1e-9)
    features = [math.degrees(rotvec[1]), math.degrees(rotvec[2]), math.degrees(twist * math.sin(bend)),
                math.degrees(bend), *(c * percent for c in upper_b), *(c * percent for c in wrist_b)]
    return features, math.degrees(math.acos(min(1.0, max(-1.0, upper[2]))))


def _rodrigues(rotvec: Vector, v: Vector) -> Vector:
    """v rotated by the rotation vector (radians)."""
    angle = math.sqrt(_dot(rotvec, rotvec))
    if angle < 1e-12:
        return v
    k = _scaled(rotvec, 1.0 / angle)
    c, s = math.cos(angle), math.sin(angle)
    kv, kxv = _dot(k, v), _cross(k, v)
    x, y, z = (v[i] * c + kxv[i] * s + k[i] * kv * (1.0 - c) for i in range(3))
    return x, y, z
