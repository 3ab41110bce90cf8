"""The appliance configuration: TOML, validated once into frozen dataclasses.

Every problem names its key path, the bad value and what is allowed; unknown keys are errors.
All problems of a file are reported together.
"""

from __future__ import annotations

import dataclasses
import os
import time
import tomllib
import zoneinfo
from collections.abc import Mapping
from dataclasses import dataclass, field
from datetime import datetime
from importlib import resources
from pathlib import Path
from typing import Any, Literal

from appliance.errors import ConfigError, DriverNotAvailableError, FieldsenseError
from appliance.estimator import estimator_class
from appliance.outputs import config_class
from appliance.validate import bounded, build
from drivers.base import Supervision
from drivers.samples import DeviceKind

# where an estimator's step runs (appliance/workers.py): in the tick, or in its own thread (and
# for "process" a child process) so a slow step never blocks the tick (its result is published
# at the first tick after it finishes). An estimator's default_worker applies when none is given.
WORKERS = ("inline", "thread", "process")


@dataclass(frozen=True, slots=True)
class SiteConfig:
    """Where the appliance stands: degrees north and east, metres above sea level.

    ``site_time``: a simulated demo site's clock starts at this local time (``HH:MM`` today, or
    ``YYYY-MM-DDTHH:MM``, in ``timezone``) and runs on at the real rate, so it is in daylight
    whatever the hour; every time the appliance gives out is on that clock. Empty (the
    default): the real time, as a real site must keep."""

    name: str = "site"
    latitude: float = bounded(0.0, low=-90.0, high=90.0, help="degrees north")
    longitude: float = bounded(0.0, low=-180.0, high=180.0, help="degrees east")
    altitude_m: float = bounded(0.0, low=-500.0, high=9000.0, help="metres above sea level")
    timezone: str = "UTC"
    site_time: str = ""

    def __post_init__(self) -> None:
        try:
            zoneinfo.ZoneInfo(self.timezone)
        except (zoneinfo.ZoneInfoNotFoundError, ValueError) as exc:
            raise ValueError(f"timezone {self.timezone!r} is not an IANA time zone") from exc
        if self.site_time:
            self.clock_offset_s()  # raises ValueError naming the key

    def clock_offset_s(self, now: float | None = None) -> float:
        """Seconds the site's clock is ahead of the real one (0 without ``site_time``)."""
        if not self.site_time:
            return 0.0
        zone = zoneinfo.ZoneInfo(self.timezone)
        now = time.time() if now is None else now
        text = self.site_time.strip()
        try:
            if "T" in text:
                start = datetime.fromisoformat(text)
                start = start if start.tzinfo else start.replace(tzinfo=zone)
            else:
                clock = datetime.strptime(text, "%H:%M").time()
                start = datetime.combine(datetime.fromtimestamp(now, zone).date(), clock, zone)
        except ValueError:
            raise ValueError(f"site_time: {self.site_time!r} is not HH:MM or YYYY-MM-DDTHH:MM "
                             "(local time at the site)") from None
        return start.timestamp() - now


@dataclass(frozen=True, slots=True)
class LoopConfig:
    """The fixed-rate loop: ticks per second and what to do when a tick overruns.

    ``skip``: keep the phase and skip the missed ticks; ``restart``: start the schedule anew
    from the late tick. Both count overruns."""

    rate_hz: float = bounded(30.0, low=0.1, high=1000.0, help="ticks per second")
    overrun: Literal["skip", "restart"] = "skip"
    status_interval_s: float = bounded(0.5, low=0.05, high=60.0,
                                       help="seconds between status line updates")
    cores: int = bounded(0, low=0, high=4096, help="CPU cores the appliance may use, for the "
                         "estimators' rate_hz_at_cores rules (0: the CPUs this process may run on)")

    def available_cores(self) -> int:
        """``cores``, or when 0 the CPUs this process may run on (its affinity mask)."""
        if self.cores:
            return self.cores
        try:
            return len(os.sched_getaffinity(0))
        except (AttributeError, OSError):  # not Linux
            return os.cpu_count() or 1


