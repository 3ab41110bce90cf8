"""Live views of ``[outputs.web]``: each device's frames drawn and encoded once for all viewers.

A view exists per (device, width, JPEG quality) while it has viewers: it polls the device for a
new sample, draws its estimators' results on the frame they were computed on (a few recent frames
are kept to find it), encodes it in a worker thread and hands it to every viewer's one-slot
queue, so a slow viewer gets the newest frame and never a backlog.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from typing import TYPE_CHECKING, Any

import numpy as np

from appliance.outputs import web_overlay

if TYPE_CHECKING:
    from appliance.outputs.web import WebOutput

log = logging.getLogger("fieldsense.output.web")
POLL_S = 0.02  # how often a live view looks for a new frame (above twice a 30 Hz camera's rate)
TRACKER_FPS = 15.0  # the wrist-path drawing's rate
DRAWN_ON_FRAME = ("eye", "egomotion", "shadow")  # results whose drawing must meet their own frame
RECENT_FRAMES = 8  # frames kept per live view to find the one a result was computed on


class LiveView:
    """One device at one size and quality: reads, draws and encodes each new frame once, for
    every viewer, while it has viewers."""

    def __init__(self, output: WebOutput, device: str, width: int | None, quality: int,
                 pool: ThreadPoolExecutor) -> None:
        self.output, self.device, self.width, self.quality, self.pool = output, device, width, quality, pool
        self.viewers: set[asyncio.Queue[bytes]] = set()
        self.task: asyncio.Task[None] | None = None
        self.encoded = 0
        kind = next((k for n, k in output.readers.get(device, []) if k == "gesture"), None)
        self.wrist = self._wrist_path() if kind else None
        self.latest: bytes | None = None
        self.recent: deque[Any] = deque(maxlen=RECENT_FRAMES)  # to draw results on their own frame

    def _wrist_path(self) -> web_overlay.WristPath:
        config = self.output.info.config
        station = 4
        for name, kind in self.output.readers.get(self.device, []):
            if kind == "gesture" and config is not None:
                stations = getattr(config.estimators[name].params, "stations", "")
                for part in str(stations).split(","):
                    body, _, number = part.partition("=")
                    if body.strip() == "wrist" and number.strip().isdigit():
                        station = int(number)
        return web_overlay.WristPath(station)

    def join(self) -> asyncio.Queue[bytes]:
        queue: asyncio.Queue[bytes] = asyncio.Queue(maxsize=1)
        self.viewers.add(queue)
        if self.latest is not None:
            queue.put_nowait(self.latest)
        if self.task is None or self.task.done():
            self.task = asyncio.create_task(self._produce())
        return queue

    def leave(self, queue: asyncio.Queue[bytes]) -> None:
        self.viewers.discard(queue)

    async def _produce(self) -> None:
        loop = asyncio.get_running_loop()
        last_sequence: int | None = None
        last_drawn = 0.0
        while self.viewers:
            sample = self.output.sample(self.device)
            sequence = getattr(sample, "sequence", None)
            due = sample is not None and sequence != last_sequence
            if due and self.wrist is not None:
                self.wrist.add(sample)
                due = time.monotonic() - last_drawn >= 1.0 / TRACKER_FPS
            if due and self.wrist is None:
                self.recent.append(sample)
            if due:
                last_sequence, last_drawn = sequence, time.monotonic()
                try:
                    data = await loop.run_in_executor(self.pool, self._encode, sample)
                except Exception as exc:  # a drawing bug must not end the view
                    log.error("web: live view of %s: %s: %s", self.device, type(exc).__name__, exc)
                    data = None
                if data is not None:
                    self.latest = data
                    self.encoded += 1
                    for queue in list(self.viewers):
                        if queue.full():
                            queue.get_nowait()
                        queue.put_nowait(data)
            await asyncio.sleep(POLL_S)
        self.latest = None

    def _encode(self, sample: Any) -> bytes | None:
        output = self.output
        image: np.ndarray | None
        if self.wrist is not None:
            latest = output.latest.latest if output.latest is not None else {}
            label = "--"
            for name, kind in output.readers.get(self.device, []):
                result = latest.get(name)
                if kind == "gesture" and result is not None and "gesture" in result.values:
                    label = _gesture_label(output, name, int(result.values["gesture"]))
            image = self.wrist.draw(label)
        else:
            latest = output.latest.latest if output.latest is not None else {}
            readers = output.readers.get(self.device, [])
            image = web_overlay.picture(self._frame_of(readers, latest, sample), readers, latest,
                                        output.labels)
            if image is None:
                return None
        return web_overlay.jpeg(web_overlay.scaled(image, self.width), self.quality)


    def _frame_of(self, readers: list[tuple[str, str]], latest: Any, newest: Any) -> Any:
        """The recent frame the drawn results were computed on (the first reader with a result
        whose data time is a recent frame's timestamp), else the newest frame."""
        for name, _ in sorted(readers, key=lambda r: r[1] not in DRAWN_ON_FRAME):
            result = latest.get(name)
            when = result.data_time if result is not None else None
            for sample in reversed(self.recent):
                if when is not None and sample.timestamp == when:
                    return sample
        return newest


def _gesture_label(output: WebOutput, name: str, number: int) -> str:
    _, specs = output.info.estimators[name]
    spec = next((s for s in specs if s.name == "gesture"), None)
    if spec is not None and 0 <= number < len(spec.labels):
        return spec.labels[number]
    return str(number)
