"""Continuous-stream score of the live gesture estimator (``fieldsense bench gesture --stream``).

For each real set, one subject is held out and a model is trained on the set's other subjects as
``gesture train`` does. The held-out subject's trials (known gestures, and for MSR Action3D its
non-arm actions) are spliced in a shuffled order into one recording: each trial is moved so its
torso continues where the last one stopped, joined by a 1.5 s minimum-jerk move of the arm from the
last trial's end pose to the next one's first pose (the performers' own rest poses as recorded)
and a rest of 1 s there; the recording ends with 1 s at rest. The recording is played by the
FASTRAK emulator on a pty at 120 records/s (4 stations: 30 cycles/s) in real time, read by the
real driver, and the estimator is stepped on every batch (``offline``: the recording's cycles are
stepped straight in, no emulator and no waiting). A detection is the estimator's gesture count
going up; it matches a known trial when its end time falls inside the trial's span, the move
after it or 1 s later (the segmenter ends a gesture once the arm has come to rest, which a trial
recorded without a rest at its end reaches only after that move). Scored: precision (matched
detections of the right label / detections not ``unknown``), recall (known trials detected with
the right label / known trials), label accuracy of the matched detections, F1, and the non-arm
actions and splices that gave a detection other than ``unknown``.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from appliance.harness.gesture_training import KINECT_FRAME
from appliance.progress import show as show_progress
from simulator.fastrak import StationPose

RATE_HZ = 120.0  # records a second, all stations (FASTRAK standard)
BLEND_S, REST_S, SLACK_S = 1.5, 1.0, 1.0


def splice(trials: list[tuple[str, np.ndarray, np.ndarray]], seed: int = 0
           ) -> tuple[np.ndarray, np.ndarray, list[tuple[float, float, str]]]:
    """[(label, times (n,), positions (n, 4, 3))] -> one recording at 30 cycles/s (times,
    positions) and the spans (start, end, label) of the trials in it, in a shuffled order: each
    trial moved so the torso continues where the last one stopped, joined to it by a ``BLEND_S``
    minimum-jerk move of the arm from the last trial's end pose to its first pose and ``REST_S``
    there; the recording ends with ``REST_S`` at the last trial's end pose."""
    order = np.random.default_rng(seed).permutation(len(trials))
    dt = 4.0 / RATE_HZ
    u = np.linspace(0.0, 1.0, int(BLEND_S / dt))[:, None, None]
    jerk = 10 * u**3 - 15 * u**4 + 6 * u**5
    rest_steps = int(REST_S / dt)
    chunks, spans, t0 = [], [], 0.0
    last: np.ndarray | None = None
    for k in order:
        label, times, positions = trials[k]
        grid = np.arange(times[0], times[-1], dt)
        moved = np.stack([np.stack([np.interp(grid, times, positions[:, s, c]) for c in range(3)], axis=-1)
                          for s in range(4)], axis=1)
        if last is not None:
            moved = moved - moved[0, 0] + last[0]  # the torso continues where it stopped
            chunks += [last + jerk * (moved[0] - last), np.repeat(moved[:1], rest_steps, axis=0)]
            t0 += (len(jerk) + rest_steps) * dt
        spans.append((t0, t0 + len(grid) * dt, label))
        chunks.append(moved)
        t0 += len(grid) * dt
        last = moved[-1]
    chunks.append(np.repeat(chunks[-1][-1:], rest_steps, axis=0))  # the last gesture ends at rest
    positions = np.concatenate(chunks)
    return np.arange(len(positions)) * dt, positions, spans


class RecordingSource:
    """The recording as the emulator's pose source (stations 1-4, cm, no orientation); remembers
    the wall-clock time of stream time 0 so detections can be put on the recording's time axis."""

    def __init__(self, times: np.ndarray, positions: np.ndarray) -> None:
        self.times, self.positions = times, positions
        self.wall_at_zero: float | None = None
        self.done = False

    def __call__(self, t: float) -> dict[int, StationPose]:
        if self.wall_at_zero is None:
            self.wall_at_zero = time.time() - t
        k = round(t / (self.times[1] - self.times[0]))
        self.done = k >= len(self.times)
        p = self.positions[min(k, len(self.times) - 1)]
        return {s + 1: StationPose(tuple(float(v) for v in p[s])) for s in range(4)}