@dataclass(frozen=True, slots=True)
class DeviceTable:
    """One ``[devices.<name>]`` table as written."""

    url: str
    stall_timeout_s: float = bounded(2.0, low=0.01, help="seconds without a sample = stalled")
    reconnect_after_s: float = bounded(10.0, low=0.0, help="seconds stalled before reopening")
    retry_initial_s: float = bounded(0.5, low=0.01, help="first reconnection delay, s")
    retry_max_s: float = bounded(30.0, low=0.01, help="longest reconnection delay, s")

    def __post_init__(self) -> None:
        if self.retry_initial_s > self.retry_max_s:
            raise ValueError(f"retry_initial_s ({self.retry_initial_s:g}) is longer than "
                             f"retry_max_s ({self.retry_max_s:g})")


@dataclass(frozen=True, slots=True)
class DeviceConfig:
    """A resolved device; ``kind`` is None and ``unavailable`` says why when its backend's
    vendor library is missing here."""

    name: str
    url: str
    kind: DeviceKind | None
    supervision: Supervision
    unavailable: str = ""
    rate_rule: str = ""  # why ``url`` asks a lower fps than written (an fps_at_cores rule), or ""
    declared_url: str = ""  # ``url`` as written (before an fps_at_cores rule)
    fps_at_cores: Mapping[str, float] = field(default_factory=dict)  # the rule table as written


@dataclass(frozen=True, slots=True)
class EstimatorConfig:
    name: str
    type: str
    enabled: bool
    rate_hz: float
    divisor: int
    devices: Mapping[str, str]
    params: Any
    worker: str = "inline"
    results: Mapping[str, str] = field(default_factory=dict)  # role -> estimator instance read
    declared_rate_hz: float = 0.0  # ``rate_hz`` as written; ``rate_hz`` is what runs
    rate_rule: str = ""  # why ``rate_hz`` is lower (a rate_hz_at_cores rule), "" at full rate
    rate_hz_at_cores: Mapping[str, float] = field(default_factory=dict)  # the rule table as written


@dataclass(frozen=True, slots=True)
class RecordConfig:
    """Recordings the running daemon makes (docs/recording.md): started by the ``record``
    command (Modbus, OPC UA) for at most ``max_seconds``, or for ``start_s`` seconds from
    start-up; files under ``folder`` in the state directory, the oldest deleted first so all of
    them stay under ``max_bytes``. ``devices``: the devices recorded (empty: every device but a
    camera that feeds the visitor estimator, which is recorded only when named here). With
    ``fault_ring_s`` the last N seconds are kept in memory (at most ``fault_ring_mb``) and saved
    when a fault latches after start-up."""

    folder: str = "recordings"
    max_bytes: int = bounded(2_000_000_000, low=20_000_000, high=2**50,
                             help="bytes all recordings of the folder may take together")
    max_seconds: int = bounded(600, low=1, high=65535, help="longest recording a command may ask, s")
    start_s: float = bounded(0.0, low=0.0, high=65535.0,
                             help="record this many seconds from start-up (0: none)")
    devices: tuple[str, ...] = ()
    png: bool = False
    compression: Literal["lz4", "zstd"] = "lz4"
    queue_size: int = bounded(64, low=4, high=4096,
                              help="messages the writer may lag behind before some are dropped")
    fault_ring_s: float = bounded(0.0, low=0.0, high=600.0, help="keep the last N s in memory "
                                  "and save them when a fault latches after start-up (0: off)")
    fault_ring_mb: int = bounded(256, low=8, high=65536,
                                 help="memory the fault ring may hold, 10^6 bytes")


@dataclass(frozen=True, slots=True)
class Config:
    site: SiteConfig
    loop: LoopConfig
    devices: Mapping[str, DeviceConfig]
    estimators: Mapping[str, EstimatorConfig]
    outputs: Mapping[str, Any] = field(default_factory=dict)
    source: str = ""
    record: RecordConfig = field(default_factory=RecordConfig)


