"""Modbus/TCP Security: mutual TLS with certificates made here by the openssl CLI."""

from __future__ import annotations

import socket
import ssl
import subprocess
from pathlib import Path

import pytest
from pymodbus.client import ModbusTlsClient

from appliance.errors import ConfigError
from tests.firmware_bridge.conftest import output, running, wait_for
from tests.system_tools import need_tool

ROLE_OID = "1.3.6.1.4.1.50316.802.1"  # Modbus/TCP Security role extension
READ_HEARTBEAT = bytes.fromhex("000100000006010400010001")  # fc4 at 1, count 1


def _openssl(*args: str, cwd: Path) -> None:
    subprocess.run([need_tool("openssl"), *args], cwd=cwd, check=True, capture_output=True, timeout=60)


def _ca(directory: Path, name: str) -> None:
    _openssl("req", "-x509", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes",
             "-keyout", f"{name}.key", "-out", f"{name}.pem", "-days", "2", "-subj", f"/CN={name}",
             cwd=directory)


def _signed(directory: Path, name: str, ca: str, extensions: str) -> None:
    _openssl("req", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes",
             "-keyout", f"{name}.key", "-out", f"{name}.csr", "-subj", f"/CN={name}", cwd=directory)
    (directory / f"{name}.ext").write_text(extensions)
    _openssl("x509", "-req", "-in", f"{name}.csr", "-CA", f"{ca}.pem", "-CAkey", f"{ca}.key",
             "-CAcreateserial", "-out", f"{name}.pem", "-days", "2", "-extfile", f"{name}.ext",
             cwd=directory)


@pytest.fixture(scope="module")
def pki(tmp_path_factory) -> Path:
    directory = tmp_path_factory.mktemp("pki")
    _ca(directory, "ca")
    _ca(directory, "rogue_ca")
    _signed(directory, "server", "ca", "subjectAltName=IP:127.0.0.1\nextendedKeyUsage=serverAuth\n")
    client_ext = f"extendedKeyUsage=clientAuth\n{ROLE_OID}=ASN1:UTF8String:operator\n"
    _signed(directory, "operator", "ca", client_ext)
    _signed(directory, "intruder", "rogue_ca", client_ext)
    _signed(directory, "viewer", "ca", client_ext.replace("operator", "viewer"))
    return directory


def _context(pki: Path, who: str | None) -> ssl.SSLContext:
    context = ssl.SSLContext(ssl.PROTOCOL_TLS_CLIENT)
    context.check_hostname = False  # pymodbus' sync TLS client passes no server name
    context.load_verify_locations(pki / "ca.pem")
    if who:
        context.load_cert_chain(pki / f"{who}.pem", pki / f"{who}.key")
    return context


def _refused(port: int, context: ssl.SSLContext) -> bool:
    """True when the server ends the connection at or right after the handshake."""
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=5) as raw, \
                context.wrap_socket(raw) as sock:
            sock.sendall(READ_HEARTBEAT)
            return sock.recv(64) == b""
    except (ssl.SSLError, ConnectionResetError, BrokenPipeError):
        return True


def test_tls_admits_only_clients_signed_by_the_ca(pki):
    text = (f'[outputs.modbus_tls]\nport = 0\ncert = "{pki / "server.pem"}"\n'
            f'key = "{pki / "server.key"}"\nca = "{pki / "ca.pem"}"\n')
    with running(text) as appliance:
        server = output(appliance, "ModbusTlsOutput")
        port = wait_for(lambda: server.address, what="listening")[1]
        client = ModbusTlsClient("127.0.0.1", port=port, sslctx=_context(pki, "operator"), timeout=3)
        try:
            assert client.connect()
            first = client.read_input_registers(0, count=3, device_id=1).registers
            assert first[0] == 1
            wait_for(lambda: client.read_input_registers(1, count=1, device_id=1).registers[0]
                     != first[1], what="the heartbeat over TLS")
        finally:
            client.close()
        assert _refused(port, _context(pki, None))
        assert _refused(port, _context(pki, "intruder"))
        # under TLS 1.3 the client may see the close before the server has counted the refusal
        wait_for(lambda: server.gate.refused == 2, what="both refusals counted")


