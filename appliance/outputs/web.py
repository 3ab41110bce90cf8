"""``[outputs.web]``: the installer's page, served by aiohttp on its own thread.

What it serves (``docs/web.md``): an overview updated live (server-sent events, twice a
second), a live JPEG view per device at ``/stream/<device>`` with each estimator's result drawn
over its input, plots of the last minutes, the register map, the resolved config, the last JSON
lines and ``GET /api/status`` (strict JSON, the content of ``fieldsense status --json``).

The loop's cost is ``publish``: a few assignments. Frames are read from the devices by the
server thread only while someone views them, drawn and encoded once per frame for every viewer
of the same size and quality; a viewer that does not keep up loses frames.

Contained: loopback unless configured; any other address needs TLS (``cert``/``key``) and a
credential (``token_file`` or ``password_file``); read-only; bounded connections, requests,
header and idle times (``appliance/outputs/web_server.py``).
"""

from __future__ import annotations

import ipaddress
import time
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np

from appliance.errors import OutputError
from appliance.outputs.base import ApplianceInfo, AsyncioThread, Output
from appliance.outputs.web_status import StatusView
from appliance.snapshot import Snapshot
from appliance.validate import bounded

RECORDS_KEPT = 500  # result records kept for the JSON-lines download
HISTORY_PERIOD_S = 1.0  # one point of every plot a second
# estimator type -> the outputs the page plots (others: the first two declared)
LEADING = {
    "scene_stats": ("mean_g", "frame_rate"),
    "illumination": ("direct_ambient_ratio", "sun_elevation_deg"),
    "shadow": ("objects", "shadow_fraction"),
    "eye": ("pupil_x", "pupil_y", "confidence"),
    "egomotion": ("speed_m_s", "inliers"),
    "gesture": ("gesture_count", "elbow"),
}


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


@dataclass(frozen=True, slots=True)
class WebConfig:
    """``bind``/``port``: where the page listens (port 0: a free one, logged); ``cert``/``key``:
    PEM files for HTTPS; ``token_file`` (a bearer token) or ``password_file`` (``user:password``
    lines) for a credential, both files readable by the owner only; ``jpeg_quality`` and the
    limits of the server."""

    bind: str = "127.0.0.1"
    port: int = bounded(8080, low=0, high=65535, help="TCP port (0: any free one)")
    cert: str = ""
    key: str = ""
    token_file: str = ""
    password_file: str = ""
    jpeg_quality: int = bounded(80, low=10, high=100, help="JPEG quality of the live views")
    max_connections: int = bounded(256, low=4, high=65536,
                                   help="open connections; past it the oldest idle one is closed")
    header_timeout_s: float = bounded(10.0, low=0.5, high=300.0,
                                      help="seconds a client may take to send a request's headers")
    idle_timeout_s: float = bounded(60.0, low=1.0, high=3600.0,
                                    help="seconds an idle connection is kept")
    send_timeout_s: float = bounded(10.0, low=0.5, high=300.0,
                                    help="seconds a viewer may take to accept one frame")
    max_request_bytes: int = bounded(8192, low=1024, high=1 << 20, help="largest request body")
    history_s: float = bounded(600.0, low=10.0, high=86400.0, help="seconds of plots kept")

    def __post_init__(self) -> None:
        if bool(self.cert) != bool(self.key):
            raise ValueError("cert and key: give both (HTTPS) or neither")
        if is_loopback(self.bind):
            return
        missing = [k for k in ("cert", "key") if not getattr(self, k)]
        if not (self.token_file or self.password_file):
            missing.append("token_file or password_file")
        if missing:
            raise ValueError(f"bind {self.bind!r} is not a loopback address: camera images are "
                             f"personal data, so TLS and a credential are required; missing: "
                             f"{', '.join(missing)}")

    @property
    def tls(self) -> bool:
        return bool(self.cert)