def load(path: str | Path | None = None, check_devices: bool = True) -> Config:
    """Load and validate a config file, or the built-in simulated site when ``path`` is None.
    ``check_devices=False`` (commands that only read the register map: status, registers,
    sentences) leaves the device backends unbuilt: URLs are parsed, kinds are not checked."""
    if path is None:
        text = resources.files("appliance.data").joinpath("default.toml").read_text("utf-8")
        return loads(text, source="built-in default.toml", check_devices=check_devices)
    path = Path(path)
    try:
        text = path.read_text("utf-8")
    except OSError as exc:
        raise ConfigError(f"cannot read config: {exc.strerror}", source=str(path)) from exc
    return loads(text, source=str(path), check_devices=check_devices)


def loads(text: str, source: str = "<string>", check_devices: bool = True) -> Config:
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"not valid TOML: {exc}", source=source) from exc
    problems: list[str] = []
    allowed = {"site", "loop", "devices", "estimators", "outputs", "record"}
    for key in raw:
        if key not in allowed:
            problems.append(f"{key}: unknown section; allowed: {', '.join(sorted(allowed))}")
    site = build(SiteConfig, raw.get("site", {}), "site", problems)
    loop = build(LoopConfig, raw.get("loop", {}), "loop", problems)
    rate = loop.rate_hz if loop is not None else 30.0
    cores = loop.available_cores() if loop is not None else 1
    devices = _devices(raw.get("devices", {}), problems, check_devices, cores,
                       loop.cores if loop is not None else 0)
    estimators = _estimators(raw.get("estimators", {}), devices, rate, problems, cores,
                             loop.cores if loop is not None else 0)
    outputs = _outputs(raw.get("outputs", {}), problems)
    named = raw.get("estimators", {})
    _cross_check(outputs, list(named) if isinstance(named, Mapping) else [], problems)
    record = build(RecordConfig, raw.get("record", {}), "record", problems)
    for name in record.devices if record is not None else ():
        if name not in devices:
            problems.append(f"record.devices: no device {name!r}; devices: "
                            f"{', '.join(devices) or 'none'}")
    if problems:
        raise ConfigError(problems, source=source)
    return Config(site, loop, devices, estimators, outputs, source, record or RecordConfig())


def _devices(tables: Any, problems: list[str], check: bool = True, cores: int = 1,
             cores_setting: int = 0) -> dict[str, DeviceConfig]:
    from drivers import DeviceUrl, open_device  # drivers import appliance.errors only

    devices: dict[str, DeviceConfig] = {}
    if not isinstance(tables, Mapping):
        problems.append("devices: expected tables [devices.<name>]")
        return devices
    for name, table in tables.items():
        path = f"devices.{name}"
        table = dict(table) if isinstance(table, Mapping) else table
        fps_rule = table.pop("fps_at_cores", {}) if isinstance(table, dict) else {}
        spec = build(DeviceTable, table, path, problems)
        if spec is None:
            continue
        supervision = Supervision(spec.stall_timeout_s, spec.reconnect_after_s,
                                  spec.retry_initial_s, spec.retry_max_s)
        declared_url = spec.url
        url, rule_text = _device_rate(spec.url, fps_rule, cores, cores_setting, path, problems)
        spec = dataclasses.replace(spec, url=url)
        written = dict(fps_rule) if isinstance(fps_rule, Mapping) else {}
        try:
            if check:
                kind = open_device(spec.url, name=name).kind  # parses its options; opens nothing
            else:
                DeviceUrl.parse(spec.url)  # the URL's syntax only; the backend is not built
                kind = None
        except DriverNotAvailableError as exc:
            # not the config's fault: the appliance runs, this device reports FAILED
            devices[name] = DeviceConfig(name, spec.url, None, supervision, str(exc),
                                         declared_url=declared_url, fps_at_cores=written)
            continue
        except FieldsenseError as exc:
            problems.append(f"{path}.url: {exc}")
            continue
        devices[name] = DeviceConfig(name, spec.url, kind, supervision, rate_rule=rule_text,
                                     declared_url=declared_url, fps_at_cores=written)
    return devices


