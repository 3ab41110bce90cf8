"""[outputs.opcua] read by asyncua's client: address space, units, ranges, status, security, methods."""

from __future__ import annotations

import asyncio
import contextlib
import socket
from pathlib import Path

import pytest
from asyncua import Client, ua
from asyncua.crypto.cert_gen import setup_self_signed_certificate
from asyncua.crypto.security_policies import SecurityPolicyBasic256Sha256
from cryptography.x509.oid import ExtendedKeyUsageOID

from appliance.outputs.points import points
from tests.appliance.broker import free_port
from tests.firmware_bridge.conftest import output, running, wait_for

SITE = "bridge-test"
CLIENT_URI = "urn:fieldsense:test:client"


@pytest.fixture(scope="module")
def pki(tmp_path_factory) -> Path:
    directory = tmp_path_factory.mktemp("opcua-pki")
    trusted = directory / "trusted"
    trusted.mkdir()

    async def make() -> None:
        await setup_self_signed_certificate(directory / "server-key.pem", directory / "server.der",
                                            f"urn:fieldsense:{SITE}:server", "localhost",
                                            [ExtendedKeyUsageOID.SERVER_AUTH], {"commonName": "server"})
        for name in ("client", "stranger"):
            await setup_self_signed_certificate(directory / f"{name}-key.pem", directory / f"{name}.der",
                                                CLIENT_URI, "localhost",
                                                [ExtendedKeyUsageOID.CLIENT_AUTH], {"commonName": name})
    asyncio.run(make())
    (trusted / "client.der").write_bytes((directory / "client.der").read_bytes())
    return directory


def section(pki: Path, port: int, extra: str = "") -> str:
    return (f'[outputs.opcua]\nendpoint = "opc.tcp://127.0.0.1:{port}"\n'
            f'cert = "{pki / "server.der"}"\nkey = "{pki / "server-key.pem"}"\n'
            f'trusted_clients = "{pki / "trusted"}"\n{extra}')


async def secure_client(pki: Path, port: int, who: str = "client", user_cert: bool = True) -> Client:
    client = Client(f"opc.tcp://127.0.0.1:{port}", timeout=10)
    client.application_uri = CLIENT_URI
    await client.set_security(SecurityPolicyBasic256Sha256, str(pki / f"{who}.der"),
                              str(pki / f"{who}-key.pem"), mode=ua.MessageSecurityMode.SignAndEncrypt)
    if user_cert:
        await client.load_client_certificate(str(pki / f"{who}.der"))
        await client.load_private_key(pki / f"{who}-key.pem")
    return client


async def node(client: Client, *path: str):
    ns = await client.get_namespace_index(f"urn:fieldsense:{SITE}")
    return await client.nodes.objects.get_child([f"{ns}:{p}" for p in path])


async def child_names(client: Client, parent) -> set[str]:
    return {(await c.read_browse_name()).Name for c in await parent.get_children()}