class WebOutput(Output):
    """``publish`` keeps the tick's snapshot; the server thread does the rest."""

    def __init__(self, config: WebConfig, info: ApplianceInfo) -> None:
        super().__init__(config, info)
        self.view = StatusView(info)
        self.latest: Snapshot | None = None
        self.labels: dict[str, np.ndarray] = {}  # shadow estimator -> its last label image
        self.records: deque[tuple[str, int, Any]] = deque(maxlen=RECORDS_KEPT)
        self.history: deque[tuple[float, dict[str, float | None]]] = deque(
            maxlen=max(2, int(config.history_s / HISTORY_PERIOD_S)))
        self.readers = self._readers(info)
        self.plots = self._plots(info)
        self.site: Any = None  # the server's routes and counters (server thread)
        self.port: int | None = None  # the port listened on, once started
        self.url = ""
        self.thread: AsyncioThread | None = None
        self._last_history = 0.0

    @staticmethod
    def _readers(info: ApplianceInfo) -> dict[str, list[tuple[str, str]]]:
        """Device -> the (instance, type) of each estimator that reads it, in config order."""
        readers: dict[str, list[tuple[str, str]]] = {name: [] for name in info.devices}
        estimators = getattr(info.config, "estimators", {}) if info.config is not None else {}
        for name, spec in estimators.items():
            for device in spec.devices.values():
                readers.setdefault(device, []).append((name, spec.type))
        return readers

    @staticmethod
    def _plots(info: ApplianceInfo) -> list[str]:
        keys = ["loop/rate_hz", "loop/p99_tick_ms", "loop/worst_tick_ms"]
        for name, (kind, outputs) in info.estimators.items():
            declared = [spec.name for spec in outputs]
            wanted = [k for k in LEADING.get(kind, ()) if k in declared] or declared[:2]
            keys += [f"{name}/{k}" for k in wanted]
        return keys

    # ---- loop thread
    def start(self) -> None:
        from appliance.outputs.web_server import serve

        thread = AsyncioThread("web-server", "web",
                               lambda stop: serve(self, stop, thread.ready), self.log)
        self.thread = thread
        thread.start(30.0)
        if thread.error is not None or self.port is None:
            thread.stop(10.0)
            self.thread = None
            raise OutputError(f"outputs.web: cannot serve on {self.config.bind}:{self.config.port}: "
                              f"{thread.error or 'the server did not start'}") from thread.error
        self.log.info("web: the installer's page is at %s", self.url)

    def publish(self, snapshot: Snapshot) -> None:
        self.view.update(snapshot)
        self.latest = snapshot
        for name, result in snapshot.published.items():
            self.records.append((name, snapshot.slot, result))
            labels = result.extra.get("labels") if result.extra else None
            if isinstance(labels, np.ndarray):
                self.labels[name] = labels
        if snapshot.wall - self._last_history >= HISTORY_PERIOD_S:
            self._last_history = snapshot.wall
            self.history.append((snapshot.wall, self.plot_point(snapshot)))

    def plot_point(self, snapshot: Snapshot) -> dict[str, float | None]:
        system = snapshot.system
        point: dict[str, float | None] = {"loop/rate_hz": system.rate_hz,
                                          "loop/p99_tick_ms": system.p99_tick_ms,
                                          "loop/worst_tick_ms": system.worst_tick_ms}
        for key in self.plots[3:]:
            name, output = key.split("/", 1)
            result = snapshot.latest.get(name)
            value = result.values.get(output) if result is not None else None
            point[key] = float(value) if value is not None and np.isfinite(value) else None
        return point

    def close(self) -> None:
        thread, self.thread = self.thread, None
        if thread is not None:
            thread.stop(15.0)

    # ---- server thread
    def sample(self, device: str) -> Any:
        """The device's newest sample (the page's own cursor on a tracker), or None."""
        read = self.info.samples
        return read(device, "web") if read is not None else None

    def wall(self) -> float:
        return self.latest.wall if self.latest is not None else time.time()
