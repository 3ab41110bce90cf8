"""The small site the record and replay tests record: a camera, a stereo rig and the tracker."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from appliance import config as config_module
from appliance.recording.recorder import Recorder

DEVICES = """
[devices.cam]
url = "sim://testcard?fps=10"
[devices.rig]
url = "sim://testcard-stereo?fps=10&width=320&height=200"
[devices.arm]
url = "sim://tracker"
"""


def record(folder: Path, site: str, duration_s: float = 2.0) -> tuple[Path, str]:
    """Record ``site`` (TOML) for ``duration_s`` into folder/site.mcap; (file, why it ended)."""
    (folder / "site.toml").write_text(site)
    out = folder / "site.mcap"
    ended = Recorder(config_module.load(folder / "site.toml"), out, duration_s=duration_s).run()
    return out, ended


def record_process(folder: Path, site: str, out: Path, *extra: str, **popen) -> subprocess.Popen:
    """``fieldsense record`` of ``site`` into ``out`` as a child process."""
    (folder / "site.toml").write_text(site)
    return subprocess.Popen([sys.executable, "-m", "appliance.cli", "record", "--config",
                             str(folder / "site.toml"), "--out", str(out), *extra], **popen)
