"""The pure control core: no sockets, clocks, files, pymavlink or mcap (tests/test_layers.py).

The library's front door (README "Library use", docs/design.md §3): the cascade, the value
types it takes and gives, the missions (Hover, Lissajous, CsvTrajectory, TossRecovery, and
FlightPlan around any of them; StagedMission is the base of your own), the params records.

`load_params`, `bundled_params` and `bundled_config` are re-exported from ude_offboard.config
(which reads the files): the one import of this package that points up a layer, kept for the
fixed API `from ude_offboard.control import Cascade, Measurement, Reference, load_params`.
They are resolved on first use (PEP 562), because config.py itself imports the records of
this package. They are not re-exported from the package root `ude_offboard`: it is below
every layer (each module imports `__version__` from it), so it cannot import config.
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
from ude_offboard.control.types import Command, Measurement, Mission, Reference, StagedMission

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
    "StagedMission",
    "TossParams",
    "TossRecovery",
    "VehicleParams",
    "bundled_config",
    "bundled_params",
    "load_params",
    "params_from_dict",
    "params_to_dict",
]


_FROM_CONFIG = ("bundled_config", "bundled_params", "load_params")


def __getattr__(name: str) -> Any:
    if name in _FROM_CONFIG:
        from ude_offboard import config

        return getattr(config, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
