"""fieldsense appliance: the daemon, its fixed-rate loop, the estimators and the CLI."""

__version__ = "0.1.0"
