"""The project's exceptions. Each message says what was expected and what was found.

The CLI maps them to exit codes: ConfigError -> 2, LinkError -> 3, LogError -> 1.
"""

from __future__ import annotations


class UdeOffboardError(Exception):
    """Base of every error this package raises on purpose."""


class ConfigError(UdeOffboardError, ValueError):
    """A configuration file or parameter is missing, mistyped or out of range."""

    def __init__(self, key: str, expected: str, found: object) -> None:
        self.key = key
        self.expected = expected
        self.found = found
        super().__init__(f"{key}: expected {expected}, found {found!r}")


class LinkError(UdeOffboardError):
    """The MAVLink link could not be opened, or the vehicle did not answer as expected."""


class LogError(UdeOffboardError):
    """An MCAP log could not be written or read."""
