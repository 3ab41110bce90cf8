"""Sparkplug B payloads, encoded with Eclipse Tahu's ``sparkplug_b.proto`` (compiled by protobuf).

Values go in the fields Tahu's encoders fill and its decoders read: Int8/Int16/Int32/UInt8/UInt16
in ``int_value`` (signed ones as two's complement, 32 bit), Int64/UInt32/UInt64/DateTime in
``long_value`` (signed as 64-bit two's complement), Float, Double, Boolean and String in their own
fields. ``bdSeq`` is an Int64 metric. DATA messages keep each metric's ``datatype``: Tahu's
JavaScript decoder reads a value only through it.

Births carry every metric's name, data type and current value, and as metric properties its unit
(``engUnit``), valid range (``engLow``/``engHigh``), description (``Documentation``) and, for
enumerations, ``labels`` (``"0=no_data,1=valid,..."``): the property names Ignition's MQTT Engine
reads. Imported only when ``[outputs.mqtt]`` (or ``fieldsense fleet``) is used.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

from google.protobuf.message import DecodeError

from appliance.outputs.points import Point
from appliance.outputs.tahu import sparkplug_b_pb2 as pb

NAMESPACE = "spBv1.0"
BD_SEQ = "bdSeq"
REBIRTH = "Node Control/Rebirth"
DATATYPES: dict[str, int] = {"float32": pb.Float, "int16": pb.Int16, "uint16": pb.UInt16,
                             "int32": pb.Int32, "uint32": pb.UInt32}
# int_value (a uint32 field) and long_value (uint64): which types Tahu puts in which
INT_FIELD: frozenset[int] = frozenset({pb.Int8, pb.Int16, pb.Int32, pb.UInt8, pb.UInt16})
LONG_FIELD: frozenset[int] = frozenset({pb.Int64, pb.UInt32, pb.UInt64, pb.DateTime})
SIGNED_BITS: dict[int, int] = {pb.Int8: 8, pb.Int16: 16, pb.Int32: 32, pb.Int64: 64}
OTHER_FIELD: dict[int, str] = {pb.Float: "float_value", pb.Double: "double_value",
                               pb.Boolean: "boolean_value", pb.String: "string_value",
                               pb.Text: "string_value", pb.UUID: "string_value"}

Metric = pb.Payload.Metric


def topic(group: str, kind: str, edge: str, device: str = "") -> str:
    """``spBv1.0/<group>/<NBIRTH|NDATA|...>/<edge node>[/<device>]``."""
    return "/".join([NAMESPACE, group, kind, edge] + ([device] if device else []))


def _field(dtype: int) -> str:
    if dtype in INT_FIELD:
        return "int_value"
    if dtype in LONG_FIELD:
        return "long_value"
    return OTHER_FIELD[dtype]


def _set_value(target: Any, dtype: int, value: Any) -> None:
    """Put ``value`` in the field Tahu uses for ``dtype`` (``target``: a Metric or PropertyValue)."""
    if value is None:
        target.is_null = True
        return
    name = _field(dtype)
    if name == "int_value":
        value = int(value) & 0xFFFFFFFF
    elif name == "long_value":
        value = int(value) & 0xFFFFFFFFFFFFFFFF
    setattr(target, name, value)


def _value(dtype: int, source: Any) -> Any:
    """The value of a decoded Metric or PropertyValue, as the type says (None when null)."""
    which = source.WhichOneof("value")
    if source.is_null or which is None:
        return None
    value = getattr(source, which)
    bits = SIGNED_BITS.get(dtype)
    if bits and which in ("int_value", "long_value"):
        value &= (1 << bits) - 1
        if value >= 1 << (bits - 1):
            value -= 1 << bits
    return value


def new_metric(name: str, dtype: int, value: Any, timestamp_ms: int | None,
               historical: bool = False) -> Metric:
    out = Metric(name=name, datatype=dtype)
    if timestamp_ms is not None:
        out.timestamp = timestamp_ms
    if historical:
        out.is_historical = True
    _set_value(out, dtype, value)
    return out


def metric(point: Point, value: float | int | None, timestamp_ms: int,
           historical: bool = False) -> Metric:
    return new_metric(point.name, DATATYPES[point.field.dtype], value, timestamp_ms, historical)


def _properties(point: Point) -> list[tuple[str, int, Any]]:
    fld = point.field
    props: list[tuple[str, int, Any]] = [
        ("engUnit", pb.String, fld.unit),
        ("engLow", pb.Double, float(fld.low)),
        ("engHigh", pb.Double, float(fld.high)),
        ("Documentation", pb.String, fld.description),
    ]
    if fld.labels:
        props.append(("labels", pb.String, ",".join(fld.labels)))
    return props


def _described(point: Point, value: float | int | None, timestamp_ms: int) -> Metric:
    out = metric(point, value, timestamp_ms)
    for key, dtype, prop_value in _properties(point):
        out.properties.keys.append(key)
        prop = out.properties.values.add(type=dtype)
        _set_value(prop, dtype, prop_value)
    return out


def _payload(timestamp_ms: int | None, seq: int | None, metrics: Iterable[Metric]) -> bytes:
    payload = pb.Payload()
    if timestamp_ms is not None:
        payload.timestamp = timestamp_ms
    if seq is not None:
        payload.seq = seq
    payload.metrics.extend(metrics)
    return payload.SerializeToString()


def node_birth(timestamp_ms: int, bd_seq: int, points: Iterable[Point],
               values: Mapping[str, float | int | None]) -> bytes:
    """NBIRTH: seq 0, bdSeq (Int64), the rebirth control, every system metric."""
    metrics = [new_metric(BD_SEQ, pb.Int64, bd_seq, timestamp_ms),
               new_metric(REBIRTH, pb.Boolean, False, timestamp_ms)]
    metrics += [_described(p, values.get(p.name), timestamp_ms) for p in points]
    return _payload(timestamp_ms, 0, metrics)


def device_birth(timestamp_ms: int, seq: int, points: Iterable[Point],
                 values: Mapping[str, float | int | None], data_ms: int | None) -> bytes:
    metrics = [_described(p, values.get(p.name), data_ms or timestamp_ms) for p in points]
    return _payload(timestamp_ms, seq, metrics)


def data(kind: str, timestamp_ms: int, seq: int, metrics: Iterable[Metric]) -> bytes:
    """NDATA or DDATA (``kind``) of ``metrics``."""
    del kind  # one payload shape for both; the topic says which
    return _payload(timestamp_ms, seq, metrics)


def node_death(bd_seq: int) -> bytes:
    """NDEATH (the MQTT will): only the bdSeq of the session it ends, no seq."""
    return _payload(None, None, [new_metric(BD_SEQ, pb.Int64, bd_seq, None)])


def rebirth_command(timestamp_ms: int) -> bytes:
    """What a host sends (NCMD) to ask a node to publish its births again."""
    return _payload(timestamp_ms, None, [new_metric(REBIRTH, pb.Boolean, True, timestamp_ms)])


@dataclass(frozen=True, slots=True)
class Decoded:
    """A decoded Sparkplug message: topic parts and metrics by name."""

    kind: str
    group: str
    edge: str
    device: str
    timestamp: int | None
    seq: int | None
    metrics: dict[str, Any] = field(default_factory=dict)
    historical: dict[str, bool] = field(default_factory=dict)
    timestamps: dict[str, int | None] = field(default_factory=dict)
    properties: dict[str, dict[str, Any]] = field(default_factory=dict)
    datatypes: dict[str, int] = field(default_factory=dict)


def decode(topic_text: str, raw: bytes) -> Decoded:
    """Decode any Sparkplug B message on ``spBv1.0/...``; raises ValueError when it is not one."""
    parts = topic_text.split("/")
    if len(parts) not in (4, 5) or parts[0] != NAMESPACE:
        raise ValueError(f"{topic_text}: not a Sparkplug B topic")
    try:
        payload = pb.Payload.FromString(raw)
    except DecodeError as exc:
        raise ValueError(f"{topic_text}: not a Sparkplug B payload: {exc}") from exc
    out = Decoded(parts[2], parts[1], parts[3], parts[4] if len(parts) == 5 else "",
                  payload.timestamp if payload.HasField("timestamp") else None,
                  payload.seq if payload.HasField("seq") else None)
    for pbm in payload.metrics:
        name = pbm.name or f"alias:{pbm.alias}"
        out.metrics[name] = _value(pbm.datatype, pbm)
        out.datatypes[name] = pbm.datatype
        out.historical[name] = pbm.is_historical
        out.timestamps[name] = pbm.timestamp if pbm.HasField("timestamp") else None
        if pbm.HasField("properties"):
            out.properties[name] = {key: _value(value.type, value) for key, value in
                                    zip(pbm.properties.keys, pbm.properties.values, strict=False)}
    return out
