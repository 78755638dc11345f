"""The short version of benchmarks/fuzz.py: 2000 random, truncated, bit-flipped,
hostile-valued and signed-junk datagrams at each end of a lockstep flight (the simulated
vehicle's socket, the companion's Link and session), signed and unsigned: no crash, no
hostile value applied, every datagram read, and the flight passes."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

N = 2000
_PATH = Path(__file__).resolve().parents[2] / "benchmarks" / "fuzz.py"


def _fuzz():
    spec = importlib.util.spec_from_file_location("ude_fuzz_benchmark", _PATH)
    assert spec is not None and spec.loader is not None
    mod = sys.modules.get(spec.name)
    if mod is None:
        mod = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = mod  # its dataclasses look their module up there
        spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize("signed", [True, False])
def test_fuzzed_flight_no_crash_no_hostile_value_applied(signed):
    fuzz = _fuzz()
    rows, summary = fuzz.run_fuzz(N, seed=7, signed=signed)
    assert not summary["errors"], summary
    assert len(rows) == 2, summary
    for r in rows:
        assert r.sent == N, (r, summary)
        assert r.crashes == 0 and r.handler_errors == 0, (r, summary)
        assert r.hostile_applied == 0, (r, summary["vehicle_notes"],
                                        summary["companion_notes"])
        assert r.received >= N - 2  # nothing lost in the kernel (the count races by one)
    vehicle = rows[0]
    # Every datagram the vehicle read was dropped or refused, none taken.
    assert abs(vehicle.dropped_framing + vehicle.dropped_signature + vehicle.refused_values
               - N) <= 2, vehicle
    assert (vehicle.dropped_signature > 0) == signed
    assert summary["flight_passed"], summary
