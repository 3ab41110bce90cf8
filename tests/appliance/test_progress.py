"""The one progress line: drawn only on a terminal, with the share when the total is known,
cleared at the end."""

from __future__ import annotations

import io

from appliance.progress import Progress, show


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_a_line_on_a_terminal_cleared_at_the_end():
    stream = Terminal()
    progress = Progress(4, "segment", stream, interval_s=0.0)
    progress.update(1, "in000001.png")
    progress.update(4)
    progress.close()
    text = stream.getvalue()
    assert "\rsegment: 1/4 (25 %)" in text and "in000001.png" in text and "4/4 (100 %)" in text
    assert text.endswith("\r\033[K")


def test_an_unknown_total_shows_the_count_only():
    stream = Terminal()
    Progress(None, "eye track", stream, interval_s=0.0).update(7, "pupil found in 6")
    assert "eye track: 7," in stream.getvalue() and "%" not in stream.getvalue()


def test_nothing_off_a_terminal():
    stream = io.StringIO()
    progress = Progress(3, "x", stream, interval_s=0.0)
    progress.update(3)
    progress.close()
    show("rendering", stream)
    assert stream.getvalue() == ""


def test_working_draws_stage_count_and_time_on_a_terminal_and_stops_its_thread():
    import threading
    import time

    from appliance.progress import Working

    stream = Terminal()
    with Working("gesture train", lambda: "3 files written", stream, interval_s=0.01) as working:
        working.stage = "training"
        deadline = time.monotonic() + 5
        while "training" not in stream.getvalue() and time.monotonic() < deadline:
            time.sleep(0.01)
    assert "\rgesture train (training): 3 files written, 0 s" in stream.getvalue()
    assert stream.getvalue().endswith("\r\033[K")
    assert not any(t.name == "progress" for t in threading.enumerate())


def test_working_is_silent_off_a_terminal():
    from appliance.progress import Working

    stream = io.StringIO()
    with Working("simulate eye", stream=stream, interval_s=0.01):
        pass
    assert stream.getvalue() == ""
