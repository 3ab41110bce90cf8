"""``render=process``: a simulated camera's or rig's scene rendered in a child process."""

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from appliance import config as config_module
from appliance.clock import SimClock
from appliance.daemon import Appliance
from appliance.errors import DeviceReadError, DeviceUrlError
from drivers import open_device

EYE = "sim://eye?seed=2&fps=30&width=160&height=120"
RIG = "sim://stereo?route=pole&seed=2&width=160&height=120&fps=15"
WAIT_S = 60.0  # generous bound for a condition to come true on a loaded machine (not a timing test)


def _children() -> set[int]:
    """This process's child process ids (every thread's), from /proc."""
    pids: set[int] = set()
    for task in Path("/proc/self/task").iterdir():
        pids.update(int(p) for p in (task / "children").read_text().split())
    return pids


def _running(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _wait_for(condition, what: str) -> None:
    deadline = time.monotonic() + WAIT_S
    while not condition():
        assert time.monotonic() < deadline, f"still waiting for {what}"
        time.sleep(0.05)


@pytest.mark.parametrize("url", [EYE, RIG])
def test_the_child_renders_the_same_frames_as_the_thread(url):
    here = open_device(url + "&render=thread")
    there = open_device(url + "&render=process")
    try:
        assert there.scene.fps == here.scene.fps
        for attribute in ("intrinsics", "calibration"):
            assert getattr(there.scene, attribute, None) == getattr(here.scene, attribute, None)
        for index in (1, 2, 7):
            expected, got = here.scene.render(index / 15, index), there.scene.render(index / 15, index)
            expected = expected if isinstance(expected, tuple) else (expected,)
            got = got if isinstance(got, tuple) else (got,)
            assert len(got) == len(expected)
            for a, b in zip(expected, got, strict=True):
                assert b.dtype == a.dtype and np.array_equal(a, b)
                assert b.flags.writeable  # a copy out of the shared buffer, the consumer's own
        assert there.render_pid in _children()
        assert here.render_pid is None
    finally:
        here.close()
        there.close()


def test_a_device_built_to_check_a_config_starts_no_process():
    before = _children()
    device = open_device(EYE + "&render=process")
    assert device.render_pid is None and _children() == before
    device.close()


def test_close_leaves_no_process_behind():
    before = _children()
    with open_device(RIG + "&render=process") as device:
        frame = device.read(timeout=WAIT_S)
        assert frame is not None and frame.left.shape == (120, 160)
        pid = device.render_pid
        assert pid is not None and pid not in before
    assert device.render_pid is None
    assert not _running(pid)
    assert _children() == before


def test_a_dead_child_is_a_read_error_and_the_reconnect_starts_another():
    device = open_device(EYE + "&render=process")
    device.scene.render(0.0, 1)
    first = device.render_pid
    os.kill(first, signal.SIGKILL)
    _wait_for(lambda: not _running(first) or device.render_pid is None, "the child to end")
    with pytest.raises(DeviceReadError, match="render process"):
        device.scene.render(0.1, 2)
    device.close()

    with open_device(EYE + "&render=process") as device:
        assert device.read(timeout=WAIT_S) is not None
        first = device.render_pid
        os.kill(first, signal.SIGKILL)
        _wait_for(lambda: device.status().reconnects >= 1, "the supervisor's reconnect")
        _wait_for(lambda: device.render_pid not in (None, first), "a new child")
        seen = device.status().samples
        _wait_for(lambda: device.status().samples > seen, "frames from the new child")
        status = device.status()
        assert status.errors >= 1 and "render process" in status.last_error
        assert device.scene.restarts == 1


def test_the_child_ends_with_its_parent(tmp_path):
    script = textwrap.dedent(f"""
        import sys, time
        from drivers import open_device
        device = open_device({EYE + "&render=process"!r}).start()
        device.read(timeout=60)
        print(device.render_pid, flush=True)
        time.sleep(600)
    """)
    parent = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True,
                              env={**os.environ, "PYTHONPATH": os.getcwd()})
    try:
        child = int(parent.stdout.readline())
        assert _running(child)
        parent.kill()
        parent.wait()
        _wait_for(lambda: not _running(child), "the orphaned child to end")
    finally:
        if parent.poll() is None:
            parent.kill()
            parent.wait()


def test_a_simulated_clock_keeps_lockstep_with_a_child_renderer():
    config = config_module.loads("""
        [site]
        latitude = 57.0
        longitude = 10.0
        [loop]
        rate_hz = 10.0
        [devices.cam]
        url = "sim://testcard?seed=1&fps=10&render=process"
        [estimators.scene_stats]
        camera = "cam"
        rate_hz = 10.0
    """)
    before = _children()
    clock = SimClock()
    with Appliance(config, clock=clock) as appliance:
        appliance.run(duration=20.0)
        samples = appliance.devices["cam"].status().samples
        runner = appliance.loop.runners[0]
        assert appliance.devices["cam"].render_pid is not None
    assert clock.now() >= 20.0
    assert samples >= 195  # a frame for every 0.1 s of simulated time: none lost
    assert runner.errors == 0 and runner.runs >= 195
    assert _children() == before


def test_render_takes_thread_or_process():
    with pytest.raises(DeviceUrlError, match="render"):
        open_device(EYE + "&render=fork")
    with pytest.raises(DeviceUrlError, match="transport=direct only"):
        open_device(EYE + "&render=process&transport=depthai")
