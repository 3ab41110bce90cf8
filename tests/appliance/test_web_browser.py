"""The installer's page in a real browser: Debian's headless Chromium, driven over CDP by Playwright,
against ``fieldsense run`` on the built-in simulated site (its ports moved to free ones)."""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from importlib import resources
from pathlib import Path

import pytest

CHROMIUM_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync", "--no-first-run",
                  "--remote-debugging-port=0", "--window-size=1400,1100")
PAGE_AT = re.compile(r"installer's page is at (http://\S+)")


def chromium() -> str:
    path = shutil.which("chromium") or shutil.which("chromium-browser")
    if not path:
        message = "chromium is not installed (apt-get install chromium; .ci/run does it)"
        if os.environ.get("CI") == "true":
            pytest.fail(message)
        pytest.skip(message)
    return path


def built_in_site(tmp_path: Path) -> Path:
    """The built-in site's config with every port free and the sentence link under ``tmp_path``."""
    text = resources.files("appliance.data").joinpath("default.toml").read_text()
    text = re.sub(r"(?m)^port = \d+$", "port = 0", text)
    text = text.replace('link = "/tmp/fieldsense-sentences"', f'link = "{tmp_path / "sentences"}"')
    path = tmp_path / "site.toml"
    path.write_text(text)
    return path


@contextlib.contextmanager
def daemon(tmp_path: Path) -> Iterator[str]:
    log = tmp_path / "daemon.log"
    with log.open("w") as sink:
        process = subprocess.Popen([sys.executable, "-m", "appliance.cli", "run", "--config",
                                    str(built_in_site(tmp_path)), "--status", "off", "--duration", "300"],
                                   stdout=sink, stderr=subprocess.STDOUT, cwd=tmp_path)
    try:
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline:
            found = PAGE_AT.search(log.read_text())
            if found:
                yield found.group(1)
                return
            if process.poll() is not None:
                raise AssertionError(f"the daemon exited: {log.read_text()[-2000:]}")
            time.sleep(0.5)
        raise AssertionError("the daemon did not log the page's address")
    finally:
        process.terminate()
        process.wait(60)


@contextlib.contextmanager
def browser() -> Iterator[str]:
    """Chromium listening for CDP; yields its endpoint."""
    # chromium's helpers can still write the profile as it ends: stop its whole group, then
    # leave what they wrote last to the temporary directory's cleanup
    with tempfile.TemporaryDirectory(ignore_cleanup_errors=True) as profile:
        process = subprocess.Popen([chromium(), *CHROMIUM_FLAGS, f"--user-data-dir={profile}", "about:blank"],
                                   stderr=subprocess.PIPE, text=True, start_new_session=True)
        try:
            assert process.stderr is not None
            for line in process.stderr:
                found = re.search(r"DevTools listening on (ws://\S+)", line)
                if found:
                    yield found.group(1)
                    break
            else:
                raise AssertionError("chromium did not open its DevTools endpoint")
        finally:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(process.pid, signal.SIGTERM)
            process.wait(30)


def until(page: object, predicate: str, timeout_s: float) -> None:
    """Poll ``predicate`` (a JS function) until true: Playwright's wait_for_function evaluates a
    string, which the page's Content-Security-Policy (no unsafe-eval) rightly refuses."""
    deadline = time.monotonic() + timeout_s
    while not page.evaluate(predicate):  # type: ignore[attr-defined]
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out: {predicate}")
        time.sleep(0.25)


def test_the_page_shows_every_camera_and_estimator_with_values_that_change(tmp_path):
    chromium()
    playwright = pytest.importorskip("playwright.sync_api")
    with daemon(tmp_path) as url, browser() as endpoint, playwright.sync_playwright() as driver:
        session = driver.chromium.connect_over_cdp(endpoint)
        page = session.contexts[0].pages[0]
        page.set_viewport_size({"width": 1400, "height": 1100})
        page.goto(url, wait_until="domcontentloaded")
        until(page, "() => document.getElementById('state').textContent === 'running'", 120)
        until(page, "() => Array.from(document.images).every(i => i.naturalWidth > 0)", 60)
        first = page.inner_text("#estimator-rows")
        until(page, f"() => document.getElementById('estimator-rows').innerText !== {first!r}", 30)
        text = page.inner_text("body")
        for name in ("outdoor", "eyecam", "rig", "arm", "scene_stats", "illumination", "shadow", "eye",
                     "egomotion", "gesture"):
            assert name in text, name
        sizes = page.evaluate("Array.from(document.images).map(i => [i.alt, i.naturalWidth])")
        assert len(sizes) == 4 and all(width > 0 for _, width in sizes), sizes
        shot = tmp_path / "page.png"
        page.screenshot(path=str(shot))
        assert shot.stat().st_size > 10_000
        if os.environ.get("FIELDSENSE_SCREENSHOT"):  # the README's picture: make web-screenshot
            shutil.copy(shot, os.environ["FIELDSENSE_SCREENSHOT"])
        session.close()