def test_address_space_from_the_register_map(pki):
    port = free_port()
    with running(section(pki, port)) as appliance:
        opcua = output(appliance, "OpcuaOutput")
        wait_for(lambda: opcua.updates > 3, what="values shown")
        table = points(opcua.catalogue)

        async def read() -> dict:
            client = await secure_client(pki, port)
            async with client:
                system = await node(client, SITE, "system")
                stats = await node(client, SITE, "scene_stats")
                beat1 = await (await node(client, SITE, "system", "heartbeat")).read_value()
                mean = await node(client, SITE, "scene_stats", "mean_r")
                rate = await node(client, SITE, "system", "loop_rate")
                status = await node(client, SITE, "scene_stats", "status")
                await asyncio.sleep(0.3)
                beat2 = await (await node(client, SITE, "system", "heartbeat")).read_value()
                units = await _property(rate, "EngineeringUnits")
                return {
                    "system": await child_names(client, system),
                    "stats": await child_names(client, stats),
                    "beats": (beat1, beat2),
                    "mean": await mean.read_data_value(),
                    "mean_type": await mean.read_data_type_as_variant_type(),
                    "range": await _property(mean, "EURange"),
                    "units": units,
                    "enum": await _property(status, "EnumStrings"),
                    "status": await status.read_value(),
                    "types": [(await n.read_type_definition()).Identifier
                              for n in (mean, rate, status)],
                    "status_props": await child_names(client, status),
                    "counter_props": await child_names(client, await node(
                        client, SITE, "system", "heartbeat")),
                }
        got = asyncio.run(read())
    assert got["system"] == {p.name for p in table["system"]}  # the register map's fields
    assert {p.name for p in table["scene_stats"]} <= got["stats"]  # and methods beside them
    assert "enable" in got["stats"]
    assert got["beats"][1] != got["beats"][0]
    mean = got["mean"]
    assert mean.StatusCode.is_good() and 0 < mean.Value.Value < 255
    assert got["mean_type"] == ua.VariantType.Float
    assert mean.SourceTimestamp is not None and mean.SourceTimestamp != mean.ServerTimestamp
    assert (got["range"].Low, got["range"].High) == (0.0, 255.0)
    assert got["units"].DisplayName.Text == "Hz" and got["units"].UnitId == 4740186  # "HTZ"
    assert [t.Text for t in got["enum"]][:2] == ["no_data", "valid"]
    assert got["status"] == 1
    assert got["types"] == [ua.ObjectIds.AnalogItemType, ua.ObjectIds.AnalogItemType,
                            ua.ObjectIds.MultiStateDiscreteType]
    assert got["status_props"] == {"EnumStrings"}  # no units, no range on an enumeration
    assert got["counter_props"] == {"EURange"}  # no unit, no EngineeringUnits


async def _property(parent, name: str):
    """The standard property ``name``: its browse name is in namespace 0 (0:EURange, ...)."""
    for child in await parent.get_properties():
        if await child.read_browse_name() == ua.QualifiedName(name, 0):
            return await child.read_value()
    raise AssertionError(f"no property {name}")


def test_anonymous_and_untrusted_clients_and_commands_are_refused(pki):
    port = free_port()
    with running(section(pki, port)) as appliance:
        async def attempt(**kwargs) -> bool:
            client = await secure_client(pki, port, **kwargs)
            try:
                async with client:
                    return True
            except Exception:
                return False

        async def plain() -> bool:
            try:
                async with Client(f"opc.tcp://127.0.0.1:{port}", timeout=10):
                    return True
            except Exception:
                return False

        assert asyncio.run(attempt())
        assert not asyncio.run(attempt(user_cert=False))  # anonymous session: off
        assert not asyncio.run(attempt(who="stranger"))  # not in trusted_clients
        assert not asyncio.run(plain())  # security policy None is not listed
        # commands: refused while allow_writes is off (the default)
        wait_for(lambda: output(appliance, "OpcuaOutput").updates > 1, what="values")
        assert asyncio.run(call_enable(pki, port, 0)).value == ua.StatusCodes.BadUserAccessDenied
        assert all(e.enabled for e in appliance.loop.system_status().estimators)


def test_policy_none_and_anonymous_when_configured(pki):
    port = free_port()
    extra = 'security_policies = ["None"]\nallow_anonymous = true\n'
    text = f'[outputs.opcua]\nendpoint = "opc.tcp://127.0.0.1:{port}"\n{extra}'
    with running(text) as appliance:
        wait_for(lambda: output(appliance, "OpcuaOutput").updates > 1, what="values")

        async def read() -> int:
            async with Client(f"opc.tcp://127.0.0.1:{port}", timeout=10) as client:
                return await (await node(client, SITE, "system", "map_version")).read_value()
        assert asyncio.run(read()) == 1


async def call_enable(pki: Path, port: int, value: int) -> ua.StatusCode:
    client = await secure_client(pki, port)
    async with client:
        stats = await node(client, SITE, "scene_stats")
        method = await node(client, SITE, "scene_stats", "enable")
        try:
            await stats.call_method(method, ua.Variant(value, ua.VariantType.Int32))
            return ua.StatusCode(ua.StatusCodes.Good)
        except ua.UaStatusCodeError as exc:
            return ua.StatusCode(exc.code)


