"""Sparkplug B payloads through ``pysparkplug`` (Eclipse Tahu's ``sparkplug_b.proto`` compiled).

Births carry every metric's name, Sparkplug data type and current value, and as metric
properties its unit (``engUnit``), valid range (``engLow``/``engHigh``), description
(``Documentation``) and, for enumerations, ``labels`` (``"0=no_data,1=valid,..."``): the
property names Ignition's MQTT Engine reads. pysparkplug's metric class has no properties, so
they are added to its encoded birth through the same protobuf schema. Imported only when
``[outputs.mqtt]`` (or ``fieldsense fleet``) is used.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import pysparkplug as spb
from pysparkplug import _protobuf as pb  # the compiled Tahu schema (PropertySet is not wrapped)

from appliance.outputs.points import Point

NAMESPACE = "spBv1.0"
BD_SEQ = "bdSeq"
REBIRTH = "Node Control/Rebirth"
DATATYPES = {"float32": spb.DataType.FLOAT, "int16": spb.DataType.INT16,
             "uint16": spb.DataType.UINT16, "int32": spb.DataType.INT32,
             "uint32": spb.DataType.UINT32}


def topic(group: str, kind: str, edge: str, device: str = "") -> str:
    """``spBv1.0/<group>/<NBIRTH|NDATA|...>/<edge node>[/<device>]``."""
    return "/".join([NAMESPACE, group, kind, edge] + ([device] if device else []))


def metric(point: Point, value: float | int | None, timestamp_ms: int,
           historical: bool = False) -> spb.Metric:
    return spb.Metric(timestamp=timestamp_ms, name=point.name, datatype=DATATYPES[point.field.dtype],
                      value=value, is_null=value is None, is_historical=historical)


def _properties(point: Point) -> list[tuple[str, spb.DataType, Any]]:
    fld = point.field
    props: list[tuple[str, spb.DataType, Any]] = [
        ("engUnit", spb.DataType.STRING, fld.unit),
        ("engLow", spb.DataType.DOUBLE, float(fld.low)),
        ("engHigh", spb.DataType.DOUBLE, float(fld.high)),
        ("Documentation", spb.DataType.STRING, fld.description),
    ]
    if fld.labels:
        props.append(("labels", spb.DataType.STRING, ",".join(fld.labels)))
    return props


def _add_properties(raw: bytes, points: Mapping[str, Point]) -> bytes:
    payload = pb.Payload.FromString(raw)
    for pbm in payload.metrics:
        point = points.get(pbm.name)
        if point is None:
            continue
        for key, dtype, value in _properties(point):
            pbm.properties.keys.append(key)
            prop = pbm.properties.values.add()
            prop.type = dtype
            setattr(prop, "string_value" if dtype == spb.DataType.STRING else "double_value", value)
    return payload.SerializeToString()


def node_birth(timestamp_ms: int, bd_seq: int, points: Iterable[Point],
               values: Mapping[str, float | int | None]) -> bytes:
    """NBIRTH: seq 0, bdSeq, the rebirth control, every system metric."""
    pts = {p.name: p for p in points}
    metrics = [spb.Metric(timestamp_ms, BD_SEQ, spb.DataType.UINT64, value=bd_seq),
               spb.Metric(timestamp_ms, REBIRTH, spb.DataType.BOOLEAN, value=False)]
    metrics += [metric(p, values.get(p.name), timestamp_ms) for p in pts.values()]
    return _add_properties(spb.NBirth(timestamp_ms, 0, tuple(metrics)).encode(), pts)


def device_birth(timestamp_ms: int, seq: int, points: Iterable[Point],
                 values: Mapping[str, float | int | None], data_ms: int | None) -> bytes:
    pts = {p.name: p for p in points}
    metrics = tuple(metric(p, values.get(p.name), data_ms or timestamp_ms) for p in pts.values())
    return _add_properties(spb.DBirth(timestamp_ms, seq, metrics).encode(), pts)


def data(kind: str, timestamp_ms: int, seq: int, metrics: Iterable[spb.Metric]) -> bytes:
    cls = spb.NData if kind == "NDATA" else spb.DData
    return cls(timestamp_ms, seq, tuple(metrics)).encode(include_dtypes=True)


def node_death(bd_seq: int) -> bytes:
    """NDEATH (the MQTT will): only the bdSeq of the session it ends."""
    return spb.NDeath(None, spb.Metric(None, BD_SEQ, spb.DataType.UINT64, value=bd_seq)).encode()


def rebirth_command(timestamp_ms: int) -> bytes:
    """What a host sends (NCMD) to ask a node to publish its births again."""
    return spb.NCmd(timestamp_ms, (spb.Metric(timestamp_ms, REBIRTH, spb.DataType.BOOLEAN,
                                              value=True),)).encode(include_dtypes=True)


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


def decode(topic_text: str, raw: bytes) -> Decoded:
    """Decode any Sparkplug B message on ``spBv1.0/...``; raises ValueError when it is not one."""
    parts = topic_text.split("/")
    if len(parts) not in (4, 5) or parts[0] != NAMESPACE:
        raise ValueError(f"{topic_text}: not a Sparkplug B topic")
    try:
        payload = pb.Payload.FromString(raw)
    except Exception as exc:  # protobuf's DecodeError is not exported under one name
        raise ValueError(f"{topic_text}: not a Sparkplug B payload: {exc}") from exc
    out = Decoded(parts[2], parts[1], parts[3], parts[4] if len(parts) == 5 else "",
                  payload.timestamp if payload.HasField("timestamp") else None,
                  payload.seq if payload.HasField("seq") else None)
    for pbm in payload.metrics:
        metric_ = spb.Metric.from_pb(pbm)
        name = metric_.name or f"alias:{metric_.alias}"
        out.metrics[name] = None if metric_.is_null else metric_.value
        out.historical[name] = metric_.is_historical
        out.timestamps[name] = metric_.timestamp
        if pbm.HasField("properties"):
            out.properties[name] = {
                key: getattr(value, value.WhichOneof("value")) if value.WhichOneof("value") else None
                for key, value in zip(pbm.properties.keys, pbm.properties.values, strict=False)}
    return out
