"""[outputs.web] over real HTTP: strict status JSON, live JPEG views, credentials, limits."""

from __future__ import annotations

import base64
import http.client
import json
import socket
import ssl
import subprocess
import urllib.error
import urllib.request
from pathlib import Path

import pytest

from appliance import config as config_module
from appliance.errors import ConfigError
from tests.firmware_bridge.conftest import output, running, wait_for

SITE = """
[site]
name = "web-test"
[loop]
rate_hz = 30.0
[devices.cam]
url = "sim://testcard?seed=1&fps=30&width=160&height=120"
[devices.pair]
url = "sim://testcard-stereo?seed=1&fps=15&width=160&height=120"
[estimators.scene_stats]
camera = "cam"
rate_hz = 30.0
"""
WEB = '[outputs.web]\nport = 0\n'


def get(url: str, headers: dict[str, str] | None = None, timeout: float = 10.0,
        context: ssl.SSLContext | None = None) -> tuple[int, dict[str, str], bytes]:
    request = urllib.request.Request(url, headers=headers or {})
    try:
        with urllib.request.urlopen(request, timeout=timeout, context=context) as reply:
            return reply.status, dict(reply.headers), reply.read()
    except urllib.error.HTTPError as exc:
        return exc.code, dict(exc.headers), exc.read()


def strict(data: bytes) -> object:
    def refuse(token: str) -> None:
        raise ValueError(f"not strict JSON: {token}")
    return json.loads(data, parse_constant=refuse)


def jpeg_parts(url: str, count: int, timeout: float = 20.0) -> list[bytes]:
    """The first ``count`` JPEG parts of a multipart/x-mixed-replace stream."""
    with urllib.request.urlopen(url, timeout=timeout) as reply:
        assert reply.headers["Content-Type"].startswith("multipart/x-mixed-replace")
        parts: list[bytes] = []
        while len(parts) < count:
            line = reply.readline()
            if line.lower().startswith(b"content-length:"):
                length = int(line.split(b":")[1])
                reply.readline()
                parts.append(reply.read(length))
        return parts


def test_status_is_strict_json_and_changes():
    with running(WEB, SITE) as appliance:
        web = output(appliance, "WebOutput")
        wait_for(lambda: web.latest is not None and web.latest.latest.get("scene_stats"), what="a result")
        status, headers, body = get(web.url + "api/status")
        first = strict(body)
        assert status == 200 and headers["Content-Type"].startswith("application/json")
        assert first["system"]["devices"] == {"cam": "ok", "pair": "ok"}
        assert first["estimators"]["scene_stats"]["status"] == "valid"
        assert isinstance(first["system"]["faults"], list)
        wait_for(lambda: strict(get(web.url + "api/status")[2])["system"]["heartbeat"]
                 != first["system"]["heartbeat"], what="a new heartbeat")


def test_page_is_self_contained_with_a_strict_policy():
    with running(WEB, SITE) as appliance:
        web = output(appliance, "WebOutput")
        status, headers, body = get(web.url)
        assert status == 200
        policy = headers["Content-Security-Policy"]
        assert "default-src 'none'" in policy and "script-src 'self'" in policy
        page = body.decode()
        assert "http://" not in page and "https://" not in page  # nothing from outside
        for asset in ("/static/app.js", "/static/style.css"):
            assert get(web.url + asset[1:])[0] == 200
        assert get(web.url + "static/../config.py")[0] == 404
        info = strict(get(web.url + "api/info")[2])
        assert [d["name"] for d in info["devices"]] == ["cam", "pair"]
        assert strict(get(web.url + "api/registers")[2])["blocks"]
        text = get(web.url + "api/config")[2].decode()
        assert "[outputs.web]" in text and "[devices.cam]" in text


def test_each_device_streams_jpeg_frames_and_a_stereo_pair_side_by_side():
    import cv2
    import numpy as np

    with running(WEB, SITE) as appliance:
        web = output(appliance, "WebOutput")
        cam = jpeg_parts(web.url + "stream/cam", 3)
        assert all(p[:2] == b"\xff\xd8" for p in cam)  # JPEG start-of-image
        assert len(set(cam)) > 1  # the frames move
        pair = cv2.imdecode(np.frombuffer(jpeg_parts(web.url + "stream/pair", 1)[0], np.uint8), 1)
        assert pair.shape[:2] == (120, 320)
        small = cv2.imdecode(np.frombuffer(jpeg_parts(web.url + "stream/cam?width=80", 1)[0], np.uint8), 1)
        assert small.shape[:2] == (60, 80)
        assert get(web.url + "stream/nosuch")[0] == 404
        assert get(web.url + "stream/cam?quality=500")[0] == 400


