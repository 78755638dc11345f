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
    """The MAVLink link could not be opened, or the vehicle did not answer as expected.

    `url` is the connection it concerns (None when there is none yet)."""

    def __init__(self, message: str, *, url: str | None = None) -> None:
        self.url = url
        super().__init__(message)


class LogError(UdeOffboardError):
    """An MCAP log (or tlog) could not be written or read.

    `path` is the file it concerns (None for a bad argument of no file)."""

    def __init__(self, message: str, *, path: str | None = None) -> None:
        self.path = path
        super().__init__(message)