def test_only_listed_roles_may_write(pki):
    text = (f'[outputs.modbus]\nallow_writes = true\n[outputs.modbus_tls]\nport = 0\n'
            f'cert = "{pki / "server.pem"}"\nkey = "{pki / "server.key"}"\nca = "{pki / "ca.pem"}"\n'
            'write_roles = ["operator"]\n')
    with running(text) as appliance:
        port = wait_for(lambda: output(appliance, "ModbusTlsOutput").address, what="listening")[1]
        viewer = ModbusTlsClient("127.0.0.1", port=port, sslctx=_context(pki, "viewer"), timeout=3)
        operator = ModbusTlsClient("127.0.0.1", port=port, sslctx=_context(pki, "operator"), timeout=3)
        try:
            assert viewer.connect() and operator.connect()
            assert not viewer.read_input_registers(0, count=2, device_id=1).isError()
            reply = viewer.write_register(9010, 0, device_id=1)
            assert reply.isError() and reply.exception_code == 1  # unauthorised role
            assert not operator.write_register(9010, 0, device_id=1).isError()
            wait_for(lambda: not appliance.loop.runners[0].enabled, what="the operator's command")
            reply = viewer.write_register(9010, 1, device_id=1)
            assert reply.isError() and reply.exception_code == 1
        finally:
            viewer.close()
            operator.close()


def test_the_role_is_read_from_the_certificate(pki):
    from cryptography import x509
    from cryptography.hazmat.primitives.serialization import Encoding

    from firmware_bridge.gate import certificate_role

    def der(name: str) -> bytes:
        return x509.load_pem_x509_certificate((pki / f"{name}.pem").read_bytes()).public_bytes(
            Encoding.DER)

    assert certificate_role(der("operator")) == "operator"
    assert certificate_role(der("viewer")) == "viewer"
    assert certificate_role(der("server")) == ""
    assert certificate_role(None) == ""


def test_tls_files_that_do_not_load_are_config_errors(pki, tmp_path):
    bad = tmp_path / "empty.pem"
    bad.write_text("")
    text = (f'[outputs.modbus_tls]\nport = 0\ncert = "{bad}"\n'
            f'key = "{pki / "server.key"}"\nca = "{pki / "ca.pem"}"\n')
    with pytest.raises(ConfigError, match=r"outputs\.modbus_tls\.cert"), running(text):
        pass


def _tls_text(pki: Path, extra: str = "") -> str:
    return (f'[outputs.modbus_tls]\nport = 0\ncert = "{pki / "server.pem"}"\n'
            f'key = "{pki / "server.key"}"\nca = "{pki / "ca.pem"}"\n{extra}')


def test_outsiders_are_refused_before_the_handshake(pki):
    with running(_tls_text(pki, 'allowed_clients = ["127.0.0.1/32"]\n')) as appliance:
        server = output(appliance, "ModbusTlsOutput")
        port = wait_for(lambda: server.address, what="listening")[1]
        with socket.socket() as raw:
            raw.settimeout(5)
            raw.bind(("127.0.0.2", 0))
            raw.connect(("127.0.0.1", port))
            assert raw.recv(64) == b""  # closed at once, before any ClientHello was sent
        assert server.gate.refused == 1


def test_handshakes_time_out_and_free_their_slot(pki):
    extra = "handshake_timeout_s = 0.5\nmax_connections = 2\nidle_timeout_s = 0\n"
    with running(_tls_text(pki, extra)) as appliance:
        server = output(appliance, "ModbusTlsOutput")
        port = wait_for(lambda: server.address, what="listening")[1]
        silent = [socket.create_connection(("127.0.0.1", port), timeout=5) for _ in range(2)]
        try:
            for sock in silent:  # bare TCP, no ClientHello: closed after handshake_timeout_s
                assert sock.recv(64) == b""
            wait_for(lambda: server.gate.active == 0, what="the handshakes' slots to free")
            assert server.gate.refused == 2
            client = ModbusTlsClient("127.0.0.1", port=port, sslctx=_context(pki, "operator"),
                                     timeout=3)
            try:
                assert client.connect()
                assert not client.read_input_registers(0, count=1, device_id=1).isError()
            finally:
                client.close()
        finally:
            for sock in silent:
                sock.close()