def stream_figures(sets: dict[str, tuple[Path, list[dict[str, Any]]]], false_reject: float,
                   report: list[str], offline: bool = False) -> dict[str, Any]:
    """Per set, its highest-numbered subject held out and played through the emulator in real
    time; ``offline``: every subject held out in turn, stepped straight into the estimator."""
    from appliance.harness.gesture_training import NON_ARM

    out: dict[str, Any] = {}
    for name, (_, items) in sets.items():
        subjects = sorted({i["subject"] for i in items})
        out[name] = {}
        for held in subjects if offline else subjects[-1:]:
            known = [i for i in items if i["label"] != NON_ARM and i["subject"] != held]
            show_progress(f"gesture stream {name}: training without subject {held}")
            model = _fold_model(known, false_reject)
            times, positions, spans = splice(_trials_of(items, held))
            detections = (step_through(model, times, positions) if offline
                          else _play(model, times, positions, name))
            row = {**score(spans, detections), "subject": held, "seconds": float(times[-1])}
            out[name][held] = row
            _report(name, row, report, offline)
    return out


def _fold_model(known: list[dict[str, Any]], false_reject: float):
    """A model of the training subjects' trials as ``gesture train`` makes it."""
    from appliance.estimators.gesture.exemplars import ExemplarSettings
    from appliance.estimators.gesture.model import ModelParams, fit_exemplar_model

    data: dict[str, list] = {}
    groups: dict[str, list[str]] = {}
    bodies: dict[str, list[float]] = {}
    for i in known:
        data.setdefault(i["label"], []).append(i["x"])
        groups.setdefault(i["label"], []).append(str(i["subject"]))
        bodies.setdefault(i["label"], []).append(i.get("body", 0.0))
    return fit_exemplar_model({k: np.array(v) for k, v in data.items()}, groups,
                              ModelParams(frame=KINECT_FRAME), ExemplarSettings(false_reject=false_reject),
                              bodies={k: np.array(v) for k, v in bodies.items()})


def _trials_of(items: list[dict[str, Any]], held: int) -> list[tuple[str, np.ndarray, np.ndarray]]:
    from appliance.estimators.gesture.trials import read_trial

    trials = []
    for i in items:
        if i["subject"] == held:
            trial = read_trial(i["path"])
            trials.append((i["label"], trial.times, trial.positions))
    return trials


def _estimator(model, folder: str, frame: str = KINECT_FRAME):
    from appliance.clock import RealClock
    from appliance.estimator import EstimatorContext
    from appliance.estimators.gesture.estimator import GestureEstimator, GestureParams

    model.save(f"{folder}/model.json")
    return GestureEstimator(GestureParams(model=f"{folder}/model.json", frame=frame,
                                          torso_orientation=False),
                            EstimatorContext("gesture", None, RealClock(), 30.0))


def step_through(model, times: np.ndarray, positions: np.ndarray,
                 frame: str = KINECT_FRAME) -> list[tuple[float, str]]:
    """Step the recording's cycles (tracker axes ``frame``) straight into the live estimator (no
    emulator, no waiting); (end time, label) of every gesture it reports."""
    from drivers.samples import TrackerBatch, TrackerRecord

    with tempfile.TemporaryDirectory() as folder:
        estimator = _estimator(model, folder, frame)
    found: list[tuple[float, str]] = []
    count = 0
    for k, t in enumerate(times):
        records = tuple(TrackerRecord(s + 1, tuple(float(v) for v in positions[k, s]), float(t), None)
                        for s in range(positions.shape[1]))
        result = estimator.step({"tracker": TrackerBatch(records, timestamp=float(t), sequence=k + 1)},
                                float(t))
        if result is not None and result.values["gesture_count"] > count:
            count = result.values["gesture_count"]
            found.append((float(t), estimator.labels[result.values["gesture"]]))
    return found


