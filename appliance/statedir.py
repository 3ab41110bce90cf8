"""Where the appliance keeps state that outlives a run (the MQTT store-and-forward file): the
service's state directory, never the working directory.

Under systemd that is ``$STATE_DIRECTORY`` (``StateDirectory=fieldsense``: /var/lib/fieldsense);
otherwise the user's state directory, ``$XDG_STATE_HOME/fieldsense`` or
``~/.local/state/fieldsense`` (the XDG base directory specification)."""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

APP = "fieldsense"


def state_directory(environ: Mapping[str, str] | None = None) -> Path:
    """The state directory for this process (not created here)."""
    environ = os.environ if environ is None else environ
    given = environ.get("STATE_DIRECTORY", "")
    if given:  # systemd passes a colon-separated list when several are configured
        return Path(given.split(":")[0])
    xdg = environ.get("XDG_STATE_HOME", "")
    if xdg and os.path.isabs(xdg):  # the spec: a relative value is invalid and ignored
        return Path(xdg) / APP
    home = environ.get("HOME") or str(Path.home())
    return Path(home) / ".local" / "state" / APP


def state_path(path: str | Path, environ: Mapping[str, str] | None = None) -> Path:
    """``path`` as it is when absolute (or ~-relative), else under the state directory."""
    path = Path(path).expanduser()
    return path if path.is_absolute() else state_directory(environ) / path
