"""One case of a campaign flown alone, as a single flight on floats, with its MCAP log.

The case is drawn from its own seed (campaign/cases.py) and flown by the same `fly_cases`
as the campaign, on floats instead of arrays: the control core and the plant take either
(docs/design.md §14), so its figures are the campaign row's. The log (docs/design.md §6
layout) holds one /ude/state record per control step (true state as measured, reference,
command, the CascadeState), /pose/actual and /pose/reference, and the metadata records
`campaign` (the spec), `case` (its number, controller, preset and drawn values) and
`config` (the resolved parameters).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ude_offboard.campaign.batch import fly_cases
from ude_offboard.campaign.cases import draw_cases
from ude_offboard.campaign.run import campaign_params
from ude_offboard.campaign.spec import CampaignSpec
from ude_offboard.control.cascade import Cascade
from ude_offboard.control.params import params_to_dict
from ude_offboard.control.types import Command, Measurement, Reference
from ude_offboard.errors import ConfigError
from ude_offboard.log.writer import FlightLogWriter


@dataclass(frozen=True)
class ReplayedCase:
    controller: str
    preset: str
    case: int
    results: dict[str, Any]  # the same columns as a campaign row
    log_path: Path


def _state_record(t: float, meas: Measurement, ref: Reference, cmd: Command,
                  cascade: Cascade) -> dict[str, Any]:
    return {"t_s": t, "valid": bool(cmd.valid), "pos_ned_m": list(meas.pos_ned_m),
            "vel_ned_m_s": list(meas.vel_ned_m_s), "q_wxyz": list(meas.q_wxyz),
            "omega_frd_rad_s": list(meas.omega_frd_rad_s),
            "pos_ref_ned_m": list(ref.pos_ned_m),
            "q_r_wxyz": list(ref.attitude_wxyz or cascade.state.q_r_wxyz),
            "q_m_wxyz": list(cmd.q_m_wxyz), "omega_m_frd_rad_s": list(cmd.omega_m_frd_rad_s),
            "thrust_n": cmd.thrust_n, "torque_frd_nm": list(cmd.torque_frd_nm),
            "controller": cascade.state.as_dict()}


def replay_case(spec: CampaignSpec, case: int, out_dir: Path) -> list[ReplayedCase]:
    """Fly case `case` alone for every (controller, preset) of the campaign; one log each."""
    if not 0 <= case < spec.cases:
        raise ConfigError("replay-case", f"a case number in 0..{spec.cases - 1}", case)
    out_dir.mkdir(parents=True, exist_ok=True)
    done = []
    for controller in spec.controllers:
        for preset in spec.presets:
            params = campaign_params(spec.config, preset, controller)
            drawn = draw_cases(spec, params.vehicle, case, 1)
            one = drawn.scalar(0)
            path = out_dir / f"{spec.name}_case{case}_{controller}_{preset}.mcap"
            meta = {"campaign": spec.as_dict(), "config": params_to_dict(params),
                    "case": {"case": case, "controller": controller, "preset": preset,
                             **{k: float(v[0]) for k, v in drawn.varied().items()}}}
            with FlightLogWriter(path, json_metadata=meta) as log:
                def record(t: float, meas: Measurement, ref: Reference, cmd: Command,
                           cascade: Cascade, log: FlightLogWriter = log) -> None:
                    t_ns = round(t * 1e9)
                    log.write_state(t_ns, _state_record(t, meas, ref, cmd, cascade), t_ns)
                    log.write_pose(t_ns, "actual", meas.pos_ned_m, meas.q_wxyz)
                    log.write_pose(t_ns, "reference", ref.pos_ned_m, cmd.q_m_wxyz)

                res = fly_cases(spec, params, one, scalar=True, record=record)
            row = {k: v[0].item() for k, v in res.items()}
            row.update({k: float(np.asarray(v)[0]) for k, v in drawn.varied().items()})
            done.append(ReplayedCase(controller, preset, case, row, path))
    return done
