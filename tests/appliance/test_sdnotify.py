"""systemd notifications from a real daemon process over a real unix datagram socket."""

from __future__ import annotations

import os
import socket
import subprocess
import sys


def test_ready_and_watchdog_reach_systemd(tmp_path):
    address = str(tmp_path / "notify.sock")
    listener = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    listener.bind(address)
    listener.settimeout(30.0)
    config = tmp_path / "site.toml"
    config.write_text('[devices.cam]\nurl = "sim://testcard?fps=10"\n'
                      '[estimators.scene_stats]\ncamera = "cam"\n')
    env = {**os.environ, "NOTIFY_SOCKET": address, "WATCHDOG_USEC": "400000"}
    process = subprocess.Popen([sys.executable, "-m", "appliance.cli", "run", "--config",
                                str(config), "--duration", "3"], env=env,
                               stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    messages = []
    try:
        while not any(m.startswith("STOPPING=1") for m in messages):
            messages.append(listener.recv(4096).decode())
    finally:
        _, err = process.communicate(timeout=60)
        listener.close()
    assert process.returncode == 0, err
    assert messages[0].startswith("READY=1")
    pings = [m for m in messages if m.startswith("WATCHDOG=1")]
    assert len(pings) >= 3  # fed at half of WATCHDOG_USEC while the loop ticks
    assert "Hz" in pings[-1]
