"""``fieldsense run`` stopped at any moment: SIGTERM while it starts exits 0, with no traceback
from it or its worker children, and leaves no child behind; a stale sentence link is replaced."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from appliance.errors import OutputError
from firmware_bridge.ptyline import PtyLine

SITE = """
[site]
name = "stop-test"
[loop]
rate_hz = 30.0
[devices.cam]
url = "sim://testcard?seed=1&fps=30&width=160&height=120"
[estimators.scene_stats]
camera = "cam"
worker = "process"
[estimators.second]
type = "scene_stats"
camera = "cam"
worker = "process"
[outputs.serial]
port = "pty"
link = "{link}"
"""


def _children_of(pid: int) -> list[int]:
    kids = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                fields = Path(f"/proc/{entry}/stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                kids.append(int(entry))
    return kids


@pytest.mark.parametrize("delay_s", [0.3, 0.8, 1.5, 3.0])
def test_sigterm_at_any_moment_of_start_up_exits_0_quietly(tmp_path, delay_s):
    config = tmp_path / "site.toml"
    config.write_text(SITE.format(link=tmp_path / "sentences"))
    process = subprocess.Popen([sys.executable, "-m", "appliance.cli", "run", "--config", str(config),
                                "--status", "off"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True)
    time.sleep(delay_s)
    process.send_signal(signal.SIGTERM)
    _, err = process.communicate(timeout=120)
    assert process.returncode == 0, err[-3000:]
    assert "Traceback" not in err and "Error" not in err.replace("estimator errors", ""), err[-3000:]
    assert not (tmp_path / "sentences").is_symlink()  # removed at close
    assert _children_of(process.pid) == []


def test_a_stale_sentence_link_is_replaced_and_a_file_is_not(tmp_path):
    link = tmp_path / "sentences"
    link.symlink_to("/dev/pts/999999")  # a killed run's pty: gone
    line = PtyLine(str(link))
    try:
        assert os.readlink(link) == line.path
    finally:
        line.close()
    link.write_text("someone's notes")
    with pytest.raises(OutputError, match="exists and is not a symbolic link"):
        PtyLine(str(link))
    assert link.read_text() == "someone's notes"