def _play(model, times: np.ndarray, positions: np.ndarray, name: str) -> list[tuple[float, str]]:
    """Play the recording through the emulator and the real driver into the live estimator;
    (end time on the recording's axis, label) of every gesture it reports."""
    from drivers import open_device
    from drivers.base import Supervision
    from simulator.fastrak import FastrakEmulator

    source = RecordingSource(times, positions)
    found: list[tuple[float, str]] = []
    with tempfile.TemporaryDirectory() as folder:
        estimator = _estimator(model, folder)
        emulator = FastrakEmulator(source, link=f"{folder}/tty", rate_hz=RATE_HZ).start()
        try:
            with open_device(f"fastrak://{emulator.path}?format=binary&units=cm",
                             supervision=Supervision(reconnect_after_s=0)) as tracker:
                tracker.read(timeout=5.0)
                count = 0
                while not source.done:
                    time.sleep(1.0 / 30.0)
                    batch = tracker.sample_for("bench")
                    if batch is None:
                        continue
                    result = estimator.step({"tracker": batch}, time.time())
                    if result is None:  # the same batch again: nothing new to step on
                        continue
                    values = result.values
                    if values["gesture_count"] > count:  # a gesture ended in this batch
                        count = values["gesture_count"]
                        found.append((batch.timestamp - (source.wall_at_zero or 0.0),
                                      estimator.labels[values["gesture"]]))
                    show_progress(f"gesture stream {name}: {len(found)} detections")
        finally:
            emulator.close()
    return found


def score(spans: list[tuple[float, float, str]], detections: list[tuple[float, str]]) -> dict[str, Any]:
    """Detections (end time, label) against trial spans (start, end, label; ``other``: not a
    gesture): each known span takes the first detection not ``unknown`` ending inside it, in the
    ``BLEND_S`` move after it (the segmenter ends a gesture at rest) or ``SLACK_S`` later."""
    from appliance.harness.gesture_training import NON_ARM

    named = [(t, label) for t, label in detections if label != "unknown"]
    used = [False] * len(named)
    matched = right = 0
    for start, end, label in spans:
        if label == NON_ARM:
            continue
        for k, (t, guess) in enumerate(named):
            if not used[k] and start <= t <= end + BLEND_S + SLACK_S:
                used[k] = True
                matched += 1
                right += guess == label
                break
    known = sum(label != NON_ARM for _, _, label in spans)
    non_arm = [(s, e) for s, e, label in spans if label == NON_ARM]
    after = BLEND_S + SLACK_S
    false_on_non_arm = sum(any(s <= t <= e + after for s, e in non_arm) for k, (t, _) in enumerate(named)
                           if not used[k])
    precision = right / len(named) if named else 0.0
    recall = right / known if known else 0.0
    return {"known": known, "detections": len(detections), "named": len(named), "matched": matched,
            "right": right, "precision": precision, "recall": recall,
            "label_accuracy": right / matched if matched else 0.0,
            "f1": 2 * precision * recall / (precision + recall) if precision + recall else 0.0,
            "non_arm": len(non_arm), "false_on_non_arm": false_on_non_arm,
            "unknown": len(detections) - len(named)}


def _report(name: str, s: dict[str, Any], report: list[str], offline: bool = False) -> None:
    how = ("stepped straight into the estimator" if offline
           else f"at {RATE_HZ:g} records/s through the FASTRAK emulator and driver")
    report.append(
        f"{name} continuous stream, subject {s['subject']} held out ({s['seconds']:.0f} s {how}): "
        f"{s['known']} known trials, "
        f"{s['non_arm']} non-arm actions; {s['detections']} detections ({s['unknown']} unknown); "
        f"precision {s['precision']:.3f}, recall {s['recall']:.3f}, label accuracy "
        f"{s['label_accuracy']:.3f} ({s['right']}/{s['matched']}), F1 {s['f1']:.3f}; named detections "
        f"on non-arm actions {s['false_on_non_arm']}")