def test_frames_are_encoded_only_while_viewed_and_once_for_all_viewers():
    with running(WEB, SITE) as appliance:
        web = output(appliance, "WebOutput")
        wait_for(lambda: web.latest is not None and web.latest.slot > 30, what="ticks")
        assert web.site.views == {}  # nobody looked: nothing read or encoded
        import threading

        threads = [threading.Thread(target=jpeg_parts, args=(web.url + "stream/cam", 5)) for _ in range(3)]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join(30)
        view = web.site.views[("cam", None, 80)]
        frames = appliance.devices["cam"].status().samples
        assert view.encoded <= frames  # three viewers, at most one encoding a frame


def test_a_non_loopback_bind_needs_tls_and_a_credential(tmp_path):
    text = SITE + '[outputs.web]\nbind = "0.0.0.0"\n'
    with pytest.raises(ConfigError) as caught:
        config_module.loads(text, source="test", check_devices=False)
    message = str(caught.value)
    assert "outputs.web" in message and "cert" in message and "token_file or password_file" in message
    path = tmp_path / "site.toml"
    path.write_text(text)
    for command in (["check-config", str(path)], ["run", "--config", str(path), "--duration", "1"]):
        done = subprocess.run([*_cli(), *command], capture_output=True, text=True, timeout=120)
        assert done.returncode != 0 and "outputs.web" in done.stderr, command


def _cli() -> list[str]:
    import sys

    return [sys.executable, "-m", "appliance.cli"]


def _certificate(tmp_path: Path) -> tuple[Path, Path]:
    cert, key = tmp_path / "web.pem", tmp_path / "web-key.pem"
    subprocess.run(["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "2",
                    "-subj", "/CN=127.0.0.1", "-keyout", str(key), "-out", str(cert)],
                   check=True, capture_output=True, timeout=60)
    return cert, key


def test_tls_and_credentials(tmp_path):
    cert, key = _certificate(tmp_path)
    token, passwords = tmp_path / "token", tmp_path / "passwords"
    token.write_text("s3cret-token\n")
    passwords.write_text("installer:correct horse\n")
    for path in (token, passwords):
        path.chmod(0o600)
    section = (f'[outputs.web]\nport = 0\ncert = "{cert}"\nkey = "{key}"\n'
               f'token_file = "{token}"\npassword_file = "{passwords}"\n')
    context = ssl.create_default_context(cafile=str(cert))
    context.check_hostname = False
    with running(section, SITE) as appliance:
        web = output(appliance, "WebOutput")
        assert web.url.startswith("https://")
        url = web.url + "api/info"
        assert get(url, context=context)[0] == 401
        assert get(url, {"Authorization": "Bearer wrong"}, context=context)[0] == 401
        assert get(url, {"Authorization": "Bearer s3cret-token"}, context=context)[0] == 200
        basic = base64.b64encode(b"installer:correct horse").decode()
        assert get(url, {"Authorization": f"Basic {basic}"}, context=context)[0] == 200
        with pytest.raises((urllib.error.URLError, http.client.HTTPException, OSError)):
            get(web.url.replace("https://", "http://") + "api/info")  # no plain HTTP on the TLS port


def test_a_credential_file_others_can_read_is_refused(tmp_path):
    token = tmp_path / "token"
    token.write_text("s3cret\n")
    token.chmod(0o644)
    with pytest.raises(Exception, match=r"outputs\.web\.token_file.*readable by others"), \
            running(f'[outputs.web]\nport = 0\ntoken_file = "{token}"\n', SITE):
        pass


def _connect(port: int) -> socket.socket:
    return socket.create_connection(("127.0.0.1", port), timeout=10)


def test_slow_headers_idle_clients_and_stalled_viewers_are_cut_off():
    section = ('[outputs.web]\nport = 0\nmax_connections = 8\nheader_timeout_s = 1.0\n'
               'idle_timeout_s = 3.0\nsend_timeout_s = 1.0\n')
    with running(section, SITE) as appliance:
        web = output(appliance, "WebOutput")
        slow = _connect(web.port)
        slow.sendall(b"GET /api/status HTTP/1.1\r\nHost: x\r\n")  # never finishes its headers
        stalled = _connect(web.port)
        stalled.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        stalled.sendall(b"GET /stream/cam?width=1024&quality=100 HTTP/1.1\r\nHost: x\r\n\r\n")  # never reads
        wait_for(lambda: web.site.connections.timed_out >= 1, timeout=20, what="slow headers cut")
        slow.settimeout(5)
        assert slow.recv(1024) == b""  # closed by the server
        wait_for(lambda: web.site.dropped_viewers >= 1, timeout=60, what="the stalled viewer dropped")
        idle = [_connect(web.port) for _ in range(10)]  # past max_connections: the oldest idle go
        status, _, body = get(web.url + "api/status")
        assert status == 200 and strict(body)
        assert web.site.connections.evicted + web.site.connections.refused >= 2
        assert len(web.site.connections.open) <= 8
        wait_for(lambda: not web.site.connections.open, timeout=20, what="idle connections closed")
        for sock in [slow, stalled, *idle]:
            sock.close()
