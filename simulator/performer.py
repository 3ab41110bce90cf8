"""A simulated person making the paper's eight one-arm gestures (paper 04, section 2), seen by
four tracker sensors: torso, right shoulder, right elbow, right wrist.

Tracker frame as a FASTRAK's: x forward (away from the transmitter), y right, z down; cm. Each
gesture is a list of key poses (directions of the upper arm and the forearm in the body frame)
joined by minimum-jerk moves. Persons differ in limb size, speed, style (key poses turned by a
few degrees, timing) and where and how turned they stand; every repetition varies a little more,
and the sensors add noise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from drivers.arm_trial import PAPER_GESTURES as GESTURES
from simulator.fastrak import StationPose

STATIONS = {"torso": 1, "shoulder": 2, "elbow": 3, "wrist": 4}

REST = ((0.05, 0.1, 1.0), (0.2, 0.05, 1.0))
FORWARD = ((1.0, 0.05, 0.05), (1.0, 0.0, 0.0))
RIGHT = ((0.05, 1.0, 0.05), (0.0, 1.0, 0.0))
LEFT_SHOULDER = ((0.6, -0.15, 0.8), (0.35, -1.0, -0.35))
# gesture -> key poses (upper arm direction, forearm direction), body frame (forward, right, down)
KEY_POSES: dict[str, tuple[tuple[tuple[float, ...], tuple[float, ...]], ...]] = {
    "stop": (REST, ((0.35, 0.15, 0.95), (0.25, 0.0, -1.0)), ((0.9, 0.1, 0.35), (1.0, 0.0, -0.2)), REST),
    "point_forward": (REST, FORWARD, REST),
    "point_right": (REST, RIGHT, REST),
    "move_closer": (REST, FORWARD, ((0.25, 0.45, 0.85), (0.35, -0.9, -0.3)), REST),
    "move_away": (REST, ((0.45, 0.85, 0.05), (0.6, -0.5, 0.65)), ((0.9, 0.35, 0.2), (0.75, 0.0, 0.7)), REST),
    "move_right": (REST, LEFT_SHOULDER, FORWARD, RIGHT, REST),
    "move_left": (REST, RIGHT, FORWARD, LEFT_SHOULDER, REST),
    "raise_hand": (REST, ((0.8, 0.3, -0.3), (0.7, 0.2, -0.6)), ((0.1, 0.2, -1.0), (0.05, 0.1, -1.0)), REST),
}


@dataclass(frozen=True, slots=True)
class Person:
    """One simulated performer: body size, speed, style and stance."""

    upper_arm_cm: float
    forearm_cm: float
    shoulder_offset_cm: tuple[float, float, float]  # torso sensor -> shoulder, body frame
    speed: float  # > 1: faster
    style_deg: float  # how far this person's key poses sit from the template
    stance_cm: tuple[float, float, float]  # torso sensor position in the tracker frame
    yaw_deg: float  # body turned about the vertical axis
    seed: int

    @classmethod
    def random(cls, index: int, seed: int = 0) -> Person:
        rng = np.random.default_rng([seed, index])
        size = rng.uniform(0.85, 1.15)
        return cls(upper_arm_cm=30.0 * size, forearm_cm=26.0 * size,
                   shoulder_offset_cm=(0.0, 18.0 * size, -22.0 * size),
                   speed=float(rng.uniform(0.8, 1.25)), style_deg=float(rng.uniform(4.0, 9.0)),
                   stance_cm=(float(rng.uniform(25, 45)), float(rng.uniform(-10, 10)), 0.0),
                   yaw_deg=float(rng.uniform(-20, 20)), seed=int(rng.integers(2**31)))


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _turn(v: np.ndarray, degrees: float, rng: np.random.Generator) -> np.ndarray:
    axis = _unit(rng.normal(size=3))
    return Rotation.from_rotvec(np.radians(degrees) * rng.normal() * axis).apply(_unit(np.asarray(v)))


@dataclass(frozen=True, slots=True)
class Take:
    """A sampled performance: ``times`` (n,) s; ``positions`` (n, 4, 3) cm for stations 1-4 in the
    tracker frame; ``quaternions`` (n, 4, 4) w,x,y,z; ``segments`` (label, start_s, end_s)."""

    times: np.ndarray
    positions: np.ndarray
    quaternions: np.ndarray
    segments: tuple[tuple[str, float, float], ...]


class Performer:
    """Makes takes of gestures for one person; ``rng`` varies every repetition."""

    def __init__(self, person: Person, noise_cm: float = 0.15) -> None:
        self.person = person
        self.noise_cm = noise_cm
        self.rng = np.random.default_rng(person.seed)
        style = np.random.default_rng(person.seed + 1)
        self.templates = {g: [(_turn(u, person.style_deg, style), _turn(f, person.style_deg, style))
                              for u, f in poses] for g, poses in KEY_POSES.items()}

    def _keys(self, gesture: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Key times (s from gesture start) and the (k, 3) upper arm / forearm directions."""
        poses = self.templates[gesture]
        uppers = np.array([_turn(u, 2.5, self.rng) for u, _ in poses])
        fores = np.array([_turn(f, 2.5, self.rng) for _, f in poses])
        uppers[0], fores[0] = _unit(np.array(REST[0])), _unit(np.array(REST[1]))
        uppers[-1], fores[-1] = uppers[0], fores[0]
        pace = self.person.speed * self.rng.uniform(0.9, 1.1)
        moves = self.rng.uniform(0.8, 1.2, len(poses) - 1) * 0.75 / pace
        return np.concatenate([[0.0], np.cumsum(moves)]), uppers, fores

    def take(self, gestures: list[str], rate_hz: float = 30.0, rest_s: tuple[float, float] = (0.8, 1.6),
             lead_s: float = 0.6) -> Take:
        """Perform ``gestures`` one after the other with rests between, sampled at ``rate_hz``."""
        key_t, key_u, key_f, segments = [0.0], [_unit(np.array(REST[0]))], [_unit(np.array(REST[1]))], []
        t = lead_s
        for gesture in gestures:
            if gesture not in KEY_POSES:
                raise ValueError(f"unknown gesture {gesture!r}; known: {', '.join(GESTURES)}")
            times, uppers, fores = self._keys(gesture)
            key_t += list(t + times)
            key_u += list(uppers)
            key_f += list(fores)
            segments.append((gesture, t, t + times[-1]))
            t += times[-1] + self.rng.uniform(*rest_s)
        key_t.append(t)
        key_u.append(key_u[-1])
        key_f.append(key_f[-1])
        times = np.arange(0.0, t, 1.0 / rate_hz)
        upper = self._interpolate(np.array(key_t), np.array(key_u), times)
        fore = self._interpolate(np.array(key_t), np.array(key_f), times)
        positions, quaternions = self._sensors(times, upper, fore)
        return Take(times, positions, quaternions, tuple(segments))

    @staticmethod
    def _interpolate(key_t: np.ndarray, keys: np.ndarray, times: np.ndarray) -> np.ndarray:
        """Minimum-jerk moves between consecutive key directions."""
        index = np.clip(np.searchsorted(key_t, times, side="right") - 1, 0, len(key_t) - 2)
        span = np.maximum(key_t[index + 1] - key_t[index], 1e-9)
        s = np.clip((times - key_t[index]) / span, 0.0, 1.0)[:, None]
        s = s**3 * (10 - 15 * s + 6 * s**2)
        return _unit((1 - s) * keys[index] + s * keys[index + 1])

    def _sensors(self, times: np.ndarray, upper: np.ndarray,
                 fore: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        p = self.person
        sway = np.stack([1.0 * np.sin(0.7 * times), 0.6 * np.sin(0.45 * times + 1.0), 0.0 * times], axis=1)
        body = Rotation.from_euler("z", p.yaw_deg, degrees=True)
        torso = np.asarray(p.stance_cm) + sway
        shoulder = torso + body.apply(np.asarray(p.shoulder_offset_cm))
        elbow = shoulder + body.apply(upper) * p.upper_arm_cm
        wrist = elbow + body.apply(fore) * p.forearm_cm
        positions = np.stack([torso, shoulder, elbow, wrist], axis=1)
        positions += self.rng.normal(0.0, self.noise_cm, positions.shape)
        w_last = body.as_quat()  # x, y, z, w
        quaternion = np.array([w_last[3], w_last[0], w_last[1], w_last[2]])
        quaternions = np.broadcast_to(quaternion, (len(times), 4, 4)).copy()
        return positions, quaternions


class StationSource:
    """A take as a FASTRAK emulator's pose source: the pose at time t, looping over the take."""

    def __init__(self, take: Take) -> None:
        self.take = take
        self.rate = (len(take.times) - 1) / (take.times[-1] - take.times[0])

    def __call__(self, t: float) -> dict[int, StationPose]:
        k = round(t * self.rate) % len(self.take.times)
        p, q = self.take.positions[k], self.take.quaternions[k]
        return {s + 1: StationPose(tuple(p[s]), tuple(q[s])) for s in range(4)}
