"""Faults on demand for simulated devices: stall, disconnect (and come back), garbage.

Schedule them in the URL, ``faults=stall@5+2,disconnect@10+3,garbage@20+1`` (kind @ seconds
after the device first opens + seconds it lasts), or inject them at run time with ``inject``.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

from appliance.clock import Clock

KINDS = ("stall", "disconnect", "garbage")


@dataclass(frozen=True, slots=True)
class Fault:
    kind: str
    start_s: float
    duration_s: float


def parse_faults(text: str) -> tuple[Fault, ...]:
    faults = []
    for part in filter(None, (p.strip() for p in text.split(","))):
        try:
            kind, rest = part.split("@")
            # a URL query decodes "+" to a space: accept both
            start, duration = rest.replace(" ", "+").split("+")
            fault = Fault(kind, float(start), float(duration))
        except ValueError:
            raise ValueError(f"{part!r} is not kind@start+duration") from None
        if kind not in KINDS:
            raise ValueError(f"{kind!r} is not one of {', '.join(KINDS)}")
        if fault.start_s < 0 or fault.duration_s <= 0:
            raise ValueError(f"{part!r}: start must be >= 0 and duration > 0")
        faults.append(fault)
    return tuple(faults)


class FaultPlan:
    """Which faults are active now, on the device's clock (times relative to the first open)."""

    def __init__(self, clock: Clock, scheduled: tuple[Fault, ...] = ()) -> None:
        self.clock = clock
        self._faults = list(scheduled)
        self._origin: float | None = None
        self._lock = threading.Lock()

    def begin(self) -> None:
        if self._origin is None:
            self._origin = self.clock.now()

    def inject(self, kind: str, duration_s: float) -> None:
        """Start a fault now, lasting ``duration_s`` seconds."""
        if kind not in KINDS:
            raise ValueError(f"fault {kind!r} is not one of {', '.join(KINDS)}")
        self.begin()
        assert self._origin is not None
        with self._lock:
            self._faults.append(Fault(kind, self.clock.now() - self._origin, duration_s))

    def active(self, kind: str) -> bool:
        if self._origin is None:
            return False
        elapsed = self.clock.now() - self._origin
        with self._lock:
            return any(f.kind == kind and f.start_s <= elapsed < f.start_s + f.duration_s
                       for f in self._faults)
