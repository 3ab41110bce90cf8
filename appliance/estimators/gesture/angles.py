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
