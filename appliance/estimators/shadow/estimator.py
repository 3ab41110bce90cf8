"""``shadow``: cast shadows told apart from moving objects on a camera, live.

Outputs the number of foreground objects, the object and shadow pixel fractions and, for the
largest ``TOP`` objects, the bounding box of the object alone and of the object with its cast
shadow (pixels; all zero when there is no such object). The latest CDnet label image
(0 background, 50 shadow, 255 object) is in ``Result.extra["labels"]`` every
``label_every``-th step; every step's, at the size it was segmented at, in
``extra["object_labels"]`` as an ``ObjectLabels`` (what the ``objects`` estimator tracks on; the
outputs do not publish it: it is no plain image).

With ``light = "<illumination estimator>"`` in its table it reads that estimator's latest valid
result: the expected shadow / lit colour ratio from its direct and ambient RGB and sun elevation,
and (given ``camera_heading_deg``) the side shadows fall on from the sun's azimuth (``light.py``).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Literal

import numpy as np

from appliance.errors import EstimatorError
from appliance.estimator import Estimator, EstimatorContext, OutputSpec, Result, Status
from appliance.estimators.shadow import OBJECT
from appliance.estimators.shadow.light import Light, light_from_values
from appliance.validate import bounded
from drivers.samples import DeviceKind, Frame, Sample

TOP = 3
BOX_FIELDS = ("x", "y", "w", "h")
BOX_SUFFIXES = tuple(f"_{name}" for name in BOX_FIELDS)


@dataclass(frozen=True, slots=True)
class ShadowParams:
    preset: Literal["javed", "enhanced", "best"] = "best"
    warmup_frames: int = bounded(50, low=0, high=100_000,
                                 help="frames learnt before results are VALID (status CALIBRATING)")
    min_object_px: int = bounded(30, low=1, high=1_000_000, help="smaller object blobs are not counted")
    label_every: int = bounded(10, low=1, high=10_000, help="publish the label image every N steps")
    shadow_direction_deg: float | None = bounded(None, low=-360.0, high=360.0,
                                                 help="image direction object -> shadow, from the sun")
    work_width: int = bounded(320, low=0, high=10_000,
                              help="px: frames wider than this are segmented at this width (0 = full size)")
    camera_heading_deg: float | None = bounded(None, low=-360.0, high=360.0,
                                               help="compass heading the camera looks along (with light)")


def _box_outputs() -> tuple[OutputSpec, ...]:
    specs = []
    for rank in range(1, TOP + 1):
        for kind, what in (("obj", "object alone"), ("objsh", "object with its cast shadow")):
            for name in BOX_FIELDS:
                specs.append(OutputSpec(f"{kind}{rank}_{name}", "px", "uint16", 0, 65535,
                                        f"object {rank} (by size): bounding box {name} of the {what}"))
    return tuple(specs)


class ShadowEstimator(Estimator):
    type_name = "shadow"
    inputs = {"camera": DeviceKind.CAMERA}
    result_inputs = {"light": "illumination"}
    outputs = (
        OutputSpec("objects", "", "uint16", 0, 65535, "moving objects in view (shadows removed)"),
        OutputSpec("object_fraction", "", "float32", 0.0, 1.0, "share of pixels that are object"),
        OutputSpec("shadow_fraction", "", "float32", 0.0, 1.0, "share of pixels that are cast shadow"),
        *_box_outputs(),
    )
    Params = ShadowParams

    def __init__(self, params: ShadowParams, context: EstimatorContext) -> None:
        super().__init__(params, context)
        from appliance.estimators.shadow.classify import ShadowSegmenter  # cv2, scipy: not at import
        from appliance.estimators.shadow.kernels import warm_up
        from appliance.estimators.shadow.presets import preset

        warm_up()

        overrides: dict[str, object] = {} if params.shadow_direction_deg is None else \
            {"post.shadow_direction_deg": params.shadow_direction_deg}
        self._segmenter = ShadowSegmenter(preset(params.preset, overrides))
        self._frames = 0

    def _estimate(self, inputs: Mapping[str, Sample | None], now: float) -> Result:
        frame = inputs["camera"]
        if not isinstance(frame, Frame):
            raise EstimatorError(f"{self.context.name}: camera input is not a frame")
        import cv2

        image = frame.image
        if image.ndim == 2:
            image = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
        if image.ndim != 3 or image.shape[2] < 3 or image.dtype != np.uint8:
            raise EstimatorError(f"{self.context.name}: expected 8-bit colour frames, got "
                                 f"{image.dtype} {image.shape}")
        light = self._light(inputs.get("light"))
        labels, factor = self._segment(np.ascontiguousarray(image[..., :3]), light)
        self._frames += 1
        values = summarise(labels, max(1, round(self.params.min_object_px / factor ** 2)))
        if factor != 1.0:  # boxes in the frame's pixels
            values = {k: (round(v * factor) if k.endswith(BOX_SUFFIXES) else v) for k, v in values.items()}
        extra: dict[str, object] = {"object_labels": ObjectLabels(labels, factor)}
        if self._frames % self.params.label_every == 0:
            extra["labels"] = cv2.resize(labels, image.shape[1::-1], interpolation=cv2.INTER_NEAREST) \
                if factor != 1.0 else labels
        warm = self._frames > self.params.warmup_frames
        return Result(values, Status.VALID if warm else Status.CALIBRATING, 1.0 if warm else 0.0,
                      frame.timestamp, "" if warm else "learning the background", extra)


    def _segment(self, image: np.ndarray, light: Light | None) -> tuple[np.ndarray, float]:
        """Labels segmented at ``work_width`` when the frame is wider, and frame px per label px."""
        import cv2

        h, w = image.shape[:2]
        work = self.params.work_width
        if work <= 0 or w <= work:
            return self._segmenter.segment(image, light), 1.0
        small = cv2.resize(image, (work, max(1, round(h * work / w))), interpolation=cv2.INTER_AREA)
        return self._segmenter.segment(small, light), w / work

    def _light(self, result: object) -> Light | None:
        """What the illumination estimator's latest result says, if it is valid."""
        if not isinstance(result, Result) or result.status != Status.VALID:
            return None
        light = light_from_values(result.values, self.params.camera_heading_deg,
                                  self._segmenter.config.light.gamma)
        return light if light.ratio is not None else None


