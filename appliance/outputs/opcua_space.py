"""The OPC UA address space of ``[outputs.opcua]``: objects, variables, properties, methods.

Variables are of OPC UA Part 8's types: AnalogItemType (``0:EURange``, ``0:EngineeringUnits``
with a UNECE code) for values with a range, MultiStateDiscreteType (``0:EnumStrings``, no units)
for enumerations."""

from __future__ import annotations

from collections.abc import Mapping
from datetime import UTC, datetime
from typing import Any

from asyncua import Server, ua

from appliance.estimator import Status
from appliance.outputs.points import BlockValues, Point
from appliance.outputs.state import CommandDef

VARIANTS = {"float32": "Float", "int16": "Int16", "uint16": "UInt16", "int32": "Int32",
            "uint32": "UInt32"}
UNSIGNED = frozenset({"uint16", "uint32"})  # MultiStateDiscreteType's value is a UInteger
# unit text of the declared outputs -> UNECE Recommendation 20 common code (OPC UA Part 8)
UNECE = {"Hz": "HTZ", "m/s": "MTS", "s": "SEC", "ms": "C26", "deg": "DD", "m": "MTR", "1": "C62",
         "1/1000": "NX"}
UNITS_URI = "http://www.opcfoundation.org/UA/units/un/cefact"
# result status -> the StatusCode of the block's values
STATUS_CODES = {Status.VALID: "Good", Status.STALE: "UncertainLastUsableValue",
                Status.NO_DATA: "BadWaitingForInitialData", Status.ERROR: "BadInternalError",
                Status.CALIBRATING: "UncertainInitialValue", Status.DISABLED: "BadOutOfService",
                Status.NOT_VISIBLE: "UncertainNoCommunicationLastUsableValue"}


HEADER = ("status", "quality", "sequence")  # always Good: they say what the values are worth


def unit_id(code: str) -> int:
    """OPC UA Part 8: a UNECE common code packed into an Int32, one byte a character."""
    value = 0
    for char in code:
        value = (value << 8) | ord(char)
    return value


def status_code(block: BlockValues) -> str:
    return STATUS_CODES.get(block.status, "Good") if block.status is not None else "Good"


def timestamp(epoch: float | None) -> datetime | None:
    return datetime.fromtimestamp(epoch, UTC) if epoch else None


def enum_strings(labels: tuple[str, ...]) -> list[str] | None:
    """``("0=no_data", "1=valid")`` -> ``["no_data", "valid"]`` when numbered 0..n-1."""
    names = []
    for index, text in enumerate(labels):
        number, _, name = text.partition("=")
        if number != str(index):
            return None
        names.append(name)
    return names or None