async def read_status(pki: Path, port: int) -> tuple[int, ua.StatusCode]:
    """The status word, and the StatusCode of a declared output beside it."""
    client = await secure_client(pki, port)
    async with client:
        word = await (await node(client, SITE, "scene_stats", "status")).read_value()
        mean = await (await node(client, SITE, "scene_stats", "mean_r")
                      ).read_data_value(raise_on_bad_status=False)
        return word, mean.StatusCode


def test_methods_act_at_the_next_tick_when_allowed(pki):
    port = free_port()
    with running(section(pki, port, "allow_writes = true\n")) as appliance:
        wait_for(lambda: output(appliance, "OpcuaOutput").updates > 1, what="values")
        assert asyncio.run(call_enable(pki, port, 7)).value == ua.StatusCodes.BadOutOfRange
        assert asyncio.run(call_enable(pki, port, 0)).is_good()
        assert not appliance.loop.system_status().estimators[0].enabled
        _, code = wait_for(lambda: (s := asyncio.run(read_status(pki, port)))[0] == 5 and s,
                           what="status disabled")
        assert code.value == ua.StatusCodes.BadOutOfService


def test_a_taken_port_is_logged_and_the_appliance_runs_on(caplog):
    import socket

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        text = (f'[outputs.opcua]\nendpoint = "opc.tcp://127.0.0.1:{port}"\n'
                'security_policies = ["None"]\nallow_anonymous = true\n')
        with running(text) as appliance:
            ticks = appliance.loop.executed
            wait_for(lambda: appliance.loop.executed > ticks + 3, what="the loop going on")
            assert not output(appliance, "OpcuaOutput").listening.is_set()
    assert any("cannot listen" in r.getMessage() for r in caplog.records)


def _raw(port: int) -> socket.socket:
    return socket.create_connection(("127.0.0.1", port), timeout=10)


def test_an_oversized_message_is_cut_at_its_header_and_honest_clients_go_on(pki):
    import time

    port = free_port()
    with running(section(pki, port)) as appliance:
        opcua = output(appliance, "OpcuaOutput")
        wait_for(lambda: opcua.listening.is_set(), what="listening")
        attacker = _raw(port)
        attacker.sendall(b"HELF" + (2**32 - 1).to_bytes(4, "little"))  # a 4 GiB Hello
        closed, deadline = False, time.monotonic() + 10
        while not closed and time.monotonic() < deadline:
            try:
                attacker.sendall(b"\0" * 65536)
            except OSError:
                closed = True
        attacker.close()
        assert closed, "the server kept reading a 4 GiB Hello"
        assert opcua.counters()["opcua_dropped"] >= 1
        garbage = _raw(port)
        garbage.sendall(b"GET / HTTP/1.1\r\n\r\n")  # not OPC UA
        garbage.settimeout(10)
        with contextlib.suppress(ConnectionResetError):
            assert garbage.recv(100) == b""
        garbage.close()
        assert opcua.counters()["opcua_dropped"] >= 2

        async def read() -> int:
            client = await secure_client(pki, port)
            async with client:
                return await (await node(client, SITE, "system", "heartbeat")).read_value()
        assert asyncio.run(read()) >= 0


def test_a_connection_flood_leaves_room_for_an_honest_client(pki):
    port = free_port()
    with running(section(pki, port, "max_connections = 20\n")) as appliance:
        opcua = output(appliance, "OpcuaOutput")
        wait_for(lambda: opcua.listening.is_set(), what="listening")
        idle = [_raw(port) for _ in range(60)]  # never say Hello

        async def read() -> int:
            client = await secure_client(pki, port)
            async with client:
                return await (await node(client, SITE, "system", "heartbeat")).read_value()
        assert asyncio.run(read()) >= 0
        assert opcua.counters()["opcua_refused"] >= 40
        assert len(opcua.guard.open) <= 20
        for sock in idle:
            sock.close()
