"""ude-offboard: UDE-based quaternion trajectory tracking from a MAVLink companion computer."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("ude-offboard")
except PackageNotFoundError:  # imported from a source tree that was never installed
    __version__ = "0+unknown"
