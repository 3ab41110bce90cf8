"""Replay a daemon recording step by step: each estimator fed exactly the inputs each of its
recorded steps used, in order, and its results compared with the ones the daemon published.

A daemon recording holds ``/results/<estimator>``, one message a published result, naming the
samples its step was handed (device, sequence, capture time; a tracker's batch in full) and the
loop time it ran at; the images come from the recording's image topics (lossless, so the same
pixels), with the calibration recorded before them. A result input (``light = "illumination"``)
is the replayed result of the other estimator's step it names. Steps whose inputs the recording
lacks (dropped by a full queue, or taken before the recording started) are counted, not run.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from appliance import config as config_module
from appliance.clock import SimClock
from appliance.errors import InputError
from appliance.estimator import Estimator, EstimatorContext, Result, Status, estimator_class
from appliance.recording.mcap_file import (
    Message,
    Recording,
    decode_image,
    decode_intrinsics,
)
from drivers.samples import Frame, StereoCalibration, StereoFrame, TrackerBatch, TrackerRecord

# a value matches when |live - replayed| <= RELATIVE * max(1, |live|): float32 registers carry
# about 7 significant digits; a replay that differs below them publishes the same registers
RELATIVE = 1e-6


@dataclass
class StepFigures:
    """One estimator's replay: steps run, results equal (every value bit for bit), within the
    tolerance, different (the first one described), steps not run (inputs missing), and where
    the recording starts in the live steps and how many of them it dropped (either leaves a
    replayed estimator with another state than the live one)."""

    steps: int = 0
    equal: int = 0
    within: int = 0
    differ: int = 0
    missing: int = 0
    first_difference: str = ""
    first_step: int = 0  # the live step the recording starts at (1: from start-up)
    gaps: int = 0  # live steps between the first and the last that the recording dropped
    results: list[Result | None] = field(default_factory=list, repr=False)


def _record(item: Mapping[str, Any]) -> TrackerRecord:
    return TrackerRecord(item["station"], tuple(item["position"]), item["timestamp"],
                         None if item["quaternion"] is None else tuple(item["quaternion"]),
                         None if item["euler_deg"] is None else tuple(item["euler_deg"]),
                         item["status"], item["units"])


class Inputs:
    """The recorded samples by (device, capture time in ns): frames and stereo pairs with the
    calibration recorded before them, decoded when a step asks for them."""

    def __init__(self, recording: Recording, wanted: set[tuple[str, int]]) -> None:
        self.frames: dict[tuple[str, int], dict[str, tuple[Message, Any]]] = {}
        calibrations: dict[str, Any] = {}
        topics = {t for info in recording.devices.values() for t in info["topics"]
                  if not t.endswith(("/raw", "/records"))}
        for message in recording.messages(topics):
            parts = message.topic.strip("/").split("/")
            device, side = parts[0], parts[1] if len(parts) == 3 else ""
            if parts[-1] == "calibration":
                calibrations[f"{device}/{side}"] = decode_intrinsics(message)
            elif (device, message.log_time_ns) in wanted:
                self.frames.setdefault((device, message.log_time_ns), {})[side] = (
                    message, calibrations.get(f"{device}/{side}"))

    def sample(self, described: Mapping[str, Any]) -> Any:
        """The sample a step used, or None when the recording lacks it."""
        if "records" in described:
            latest = {int(k): _record(v) for k, v in described["latest"].items()}
            return TrackerBatch(tuple(_record(r) for r in described["records"]), latest,
                                described["time"], described["sequence"], described["dropped"])
        sides = self.frames.get((described["device"], round(described["time"] * 1e9)))
        if sides is None:
            return None
        if "" in sides:
            message, calibration = sides[""]
            return Frame(decode_image(message), described["time"], described["sequence"],
                         calibration[0] if calibration else None)
        if "left" not in sides or "right" not in sides or sides["right"][1] is None:
            return None
        intrinsics, baseline = sides["right"][1]
        return StereoFrame(decode_image(sides["left"][0]), decode_image(sides["right"][0]),
                           described["time"], described["sequence"],
                           StereoCalibration(intrinsics, baseline))


def recorded_steps(recording: Recording) -> dict[str, list[dict[str, Any]]]:
    """Estimator -> its recorded results in the order its steps ran."""
    steps: dict[str, list[dict[str, Any]]] = {}
    for message in recording.messages():
        if message.topic.startswith("/results/") and message.schema == "fieldsense.Result":
            item = json.loads(message.data)
            steps.setdefault(item["estimator"], []).append(item)
    return steps


def compare(live: Mapping[str, Any], replayed: Result | None) -> tuple[str, str]:
    """("equal" | "within" | "differ", why) of a replayed result against the live one."""
    if replayed is None:
        return "differ", "the replayed step gave no result"
    if replayed.status.name != live["status"]:
        return "differ", f"status {replayed.status.name} != live {live['status']}"
    if replayed.data_time != live["data_time"]:
        return "differ", f"data time {replayed.data_time} != live {live['data_time']}"
    values = {k: (v if not isinstance(v, float) or math.isfinite(v) else None)
              for k, v in replayed.values.items()}
    if set(values) != set(live["values"]):
        return "differ", "other values"
    worst, name = 0.0, ""
    for key, number in live["values"].items():
        other = values[key]
        if number is None or other is None:
            if number is not other:
                return "differ", f"{key}: {other} != live {number}"
            continue
        error = abs(float(other) - float(number)) / max(1.0, abs(float(number)))
        if error > worst:
            worst, name = error, key
    if worst == 0.0:
        return "equal", ""
    if worst <= RELATIVE:
        return "within", f"{name}: relative {worst:.1e}"
    return "differ", f"{name}: relative difference {worst:.1e} (live {live['values'][name]})"


def replay_steps(path: str | Path) -> dict[str, StepFigures]:
    """Every recorded estimator's steps replayed with their recorded inputs (see the module
    docstring); per estimator its figures."""
    recording = Recording(path)
    if not recording.config_toml:
        raise InputError(f"{path}: the recording holds no config")
    config = config_module.loads(recording.config_toml, source=f"{path} (its config)",
                                 check_devices=False)
    steps = recorded_steps(recording)
    if not steps:
        raise InputError(f"{path}: no /results/<estimator> topics (not a daemon recording)")
    wanted = {(d["device"], round(d["time"] * 1e9)) for items in steps.values() for item in items
              for d in item["inputs"].values() if d and "device" in d and "records" not in d}
    inputs = Inputs(recording, wanted)
    clock = SimClock(epoch=recording.first_log_time_ns() / 1e9)
    figures: dict[str, StepFigures] = {}
    for name, spec in config.estimators.items():  # config order: result inputs come first
        if name not in steps:
            continue
        context = EstimatorContext(name, config.site, clock, spec.rate_hz)
        estimator = estimator_class(spec.type)(spec.params, context)
        try:
            figures[name] = _replay_one(estimator, steps[name], inputs, figures)
        finally:
            estimator.close()
    return figures


def _replay_one(estimator: Estimator, items: list[dict[str, Any]], inputs: Inputs,
                done: Mapping[str, StepFigures]) -> StepFigures:
    figures = StepFigures()
    numbers = [item.get("step", 0) for item in items]
    if numbers and numbers[0]:
        figures.first_step = numbers[0]
        figures.gaps = numbers[-1] - numbers[0] + 1 - len(numbers)
    for item in items:
        handed: dict[str, Any] = {}
        complete = True
        for role, described in item["inputs"].items():
            if described is None:
                handed[role] = None
            elif "device" in described:
                handed[role] = inputs.sample(described)
                complete = complete and handed[role] is not None
            else:  # a result input: the replayed result of that step of the other estimator
                other, index = done.get(described["estimator"]), described["index"]
                if index is None or other is None or index >= len(other.results):
                    handed[role] = None
                    complete = complete and described["data_time"] is None
                else:
                    handed[role] = other.results[index]
        if not complete:
            figures.missing += 1
            figures.results.append(None)
            continue
        try:
            result = estimator.step(handed, item["now"])
        except Exception as exc:  # as the loop does: an error result
            result = Result({}, Status.ERROR, 0.0, None, f"{type(exc).__name__}: {exc}")
        figures.results.append(result)
        figures.steps += 1
        verdict, why = compare(item, result)
        setattr(figures, verdict, getattr(figures, verdict) + 1)
        if verdict == "differ" and not figures.first_difference:
            figures.first_difference = f"step {figures.steps} (data time {item['data_time']}): {why}"
    return figures
