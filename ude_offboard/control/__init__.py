"""The pure control core: no sockets, clocks, files, pymavlink or mcap (tests/test_layers.py).

`load_params` is re-exported from ude_offboard.config (which reads the files): the one import
of this package that points up a layer, kept for the fixed API
`from ude_offboard.control import Cascade, Measurement, Reference, load_params`. It is resolved
on first use (PEP 562), because config.py itself imports the records of this package.
"""

from typing import Any

from ude_offboard.control.cascade import Cascade, CascadeState
from ude_offboard.control.missions import CsvTrajectory, Hover, Lissajous
from ude_offboard.control.params import (
    AttitudeUdeParams,
    Controller,
    ControllerParams,
    HybridParams,
    PositionUdeParams,
    ReferenceModelParams,
    TossParams,
    VehicleParams,
    params_from_dict,
    params_to_dict,
)
from ude_offboard.control.sequence import FlightPlan
from ude_offboard.control.toss_recovery import TossRecovery
from ude_offboard.control.types import Command, Measurement, Mission, Reference

__all__ = [
    "AttitudeUdeParams",
    "Cascade",
    "CascadeState",
    "Command",
    "Controller",
    "ControllerParams",
    "CsvTrajectory",
    "FlightPlan",
    "Hover",
    "HybridParams",
    "Lissajous",
    "Measurement",
    "Mission",
    "PositionUdeParams",
    "Reference",
    "ReferenceModelParams",
    "TossParams",
    "TossRecovery",
    "VehicleParams",
    "load_params",
    "params_from_dict",
    "params_to_dict",
]


def __getattr__(name: str) -> Any:
    if name == "load_params":
        from ude_offboard.config import load_params

        return load_params
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