@dataclass(frozen=True, slots=True)
class ObjectLabels:
    """One step's label image at the size it was segmented at, and frame px per label px."""

    labels: np.ndarray
    scale: float


def summarise(labels: np.ndarray, min_object_px: int) -> dict[str, float | int]:
    """Counts, fractions and the boxes of the largest objects of a CDnet label image."""
    import cv2

    total = labels.size
    obj = labels == OBJECT
    values: dict[str, float | int] = {
        "object_fraction": float(obj.sum() / total),
        "shadow_fraction": float((labels == 50).sum() / total),
    }
    _, blobs, stats, _ = cv2.connectedComponentsWithStats((labels > 0).astype(np.uint8), connectivity=8)
    found = []
    for blob in range(1, len(stats)):
        x, y, w, h = (int(v) for v in stats[blob, :4])
        inside = blobs[y:y + h, x:x + w] == blob
        mine = inside & obj[y:y + h, x:x + w]
        size = int(mine.sum())
        if size < min_object_px:
            continue
        ys, xs = np.nonzero(mine)
        found.append((size, (x + int(xs.min()), y + int(ys.min()), int(xs.max() - xs.min() + 1),
                             int(ys.max() - ys.min() + 1)), (x, y, w, h)))
    found.sort(key=lambda item: -item[0])
    values["objects"] = min(len(found), 65535)
    for rank in range(1, TOP + 1):
        boxes = found[rank - 1][1:] if rank <= len(found) else ((0, 0, 0, 0), (0, 0, 0, 0))
        for kind, box in zip(("obj", "objsh"), boxes, strict=True):
            for name, v in zip(BOX_FIELDS, box, strict=True):
                values[f"{kind}{rank}_{name}"] = v
    return values
