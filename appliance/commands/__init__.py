"""Subcommands of the ``fieldsense`` CLI (see ``appliance.cli.COMMANDS``)."""
