"""--noise: the vehicle's IMU and position noise and its one-sample delay are on, and the
toss recovery still passes its five stages and hovers."""

from __future__ import annotations

import pytest

from ude_offboard.analysis.experiments import NOISE_SENSORS
from ude_offboard.log import read_log

pytestmark = pytest.mark.slow


def test_noisy_sensors_reach_the_vehicle_and_the_recovery_still_works(case1, case1_noisy
                                                                       ) -> None:
    log = case1_noisy.flights["case1_ude"]["log"]
    sensors = read_log(log).metadata_json("simulation")["scenario"]["sensors"]
    for key, value in NOISE_SENSORS.items():
        assert sensors[key] == value
    assert case1_noisy.ok and case1_noisy.noise
    m, ideal = case1_noisy.metrics, case1.metrics
    assert m["stages_reached"] == [1, 2, 3, 4, 5]
    assert m["lowest_height_overall_m"] > 0.5
    # The noise shows in the steady hover: larger errors than with the scenario's sensors,
    # still well inside a few centimetres.
    for noisy, clean in zip(m["table2"]["rmse_pos_m"], ideal["table2"]["rmse_pos_m"],
                            strict=True):
        assert clean < noisy < 0.02
