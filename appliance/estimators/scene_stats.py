"""``scene_stats``: per-channel mean brightness and the frame rate of a camera.

The trivial estimator that proves the path from device to registers end to end.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from appliance.estimator import Estimator, EstimatorContext, OutputSpec, Result, Status
from appliance.validate import bounded
from drivers.samples import DeviceKind, Frame, Sample


@dataclass(frozen=True, slots=True)
class SceneStatsParams:
    stride: int = bounded(4, low=1, high=64, help="use every stride-th pixel in x and y")
    dark_level: float = bounded(8.0, low=0.0, high=255.0,
                                help="mean grey level (DN) below which the scene counts as dark")


class SceneStats(Estimator):
    type_name = "scene_stats"
    inputs = {"camera": DeviceKind.CAMERA}
    outputs = (
        OutputSpec("mean_r", "DN", "float32", 0.0, 255.0, "mean red level (8-bit counts)"),
        OutputSpec("mean_g", "DN", "float32", 0.0, 255.0, "mean green level (8-bit counts)"),
        OutputSpec("mean_b", "DN", "float32", 0.0, 255.0, "mean blue level (8-bit counts)"),
        OutputSpec("frame_rate", "Hz", "float32", 0.0, 1000.0,
                   "camera frame rate over the last frames seen"),
        OutputSpec("frame_sequence", "", "uint32", 0, 2**32 - 1, "sequence number of the frame"),
    )
    Params = SceneStatsParams

    def __init__(self, params: SceneStatsParams, context: EstimatorContext) -> None:
        super().__init__(params, context)
        self._history: deque[tuple[int, float]] = deque(maxlen=32)

    def _estimate(self, inputs: Mapping[str, Sample | None], now: float) -> Result:
        frame = inputs["camera"]
        assert isinstance(frame, Frame)
        s = self.params.stride
        pixels = frame.image[::s, ::s]
        if pixels.ndim == 2:
            grey = float(pixels.mean())
            b = g = r = grey
        else:
            b, g, r = (float(v) for v in pixels.reshape(-1, pixels.shape[-1]).mean(axis=0)[:3])
        self._history.append((frame.sequence, frame.timestamp))
        rate = self._frame_rate()
        level = (r + g + b) / 3.0
        status = Status.VALID if level >= self.params.dark_level else Status.NOT_VISIBLE
        return Result(
            values={"mean_r": r, "mean_g": g, "mean_b": b, "frame_rate": rate,
                    "frame_sequence": frame.sequence % 2**32},
            status=status,
            quality=1.0 if status == Status.VALID else 0.0,
            data_time=frame.timestamp,
        )

    def _frame_rate(self) -> float:
        if len(self._history) < 2:
            return 0.0
        (seq0, t0), (seq1, t1) = self._history[0], self._history[-1]
        if t1 <= t0:
            return 0.0
        return float(np.clip((seq1 - seq0) / (t1 - t0), 0.0, 1000.0))
