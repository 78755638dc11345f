"""The pure control core: no sockets, clocks, files, pymavlink or mcap (a test checks).

`load_params` is re-exported from ude_offboard.config (the one module here that reads files).
"""

from ude_offboard.config import load_params
from ude_offboard.control.cascade import Cascade, CascadeState
from ude_offboard.control.params import (
    AttitudeUdeParams,
    ControllerParams,
    PositionUdeParams,
    ReferenceModelParams,
    VehicleParams,
    params_from_dict,
    params_to_dict,
)
from ude_offboard.control.types import Command, Measurement, Reference

__all__ = [
    "AttitudeUdeParams",
    "Cascade",
    "CascadeState",
    "Command",
    "ControllerParams",
    "Measurement",
    "PositionUdeParams",
    "Reference",
    "ReferenceModelParams",
    "VehicleParams",
    "load_params",
    "params_from_dict",
    "params_to_dict",
]
