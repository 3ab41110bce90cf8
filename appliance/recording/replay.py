"""Play a recording through the daemon and its loop (``fieldsense replay``).

The config is the recording's own (or one given) with its devices replaced by ``mcap://``
devices of the recording, and no outputs but a JSON-lines file. ``speed`` 0 runs on a
:class:`~appliance.clock.SimClock` from the recording's first log time: every sample delivered
in lockstep, every estimator inline (its step complete in its tick), rates as the config
declares them (no core rule of this machine): the lines are a function of the recording alone.
"""

from __future__ import annotations

import logging
import tomllib
from pathlib import Path
from typing import Any

from appliance import config as config_module
from appliance.clock import Clock, ScaledClock, SimClock
from appliance.errors import ConfigError, FieldsenseError
from appliance.recording.mcap_file import Recording
from drivers.base import DeviceState

log = logging.getLogger("fieldsense.replay")
ALL_CORES = 4096  # loop.cores for speed 0: no rate_hz_at_cores rule applies
JSONL_QUEUE = 1_000_000  # lines the writer may lag behind a fast replay (none is dropped)
JOIN_TIMEOUT_S = 30.0  # real s for the replay devices' readers to join the simulated clock


def replay_config(recording: Recording, config_path: str | None, jsonl: str | None,
                  speed: float) -> config_module.Config:
    """The config a replay runs: estimators from ``config_path`` (default: the recording's),
    devices from the recording, outputs only ``jsonl``."""
    if config_path is None:
        text, source = recording.config_toml, f"{recording.path} (its config)"
    else:
        try:
            text, source = Path(config_path).read_text("utf-8"), config_path
        except OSError as exc:
            raise ConfigError(f"cannot read config: {exc.strerror}", source=config_path) from exc
    try:
        tables: dict[str, Any] = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"not valid TOML: {exc}", source=source) from exc
    path = recording.path.resolve()
    tables["devices"] = {name: {"url": f"mcap://{path}?device={name}", "reconnect_after_s": 0.0}
                         for name in recording.devices}
    _keep_recorded(tables.get("estimators", {}), set(recording.devices))
    tables["outputs"] = {"jsonl": {"path": jsonl, "queue_size": JSONL_QUEUE}} if jsonl else {}
    tables.pop("record", None)  # a replay records nothing (no start-up recording, no fault ring)
    if speed == 0:
        tables.setdefault("loop", {})["cores"] = ALL_CORES
        for table in tables.get("estimators", {}).values():
            table["worker"] = "inline"
            table.pop("rate_hz_at_cores", None)
    import tomli_w

    return config_module.loads(tomli_w.dumps(tables), source=source)


def _keep_recorded(estimators: dict[str, Any], recorded: set[str]) -> None:
    """Drop the estimators that read a device the recording does not hold (said in the log),
    and the optional result inputs that named them."""
    from appliance.estimator import estimator_class

    dropped = set()
    for name, table in list(estimators.items()):
        cls = estimator_class(table.get("type", name))
        missing = [table.get(role) for role in cls.inputs if table.get(role) not in recorded]
        if missing:
            log.warning("estimator %s left out: the recording has no device %s", name,
                        ", ".join(map(str, missing)))
            dropped.add(name)
            del estimators[name]
    for name, table in estimators.items():
        cls = estimator_class(table.get("type", name))
        for role in cls.result_inputs:
            if table.get(role) in dropped:
                del table[role]


def replay(path: str | Path, config_path: str | None = None, jsonl: str | None = None,
           speed: float = 1.0) -> dict[str, Any]:
    """Play the recording to its end; returns ticks run and lines written."""
    from appliance.daemon import Appliance

    if speed < 0:
        raise ConfigError(f"--speed: {speed:g} is negative (0: as fast as it goes, in lockstep)")
    recording = Recording(path)
    if jsonl:
        Path(jsonl).write_bytes(b"")  # --jsonl overwrites (the output appends)
    config = replay_config(recording, config_path, jsonl, speed)
    origin = recording.first_log_time_ns() / 1e9
    clock: Clock = SimClock(epoch=origin) if speed == 0 else ScaledClock(speed, origin)
    appliance = Appliance(config, clock=clock)

    def stop_at_end(_: Any) -> None:
        if all(d.status().state in (DeviceState.ENDED, DeviceState.CLOSED)
               for d in appliance.devices.values()):
            appliance.stop()

    appliance.loop.tick_hooks.append(stop_at_end)
    with appliance:
        if isinstance(clock, SimClock):
            _join(clock, list(appliance.devices.values()))
        appliance.run()
        ticks = appliance.loop.executed
    dropped = sum(getattr(o, "dropped", 0) for o in appliance.outputs)
    written = sum(getattr(o, "written", 0) for o in appliance.outputs)
    if dropped:
        raise FieldsenseError(f"--jsonl {jsonl}: {dropped} lines dropped (the writer fell behind)")
    truncated = any(getattr(getattr(d, "recording", None), "truncated", False)
                    for d in appliance.devices.values())  # what the devices read showed
    return {"ticks": ticks, "lines": written, "truncated": truncated,
            "devices": list(recording.devices)}


def _join(clock: SimClock, devices: list[Any]) -> None:
    """Before the first tick: own the clock, wait for every replay reader to join it (or to
    have ended already: a device with nothing recorded), and let them deliver what is due at
    the start, so the first tick never races a reader."""
    import threading
    import time

    clock.owner = threading.get_ident()
    deadline = time.monotonic() + JOIN_TIMEOUT_S
    while time.monotonic() < deadline:
        ended = sum(d.status().state == DeviceState.ENDED for d in devices)
        if clock.participants() + ended >= len(devices):
            break
        time.sleep(0.01)
    clock.sleep_until(clock.now())
