"""``mcap://`` one device of a recording (``fieldsense record``), played back as that device.

    mcap:///var/lib/fieldsense/site.mcap?device=rig

A camera's or stereo rig's frames come with the recorded calibration and capture times; a
tracker's recorded line bytes go through the FASTRAK framer again (so a replay decodes what the
line gave, as the driver did). Samples are delivered at their log time on the device's clock,
counted from the recording's first log time: on a :class:`~appliance.clock.SimClock` started
there each sample is delivered in lockstep with the loop; at the end of the recording the
device ends (EndOfStream).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from typing import Any, ClassVar

from appliance.clock import SimClock
from appliance.errors import DeviceUrlError, EndOfStream, InputError
from appliance.recording.mcap_file import (
    Message,
    Recording,
    decode_image,
    decode_intrinsics,
)
from drivers.base import Camera, Device, StereoCamera, Tracker
from drivers.fastrak_protocol import OutputList, RecordFramer
from drivers.samples import DeviceKind, Frame, Sample, StereoCalibration, StereoFrame, TrackerBatch
from drivers.url import DeviceUrl, Option

OPTIONS = {"device": Option(str, "", "the recorded device to play (its name in the recording)")}
# a sample counts as due this much before its log time: the nanosecond log times and the loop's
# float tick times then agree on which tick a sample stamped at a tick's time belongs to
DUE_EARLY_S = 1e-6
READ_WINDOW_S = 0.2  # on a real clock _read returns None after this long without a sample


class ReplayDevice:
    """Mixin: the recording's messages of one device, paced by their log times."""

    OPTIONS: ClassVar[Mapping[str, Option]] = OPTIONS
    clock_paced: ClassVar[bool] = True
    kind: DeviceKind
    clock: Any
    _stop: Any

    def __init__(self, url: DeviceUrl, recording: Recording, **kwargs: Any) -> None:
        super().__init__(url, **kwargs)  # type: ignore[call-arg]  # a mixin: the device class takes url
        self.recording = recording
        self.device = self.options["device"]  # type: ignore[attr-defined]  # the Device's options
        self.info = recording.devices[self.device]
        self.origin_ns = recording.first_log_time_ns()
        self._messages: Iterator[Message] | None = None
        self._held: Message | None = None
        self.sequence = 0
        self._calibrations: dict[str, tuple[Any, float]] = {}  # "" / "left" / "right" -> (K, B)
        self._left: tuple[Any, int] | None = None  # a stereo rig's left image and its log time

    def _open(self) -> None:
        if self._messages is None:  # a reopen after a failure goes on where it stopped
            self._messages = self.recording.messages(set(self.info["topics"]))

    def _next(self) -> Message:
        """The next message (held over when its time has not come), EndOfStream at the end."""
        if self._held is None:
            assert self._messages is not None
            self._held = next(self._messages, None)
            if self._held is None:
                raise EndOfStream(f"{self.recording.path}: end of {self.device}'s recording")
        return self._held

    def _due(self, message: Message) -> bool:
        """Wait for ``message``'s time on the clock (straight to it on a SimClock, at most
        READ_WINDOW_S otherwise); True when it is due."""
        due = (message.log_time_ns - self.origin_ns) / 1e9 - DUE_EARLY_S
        now = self.clock.now()
        if now < due:
            simulated = isinstance(self.clock, SimClock)
            self.clock.sleep_until(due if simulated else min(due, now + READ_WINDOW_S), self._stop)
            if self.clock.now() < due:
                return False
        return True

    def _take(self) -> Message:
        message, self._held = self._held, None
        assert message is not None
        return message


class ReplayCamera(ReplayDevice, Camera):
    def _read(self) -> Frame | None:
        while True:
            message = self._next()
            if message.topic.endswith("/calibration"):
                self._calibrations[""] = decode_intrinsics(self._take())
                continue
            if not self._due(message):
                return None
            message = self._take()
            self.sequence += 1
            intrinsics = self._calibrations.get("", (None, 0.0))[0]
            return Frame(decode_image(message), message.log_time_ns / 1e9, self.sequence,
                         intrinsics, self.url.text)


class ReplayStereo(ReplayDevice, StereoCamera):
    def _read(self) -> StereoFrame | None:
        while True:
            message = self._next()
            side = message.topic.split("/")[-2]
            if message.topic.endswith("/calibration"):
                self._calibrations[side] = decode_intrinsics(self._take())
                continue
            if not self._due(message):
                return None
            image = decode_image(self._take())
            if side == "left":
                self._left = (image, message.log_time_ns)
                continue
            if self._left is None or self._left[1] != message.log_time_ns or \
                    "right" not in self._calibrations:
                continue  # a right image without its left one (a file cut short): skipped
            self.sequence += 1
            intrinsics, baseline = self._calibrations["right"]
            return StereoFrame(self._left[0], image, message.log_time_ns / 1e9, self.sequence,
                               StereoCalibration(intrinsics, baseline), self.url.text)


class ReplayTracker(ReplayDevice, Tracker):
    """The recorded bytes through a FASTRAK framer set up as the recorded driver was."""

    def __init__(self, url: DeviceUrl, recording: Recording, **kwargs: Any) -> None:
        super().__init__(url, recording, **kwargs)
        info = self.info
        self.info = {**info, "topics": [f"/{self.device}/raw"]}
        self.output_list = OutputList.parse(info["items"])
        self.framer = RecordFramer({int(s): self.output_list for s in info["stations"].split(",")},
                                   info["format"], info["units"])
        self.raw_tap: Callable[[bytes, float], None] | None = None  # as the FASTRAK driver's

    def _read(self) -> TrackerBatch | None:
        from google.protobuf.wrappers_pb2 import BytesValue

        message = self._next()
        if not self._due(message):
            return None
        message = self._take()
        data, stamp = BytesValue.FromString(message.data).value, message.log_time_ns / 1e9
        if self.raw_tap is not None:
            self.raw_tap(data, stamp)
        records = self.framer.feed(data, stamp)
        if not records:
            return None
        self.sequence += 1
        return TrackerBatch(tuple(records), timestamp=records[-1].timestamp, sequence=self.sequence)


CLASSES: dict[str, Callable[..., Device]] = {"camera": ReplayCamera, "stereo": ReplayStereo,
                                    "tracker": ReplayTracker}


def open_replay(url: DeviceUrl, **kwargs: Any) -> Device:
    """The device of a recording an ``mcap://`` URL names."""
    device = url.query.get("device", "")
    try:
        recording = Recording(url.target)
    except InputError as exc:
        raise DeviceUrlError(f"device URL {url.text!r}: {exc}") from exc
    if device not in recording.devices:
        raise DeviceUrlError(f"device URL {url.text!r}: the recording has no device {device!r}; "
                             f"it has {', '.join(recording.devices) or 'none'}")
    return CLASSES[recording.devices[device]["kind"]](url, recording, **kwargs)


__all__ = ["ReplayCamera", "ReplayStereo", "ReplayTracker", "Sample", "open_replay"]
