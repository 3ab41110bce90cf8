"""One exception tree for the whole appliance; foreign exceptions are converted with ``from``."""

from __future__ import annotations


class FieldsenseError(Exception):
    """Root of every error the appliance raises on purpose."""


class ConfigError(FieldsenseError):
    """A configuration problem; ``problems`` lists each one as ``key.path: message``."""

    def __init__(self, problems: list[str] | str, source: str = "") -> None:
        self.problems = [problems] if isinstance(problems, str) else list(problems)
        self.source = source
        where = f"{source}: " if source else ""
        super().__init__(where + "; ".join(self.problems))


class InputError(FieldsenseError):
    """Input data an offline command cannot use (a missing path, an unreadable frame, a bad
    argument value); the command line exits with 2, as for a configuration error."""


class DriverError(FieldsenseError):
    """Base of device errors."""


class DriverNotAvailableError(DriverError):
    """A backend cannot be used here (its vendor library is missing)."""


class DeviceUrlError(DriverError, ValueError):
    """A device URL names an unknown scheme or option, or a bad option value."""


class DeviceOpenError(DriverError):
    """A device could not be opened."""


class DeviceReadError(DriverError):
    """A device failed while reading, or delivered garbage; the supervisor reconnects."""


class FrameSourceError(DriverError, ConfigError):
    """Frames named by a folder, glob, manifest or video cannot be listed or read. The file://
    camera treats it as a device that failed (and retries); offline commands as bad input."""


class EndOfStream(DriverError):
    """A finite source (a recording) has no more samples."""


class EstimatorError(FieldsenseError):
    """An estimator failed on its inputs; the loop logs, counts and carries on."""


class OutputError(FieldsenseError):
    """An output (file, server, serial line) failed; the loop carries on."""


class SimulatorError(FieldsenseError):
    """A simulator scenario file or request is invalid."""


class DatasetError(FieldsenseError):
    """A benchmark was given a dataset folder that is missing or lacks what it needs."""
