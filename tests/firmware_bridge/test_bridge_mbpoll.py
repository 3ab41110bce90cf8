"""The daemon as a subprocess (``fieldsense run``) read and written by mbpoll (libmodbus)."""

from __future__ import annotations

import contextlib
import math
import re
import signal
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

from tests.firmware_bridge.conftest import BASE_CONFIG, free_port, wait_for
from tests.system_tools import need_tool

VALUE = re.compile(r"^\[(\d+)\]:\s+(\S+)", re.MULTILINE)


def read(port: int, *args: str) -> tuple[int, dict[int, float], str]:
    """mbpoll once against 127.0.0.1:port; (exit code, {address: value}, stderr)."""
    done = subprocess.run([need_tool("mbpoll"), "-q", "-m", "tcp", "-p", str(port), "-a", "1", "-0", "-1",
                           "-o", "2", *args, "127.0.0.1"], capture_output=True, text=True, timeout=30)
    return done.returncode, {int(a): float(v) for a, v in VALUE.findall(done.stdout)}, done.stderr


def write(port: int, table: str, address: int, value: int) -> tuple[int, str]:
    done = subprocess.run([need_tool("mbpoll"), "-q", "-m", "tcp", "-p", str(port), "-a", "1", "-0", "-1",
                           "-o", "2", "-t", table, "-r", str(address), "127.0.0.1", str(value)],
                          capture_output=True, text=True, timeout=30)
    return done.returncode, done.stderr


@contextlib.contextmanager
def daemon(tmp_path: Path, extra: str) -> Iterator[int]:
    need_tool("mbpoll")  # before the daemon starts: skipped (CI: failed) when missing
    port = free_port()
    config = tmp_path / "site.toml"
    config.write_text(BASE_CONFIG + extra + f"\n[outputs.modbus_tcp]\nport = {port}\n")
    log = open(tmp_path / "daemon.log", "w")  # noqa: SIM115 (closed below)
    process = subprocess.Popen([sys.executable, "-m", "appliance.cli", "run", "--config", str(config),
                                "--duration", "60", "--status", "off"], stdout=log, stderr=log)
    try:
        wait_for(lambda: process.poll() is not None or read(port, "-t", "3", "-r", "0")[0] == 0,
                 timeout=30, what="the daemon to serve")
        assert process.poll() is None, (tmp_path / "daemon.log").read_text()
        yield port
    finally:
        process.send_signal(signal.SIGTERM)
        try:
            process.wait(timeout=20)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()
        log.close()


def test_mbpoll_reads_the_running_daemon(tmp_path):
    with daemon(tmp_path, "") as port:
        # the server listens before the loop's first publish; a loaded machine can answer zeros
        wait_for(lambda: read(port, "-t", "3", "-r", "100")[1].get(100) == 1, what="a valid result")
        rc, first, _ = read(port, "-t", "3", "-r", "0", "-c", "4")
        assert rc == 0 and first[0] == 1
        wait_for(lambda: read(port, "-t", "3", "-r", "1")[1].get(1, first[1]) != first[1],
                 what="the heartbeat to move")
        rc, block, _ = read(port, "-t", "3:float", "-B", "-r", "106", "-c", "4")
        assert rc == 0 and set(block) == {106, 108, 110, 112}
        assert all(0 < block[a] < 255 for a in (106, 108, 110))
        wait_for(lambda: (later := read(port, "-t", "3:float", "-B", "-r", "106", "-c", "3")[1])
                 and any(not math.isclose(later[a], block[a]) for a in later),
                 what="the means to change")
        rc, held, _ = read(port, "-t", "4", "-r", "0", "-c", "2")  # mirrored holding registers
        assert rc == 0 and held[0] == 1
        rc, _, err = read(port, "-t", "3", "-r", "116")  # one past the scene_stats block
        assert rc != 0 and "Illegal data address" in err
        rc, _, err = read(port, "-t", "3", "-r", "99", "-c", "2")  # runs into the block from a gap
        assert rc != 0 and "Illegal data address" in err
        rc, err = write(port, "4", 9010, 0)  # writes are off
        assert rc != 0 and "Illegal data address" in err
        rc, err = write(port, "4", 100, 0)  # results are never writable
        assert rc != 0 and "Illegal data address" in err


def test_mbpoll_commands_with_writes_on_and_low_word_first(tmp_path):
    with daemon(tmp_path, '[outputs.modbus]\nallow_writes = true\nword_order = "CDAB"\n') as port:
        # mbpoll's default float order is low word first: CDAB floats read right without -B
        wait_for(lambda: read(port, "-t", "3", "-r", "100")[1].get(100) == 1, what="a valid result")
        rc, block, _ = read(port, "-t", "3:float", "-r", "106", "-c", "3")
        assert rc == 0 and all(10 < v < 255 for v in block.values()), block
        rc, err = write(port, "4", 9010, 7)
        assert rc != 0 and "Illegal data value" in err
        assert read(port, "-t", "4", "-r", "9010")[1] == {9010: 1}
        rc, err = write(port, "4", 9010, 0)
        assert rc == 0, err
        wait_for(lambda: read(port, "-t", "3", "-r", "100")[1].get(100) == 5,
                 what="status disabled")
        assert read(port, "-t", "4", "-r", "9000", "-c", "3")[1] == {9000: 1, 9001: 1, 9002: 9010}