def _device_rate(url: str, table: Any, cores: int, cores_setting: int, path: str,
                 problems: list[str]) -> tuple[str, str]:
    """``url`` with the ``fps`` of the ``fps_at_cores`` rule that applies (and why), or as it is.
    The rule is the estimators' ``rate_hz_at_cores`` for a device URL's frame rate option."""
    rule = _core_rule(table, cores, f"{path}.fps_at_cores", problems, _positive_fps)
    if rule is None:
        return url, ""
    at_most, fps = rule
    base, _, query = url.partition("?")
    pairs = [pair for pair in query.split("&") if pair and pair.split("=", 1)[0] != "fps"]
    written = next((pair.split("=", 1)[1] for pair in query.split("&") if pair.startswith("fps=")), None)
    if written is not None and float(written) <= fps:
        return url, ""  # a rule never raises a rate
    setting = f"loop.cores = {cores_setting}" if cores_setting else "detected"
    was = f"{written} fps" if written is not None else "its default fps"
    text = (f"{cores} core(s) ({setting}): {fps:g} fps instead of {was} "
            f"(fps_at_cores: {fps:g} fps with at most {at_most} core(s))")
    return f"{base}?{'&'.join([*pairs, f'fps={fps:g}'])}", text


def _positive_fps(value: Any, where: str, problems: list[str]) -> float | None:
    if isinstance(value, bool) or not isinstance(value, int | float) or not value > 0:
        problems.append(f"{where}: {value!r} is not a positive frame rate")
        return None
    return float(value)


def _core_rule(table: Any, cores: int, where: str, problems: list[str],
               value_of: Any) -> tuple[int, Any] | None:
    """The entry of a ``{ N = value }`` rule table that applies with ``cores`` cores (the
    smallest N >= cores) as (N, value), or None. ``value_of(value, path, problems)`` checks a
    value (None when bad)."""
    if not isinstance(table, Mapping):
        problems.append(f"{where}: expected a table of core count = value, e.g. {{ 1 = 5.0 }}")
        return None
    rules = []
    for key, value in table.items():
        if not key.isdigit() or int(key) < 1:
            problems.append(f"{where}.{key}: not a core count (a whole number >= 1)")
            continue
        checked = value_of(value, f"{where}.{key}", problems)
        if checked is not None:
            rules.append((int(key), checked))
    return next((rule for rule in sorted(rules, key=lambda r: r[0]) if cores <= rule[0]), None)


def _estimators(
    tables: Any, devices: Mapping[str, DeviceConfig], loop_rate: float, problems: list[str],
    cores: int = 1, cores_setting: int = 0,
) -> dict[str, EstimatorConfig]:
    result: dict[str, EstimatorConfig] = {}
    if not isinstance(tables, Mapping):
        problems.append("estimators: expected tables [estimators.<name>]")
        return result
    for name, table in tables.items():
        path = f"estimators.{name}"
        if not isinstance(table, Mapping):
            problems.append(f"{path}: expected a table")
            continue
        table = dict(table)
        type_name = table.pop("type", name)
        if not isinstance(type_name, str):
            problems.append(f"{path}.type: {type_name!r} is not an estimator type name")
            continue
        try:
            cls = estimator_class(type_name)
        except ConfigError as exc:
            problems.append(f"{path}.type: {exc.problems[0]}")
            continue
        enabled = table.pop("enabled", True)
        if not isinstance(enabled, bool):
            problems.append(f"{path}.enabled: {enabled!r} is not true or false")
        rate, divisor = _rate(table.pop("rate_hz", loop_rate), loop_rate, path, problems)
        declared = rate
        rule_table = table.pop("rate_hz_at_cores", {})
        rule = _rate_rule(rule_table, loop_rate, cores, path, problems)
        if rule is not None and divisor and rule[1] < rate:
            at_most, rate, divisor = rule
            setting = f"loop.cores = {cores_setting}" if cores_setting else "detected"
            rule_text = (f"{cores} core(s) ({setting}): {rate:g} Hz instead of {declared:g} Hz "
                         f"(rate_hz_at_cores: {rate:g} Hz with at most {at_most} core(s))")
        else:
            rule_text = ""
        worker = table.pop("worker", cls.default_worker)
        if worker not in WORKERS:
            problems.append(f"{path}.worker: {worker!r} is not one of {', '.join(WORKERS)}")
        wiring = {}
        for role, kind in cls.inputs.items():
            device = table.pop(role, None)
            if device is None:
                problems.append(f"{path}.{role}: required: the name of a {kind} device")
            elif not isinstance(device, str):
                problems.append(f"{path}.{role}: {device!r} is not a device name")
            elif device not in devices:
                known = ", ".join(sorted(devices)) or "none"
                problems.append(f"{path}.{role}: no device {device!r}; devices: {known}")
            elif devices[device].kind not in (kind, None):
                problems.append(f"{path}.{role}: device {device!r} is a {devices[device].kind}, "
                                f"{type_name} needs a {kind}")
            else:
                wiring[role] = device
        results = {role: table.pop(role) for role in cls.result_inputs if role in table}
        for role, other in list(results.items()):
            if not isinstance(other, str):
                problems.append(f"{path}.{role}: {other!r} is not the name of an estimator")
                del results[role]
        params = build(cls.Params, table, path, problems)
        if params is not None and isinstance(enabled, bool) and divisor:
            result[name] = EstimatorConfig(name, type_name, enabled, rate, divisor, wiring, params,
                                           worker, results, declared, rule_text,
                                           dict(rule_table) if isinstance(rule_table, Mapping) else {})
    return _in_result_order(result, problems)


