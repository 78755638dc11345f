"""The pure control core: no sockets, clocks, files, pymavlink or mcap (a test checks)."""

from ude_offboard.control.types import Command, Measurement, Reference

__all__ = ["Command", "Measurement", "Reference"]