class AddressSpace:
    """Builds the nodes once; ``show`` writes a tick's values (only those that changed)."""

    def __init__(self, server: Server, output: Any) -> None:
        """``output``: the ``OpcuaOutput`` (site, points, catalogue, ``command``)."""
        self.server = server
        self.output = output
        self.nodes: dict[tuple[str, str], tuple[Any, Any, str]] = {}  # -> (node, variant, dtype)
        self.shown: dict[tuple[str, str], tuple[Any, str, Any]] = {}
        self.ns = 0

    async def build(self) -> None:
        output = self.output
        self.ns = await self.server.register_namespace(f"urn:fieldsense:{output.site}")
        site = await self.server.nodes.objects.add_object(ua.NodeId(output.site, self.ns),
                                                           ua.QualifiedName(output.site, self.ns))
        objects = {}
        for block, pts in output.points.items():
            objects[block] = await site.add_object(ua.NodeId(block, self.ns),
                                                   ua.QualifiedName(block, self.ns))
            for point in pts:
                node = await self._variable(objects[block], point)
                variant = getattr(ua.VariantType, VARIANTS[point.field.dtype])
                self.nodes[(block, point.name)] = (node, variant, point.field.dtype)
        for command in output.catalogue.commands:
            parent = objects.get(command.estimator, site)
            await self._method(parent, command)

    async def _variable(self, parent: Any, point: Point) -> Any:
        """One point: a MultiStateDiscreteType (EnumStrings) for an enumeration, else an
        AnalogItemType (EURange, and EngineeringUnits when it has a unit); the standard
        properties carry namespace 0 browse names, as clients look them up."""
        fld = point.field
        variant = getattr(ua.VariantType, VARIANTS[fld.dtype])
        zero = 0.0 if fld.dtype == "float32" else 0
        node = await parent.add_variable(ua.NodeId(point.path, self.ns),
                                         ua.QualifiedName(point.name, self.ns),
                                         ua.Variant(zero, variant), variant)
        await node.write_attribute(ua.AttributeIds.Description, ua.DataValue(
            ua.Variant(ua.LocalizedText(fld.description), ua.VariantType.LocalizedText)))
        names = enum_strings(fld.labels)
        if fld.labels and not (names and fld.dtype in UNSIGNED):
            raise ValueError(f"{point.path}: labels {fld.labels} are not an enumeration 0..n-1 "
                             "of an unsigned integer")
        if names:
            await self._type(node, ua.ObjectIds.MultiStateDiscreteType)
            strings = await self._standard(node, "EnumStrings", ua.Variant(
                [ua.LocalizedText(n) for n in names], ua.VariantType.LocalizedText))
            await strings.write_attribute(ua.AttributeIds.ValueRank, ua.DataValue(
                ua.Variant(ua.ValueRank.OneDimension, ua.VariantType.Int32)))
            await strings.write_attribute(ua.AttributeIds.ArrayDimensions, ua.DataValue(
                ua.Variant([0], ua.VariantType.UInt32)))
            return node
        await self._type(node, ua.ObjectIds.AnalogItemType)
        await self._standard(node, "EURange", ua.Variant(ua.Range(float(fld.low), float(fld.high))))
        if fld.unit:
            code = UNECE.get(fld.unit)
            info = ua.EUInformation(NamespaceUri=UNITS_URI, UnitId=unit_id(code) if code else -1,
                                    DisplayName=ua.LocalizedText(fld.unit),
                                    Description=ua.LocalizedText(fld.unit))
            await self._standard(node, "EngineeringUnits", ua.Variant(info))
        return node

    async def _standard(self, node: Any, name: str, value: ua.Variant) -> Any:
        """A property defined by OPC UA itself: browse name in namespace 0, node id in ours."""
        return await node.add_property(ua.NodeId(0, self.ns), ua.QualifiedName(name, 0), value.Value,
                                       value.VariantType)

    @staticmethod
    async def _type(node: Any, type_id: int) -> None:
        """Make ``node`` an instance of the standard variable type ``type_id``."""
        await node.delete_reference(ua.NodeId(ua.ObjectIds.BaseDataVariableType),
                                    ua.ObjectIds.HasTypeDefinition, forward=True, bidirectional=False)
        await node.add_reference(ua.NodeId(type_id), ua.ObjectIds.HasTypeDefinition, forward=True,
                                 bidirectional=False)

    async def _method(self, parent: Any, command: CommandDef) -> None:
        short = command.name.rpartition(".")[2]
        output = self.output

        async def call(_parent: Any, *arguments: Any) -> Any:
            if len(arguments) != 1:
                return ua.StatusCode(ua.StatusCodes.BadArgumentsMissing)
            argument = arguments[0]
            return await output.command(command, getattr(argument, "Value", argument))

        value = ua.Argument(Name="value", DataType=ua.NodeId(ua.ObjectIds.Int32), ValueRank=-1,
                            Description=ua.LocalizedText(f"{command.low}..{command.high}: "
                                                         f"{command.description}"))
        await parent.add_method(ua.NodeId(f"{command.name}()", self.ns),
                                ua.QualifiedName(short, self.ns), call, [value], [])

    async def show(self, values: Mapping[str, BlockValues], server_time: float) -> None:
        server_stamp = timestamp(server_time)
        for block, shown in values.items():
            result_code = status_code(shown)
            source = timestamp(shown.data_time) or server_stamp
            for name, value in shown.values.items():
                key = (block, name)
                if key not in self.nodes:
                    continue
                node, variant, dtype = self.nodes[key]
                code = "Good" if name in HEADER else result_code
                last = self.shown.get(key)
                if last is not None and last[0] == value and last[1] == code and last[2] == source:
                    continue
                self.shown[key] = (value, code, source)
                shown_value = value if value is not None else (float("nan")
                                                               if dtype == "float32" else 0)
                status = code if value is not None or code != "Good" else "BadNoData"
                await self.server.write_attribute_value(node.nodeid, ua.DataValue(
                    ua.Variant(shown_value, variant),
                    StatusCode=ua.StatusCode(getattr(ua.StatusCodes, status)),
                    SourceTimestamp=source, ServerTimestamp=server_stamp))