def _in_result_order(estimators: dict[str, EstimatorConfig],
                     problems: list[str]) -> dict[str, EstimatorConfig]:
    """Check each result input names an estimator of the declared type, and order the estimators
    so that every one comes after those whose results it reads (else: file order)."""
    for est in estimators.values():
        wanted = estimator_class(est.type).result_inputs
        for role, other in est.results.items():
            path = f"estimators.{est.name}.{role}"
            if other not in estimators:
                known = ", ".join(sorted(estimators)) or "none"
                problems.append(f"{path}: no estimator {other!r}; estimators: {known}")
            elif estimators[other].type != wanted[role]:
                problems.append(f"{path}: estimator {other!r} is a {estimators[other].type}, "
                                f"{est.type} reads a {wanted[role]}")
    ordered: dict[str, EstimatorConfig] = {}
    visiting: set[str] = set()

    def place(name: str) -> None:
        if name in ordered or name not in estimators:
            return
        if name in visiting:
            problems.append(f"estimators.{name}: its result inputs form a cycle")
            return
        visiting.add(name)
        for other in estimators[name].results.values():
            place(other)
        visiting.discard(name)
        ordered.setdefault(name, estimators[name])

    for name in estimators:
        place(name)
    return ordered


def _rate(value: Any, loop_rate: float, path: str, problems: list[str],
          key: str = "rate_hz") -> tuple[float, int]:
    if isinstance(value, bool) or not isinstance(value, int | float) or not value > 0:
        problems.append(f"{path}.{key}: {value!r} is not a positive number")
        return 0.0, 0
    divisor = loop_rate / value
    if abs(divisor - round(divisor)) > 1e-9 or round(divisor) < 1:
        problems.append(f"{path}.{key}: {value!r} does not divide the loop rate {loop_rate} Hz "
                        f"(allowed: {loop_rate}/N for whole N)")
        return 0.0, 0
    return float(value), round(divisor)


def _rate_rule(table: Any, loop_rate: float, cores: int, path: str,
               problems: list[str]) -> tuple[int, float, int] | None:
    """The ``rate_hz_at_cores`` rule that applies with ``cores`` cores: (at most N cores, rate,
    divisor) of the smallest N >= cores, or None. The table maps core counts to rates, e.g.
    ``{ 1 = 5.0 }``: with one core (or fewer) run at 5 Hz."""
    def rate_of(value: Any, where: str, problems: list[str]) -> tuple[float, int] | None:
        key = where.rsplit(".", 1)[1]
        rate, divisor = _rate(value, loop_rate, where.rsplit(".", 1)[0], problems, key)
        return (rate, divisor) if divisor else None

    rule = _core_rule(table, cores, f"{path}.rate_hz_at_cores", problems, rate_of)
    return None if rule is None else (rule[0], rule[1][0], rule[1][1])


def _outputs(tables: Any, problems: list[str]) -> dict[str, Any]:
    outputs: dict[str, Any] = {}
    if not isinstance(tables, Mapping):
        problems.append("outputs: expected tables [outputs.<kind>]")
        return outputs
    for name, table in tables.items():
        try:
            config_cls = config_class(name)
        except ConfigError as exc:
            problems.append(str(exc))
            continue
        spec = build(config_cls, table, f"outputs.{name}", problems)
        if spec is not None:
            outputs[name] = spec
    return outputs


