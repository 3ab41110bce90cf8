"""systemd notifications from a real daemon process over a real unix datagram socket."""

from __future__ import annotations

import itertools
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


def test_watchdog_is_not_fed_while_the_loop_is_stuck(tmp_path, monkeypatch):
    """A tick stuck in an estimator for 5 s (simulated) leaves a 5 s gap in the pings, so a
    2 s systemd watchdog would fire; the pings resume when the loop ticks again."""
    from appliance.sdnotify import Notifier
    from tests.appliance.test_loop import Busy, make_loop

    address = str(tmp_path / "notify.sock")
    listener = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    listener.bind(address)
    listener.setblocking(False)
    monkeypatch.setenv("NOTIFY_SOCKET", address)
    monkeypatch.setenv("WATCHDOG_USEC", "2000000")
    loop, clock, _, _ = make_loop(estimators=[("probe", 30, Busy(seconds=0.0))])
    notifier = Notifier(clock)
    pinged_at: list[float] = []

    def hook(snapshot):
        before = notifier._last_ping
        notifier.on_tick(snapshot)
        if notifier._last_ping != before:
            pinged_at.append(clock.now())

    loop.tick_hooks.append(hook)
    probe = loop.runners[0].estimator
    stuck = probe._estimate

    def hang_once(inputs, now):
        if len(probe.times) == 3:  # the fourth run hangs for 5 simulated seconds
            clock.advance(5.0)
        return stuck(inputs, now)

    probe._estimate = hang_once
    try:
        loop.run(duration=12.0)
        received = []
        while True:
            try:
                received.append(listener.recv(4096).decode())
            except BlockingIOError:
                break
    finally:
        notifier.close()
        listener.close()
    assert len(received) == len(pinged_at) and all(m.startswith("WATCHDOG=1") for m in received)
    gaps = [b - a for a, b in itertools.pairwise(pinged_at)]
    assert max(gaps) >= 5.0  # nothing was sent while the tick hung
    assert sorted(gaps)[-2] < 1.2  # otherwise fed every ~1 s (half of WATCHDOG_USEC)
    assert pinged_at[-1] > 10.0  # and fed again after the stall
