"""Moved to ``common.records`` (the typed records both models share); kept as an alias."""

from common.records import ConfigError, Record, param

__all__ = ["ConfigError", "Record", "param"]