def _cross_check(outputs: Mapping[str, Any], estimators: list[str], problems: list[str]) -> None:
    """Checks of the outputs against each other, the estimators and the file system."""
    known = ", ".join(estimators) or "none"
    modbus = outputs.get("modbus")
    for name in sorted(set(modbus.bases()) - set(estimators)) if modbus is not None else ():
        problems.append(f"outputs.modbus.block_bases: no estimator {name!r}; estimators: {known}")
    for section, spec in outputs.items():
        for name in getattr(spec, "estimators", ()):
            if name not in estimators:
                problems.append(f"outputs.{section}.estimators: no estimator {name!r}; "
                                f"estimators: {known}")
    tls = outputs.get("modbus_tls")
    for key in ("cert", "key", "ca") if tls is not None else ():
        path = Path(getattr(tls, key))
        if not path.is_file():
            problems.append(f"outputs.modbus_tls.{key}: {str(path)!r}: "
                            f"{'not a file' if path.exists() else 'no such file'}")
    tcp = outputs.get("modbus_tcp")
    if tcp is not None and tls is not None and tcp.port and tcp.port == tls.port and \
            (tcp.bind == tls.bind or "0.0.0.0" in (tcp.bind, tls.bind) or "::" in (tcp.bind, tls.bind)):
        problems.append(f"outputs.modbus_tls.port: {tls.port} is also outputs.modbus_tcp.port "
                        "(the two servers need their own ports)")


def config_tables(config: Config) -> dict[str, Any]:
    """The config as TOML tables that ``loads`` validates to an equal config: every key with
    its value in force (defaults written out), rates and URLs as declared with their rules."""
    devices = {}
    for device in config.devices.values():
        table = {"url": device.declared_url or device.url, **_fields(device.supervision)}
        if device.fps_at_cores:
            table["fps_at_cores"] = dict(device.fps_at_cores)
        devices[device.name] = table
    estimators = {}
    for est in config.estimators.values():
        table = {"type": est.type, "enabled": est.enabled,
                 "rate_hz": est.declared_rate_hz or est.rate_hz}
        if est.rate_hz_at_cores:
            table["rate_hz_at_cores"] = dict(est.rate_hz_at_cores)
        table |= {"worker": est.worker, **est.devices, **est.results, **_fields(est.params)}
        estimators[est.name] = table
    tables = {"site": _fields(config.site), "loop": _fields(config.loop), "devices": devices,
              "estimators": estimators,
              "outputs": {name: _fields(spec) for name, spec in config.outputs.items()},
              "record": _fields(config.record)}
    return _without_none(tables)


def _without_none(value: Any) -> Any:
    """TOML has no null: a key whose value is None (its default) is left out."""
    if isinstance(value, Mapping):
        return {k: _without_none(v) for k, v in value.items() if v is not None}
    if isinstance(value, tuple):
        return [_without_none(v) for v in value]
    return value


def describe_config(config: Config) -> str:
    """The resolved config as TOML (what check-config prints; ``run --config`` accepts it as it
    is), after comments saying what runs here: device kinds, the rates and URLs the core rules
    chose."""
    import tomli_w

    lines = [f"# resolved from {config.source}",
             f"# {config.loop.available_cores()} core(s); what runs here:"]
    for device in config.devices.values():
        note = f"UNAVAILABLE: {device.unavailable}" if device.unavailable else device.kind
        lines.append(f"#   devices.{device.name}: {note}, {device.url}"
                     + (f" ({device.rate_rule})" if device.rate_rule else ""))
    for est in config.estimators.values():
        lines.append(f"#   estimators.{est.name}: {est.rate_hz:g} Hz, every {est.divisor} loop "
                     f"tick(s), {est.worker}" + (f" ({est.rate_rule})" if est.rate_rule else "")
                     + ("" if est.enabled else ", disabled"))
    return "\n".join(lines) + "\n\n" + tomli_w.dumps(config_tables(config))


def _fields(obj: Any) -> dict[str, Any]:
    return {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj) if f.init}


