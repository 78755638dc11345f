"""ude-offboard: UDE-based quaternion trajectory tracking from a MAVLink companion computer."""

__version__ = "0.1.0"
