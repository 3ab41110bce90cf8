"""Drivers by URL: one table, lazy imports, unknown schemes and options rejected with the list."""

from __future__ import annotations

import subprocess
import sys

import pytest

from appliance.errors import DeviceUrlError
from drivers import BACKENDS, DeviceUrl, open_device


def test_url_parsing():
    url = DeviceUrl.parse("file:///data/frames/*.png?fps=10&loop=true")
    assert (url.scheme, url.target, dict(url.query)) == (
        "file", "/data/frames/*.png", {"fps": "10", "loop": "true"})
    assert DeviceUrl.parse("cv://0").target == "0"
    assert DeviceUrl.parse("oak://14442C10D13EABCE00?stream=stereo").target == "14442C10D13EABCE00"


def test_unknown_scheme_lists_known_ones():
    with pytest.raises(DeviceUrlError) as info:
        open_device("warp://drive")
    for scheme in BACKENDS:
        assert scheme in str(info.value)


def test_unknown_option_lists_allowed_ones():
    with pytest.raises(DeviceUrlError) as info:
        open_device("file:///tmp?speed=3")
    message = str(info.value)
    assert "speed" in message and "fps" in message and "manifest" in message


def test_bad_option_value_is_named():
    with pytest.raises(DeviceUrlError, match="fps='fast' is invalid"):
        open_device("file:///tmp?fps=fast")
    with pytest.raises(DeviceUrlError, match="given twice"):
        DeviceUrl.parse("sim://testcard?seed=1&seed=2")


@pytest.mark.parametrize("text", ["no-scheme", "", "://x"])
def test_malformed_urls(text):
    with pytest.raises(DeviceUrlError):
        DeviceUrl.parse(text)


def test_backends_are_imported_only_when_asked_for():
    code = ("import sys, drivers; drivers.open_device('file:///tmp?fps=5');"
            "print('depthai' in sys.modules, 'simulator.devices' in sys.modules)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert done.stdout.split() == ["False", "False"], done.stderr


def test_missing_vendor_library_disables_only_that_backend(monkeypatch):
    from appliance.errors import DriverNotAvailableError

    monkeypatch.setitem(BACKENDS, "vendor", ("drivers.no_such_vendor_sdk", "Device"))
    with pytest.raises(DriverNotAvailableError, match="vendor:// backend is not available"):
        open_device("vendor://x")
    assert open_device("file:///tmp").kind == "camera"
