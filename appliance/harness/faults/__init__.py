"""The field-fault suite and its steps."""
