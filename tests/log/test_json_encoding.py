"""The log's JSON records: the fast encoder writes what the standard library would."""

from __future__ import annotations

import json
import math

from ude_offboard.log.schemas import decode_json, decode_json_fields, encode_json


def _standard(obj: object) -> bytes:
    return json.dumps(obj, separators=(",", ":"), allow_nan=False).encode()


def test_finite_records_are_byte_for_byte_the_standard_compact_json() -> None:
    rec = {"t_s": 12.345, "active": True, "stage": -1, "name": "setup", "none": None,
           "q": [1.0, -0.0, 1e-300, 2.5e20, 1 / 3, 123456789.0], "big": 2**64 - 1,
           "v": (0.5, -2.0, 3.0),  # a tuple is an array, as a list is
           "by_id": {1: 0.5, 2: "x"},  # keys other than str, as the standard encoder writes
           "controller": {"d_hat": [0.1, 0.2, 0.30000000000000004], "sat": False}}
    assert encode_json(rec) == _standard(rec)


def test_a_record_whose_nulls_are_nones_is_left_as_it_is() -> None:
    rec = {"t_mission_s": None, "q": (1.0, None), "c": {"reason": None}}
    assert encode_json(rec) == _standard(rec)


def test_text_is_valid_json_whatever_it_holds() -> None:
    rec = {"text": 'é "quoted" \\ back\nline \x01 \xff', "k": 1}
    data = encode_json(rec)
    data.decode("utf-8")  # UTF-8, as MCAP's json encoding requires
    assert json.loads(data) == rec == decode_json(data)
    assert decode_json_fields(data, ["text", "k"]) == rec


def test_non_finite_floats_move_to_the_map_whichever_encoder_runs() -> None:
    for extra in ({}, {"huge": 2**70}):  # beyond 64 bits: the standard encoder's path
        rec = {"a": math.nan, "b": [1.0, math.inf], "c": {"x": -math.inf, "y": 2}, **extra,
               "d": ("kept", None, [0.5]), "e": None}
        data = encode_json(rec)
        obj = json.loads(data)
        assert obj["nonfinite"] == {"a": "NaN", "b": [1.0, "Infinity"], "c.x": "-Infinity"}
        assert obj["d"] == ["kept", None, [0.5]] and obj["e"] is None
        back = decode_json(data)
        assert math.isnan(back["a"]) and back["b"] == [1.0, math.inf]
        assert back["c"] == {"x": -math.inf, "y": 2}
