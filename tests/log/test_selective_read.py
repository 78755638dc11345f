"""Reading part of a log: `read_log(topics=)` and `state_records(fields=)` give exactly what
a full read gives of those topics and fields, for whole, cut, damaged and foreign files."""

from __future__ import annotations

import io
import json
import math
import random
from pathlib import Path

import pytest
from log_testkit import write_flight
from mcap.reader import make_reader
from mcap.writer import IndexType, Writer

from ude_offboard.log import read_log
from ude_offboard.log.schemas import decode_json, decode_json_fields, encode_json

WANTED = ("/ude/state", "/ude/events", "/mavlink/tx/SET_ATTITUDE_TARGET")


def _same(a: object, b: object) -> bool:
    if isinstance(a, float) and math.isnan(a):
        return isinstance(b, float) and math.isnan(b)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    return a == b and type(a) is type(b)


def _check_subset(path: Path) -> None:
    full, part = read_log(path), read_log(path, topics=WANTED)
    assert set(part.by_topic) == set(full.by_topic) & set(WANTED)
    for topic, messages in part.by_topic.items():
        ref = full.messages(topic)
        assert [(m.log_time_ns, m.publish_time_ns, m.sequence, m.data) for m in messages] == [
            (m.log_time_ns, m.publish_time_ns, m.sequence, m.data) for m in ref], topic
    for name in ("channels", "metadata", "truncated", "damaged_chunks", "recovered_messages",
                 "expected_messages", "bytes_recovered"):
        assert getattr(part, name) == getattr(full, name), name


@pytest.fixture(scope="module")
def flight(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("sel") / "flight.mcap"
    write_flight(str(path), ticks=400, flush_interval_s=0.1)
    return path


def test_topics_of_a_whole_log(flight: Path) -> None:
    _check_subset(flight)
    assert read_log(flight, topics=()).by_topic == {}
    assert read_log(flight, topics=()).recovered_messages == read_log(flight).recovered_messages


def test_topics_of_cut_and_damaged_logs(flight: Path, tmp_path: Path) -> None:
    data = flight.read_bytes()
    summary = make_reader(io.BytesIO(data)).get_summary()
    assert summary is not None
    chunks = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
    rng = random.Random(3)
    cuts = {rng.randrange(8, len(data)) for _ in range(40)}
    for c in chunks[:6]:  # inside a chunk, just after it, among its message indexes
        end = c.chunk_start_offset + c.chunk_length
        cuts.update({end - 1, end, end + 5, end + c.message_index_length - 3})
    cut = tmp_path / "cut.mcap"
    for offset in sorted(cuts):
        cut.write_bytes(data[:offset])
        _check_subset(cut)
    damaged = bytearray(data)
    c = chunks[4]
    damaged[c.chunk_start_offset + c.chunk_length // 2] ^= 0xFF  # inside the chunk
    cut.write_bytes(bytes(damaged))
    _check_subset(cut)
    one_bad_chunk = read_log(cut, topics=WANTED)
    assert one_bad_chunk.damaged_chunks == 1
    # a message index entry pointing nowhere: that chunk is framed record by record instead
    at = chunks[7].chunk_start_offset + chunks[7].chunk_length + 1 + 8 + 2 + 4 + 8
    damaged[at : at + 8] = b"\xff" * 8
    cut.write_bytes(bytes(damaged))
    _check_subset(cut)
    got = read_log(cut, topics=WANTED)
    assert got.damaged_chunks == 1
    assert {t: [m.data for m in ms] for t, ms in got.by_topic.items()} == {
        t: [m.data for m in ms] for t, ms in one_bad_chunk.by_topic.items()}


@pytest.mark.parametrize("indexed", [True, False])
def test_topics_of_other_writers_logs(tmp_path: Path, indexed: bool) -> None:
    # a channel registered in one chunk and first used in a later one, channels interleaved
    path = tmp_path / "other.mcap"
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=300,
                   index_types=IndexType.ALL if indexed else IndexType.NONE)
        w.start()
        schema = w.register_schema("x.Thing", "jsonschema", b'{"type": "object"}')
        a = w.register_channel("/ude/state", "json", schema)
        for k in range(30):
            w.add_message(a, k, b'{"k": %d}' % k, k)
        late = w.register_channel("/ude/events", "json", schema)
        for k in range(30, 40):  # more than a chunk: the channel's record closes without it
            w.add_message(a, k, b'{"k": %d}' % k, k)
        for k in range(40, 70):
            w.add_message(late if k % 3 else a, k, b'{"k": %d}' % k, k)
        w.finish()
    _check_subset(path)
    events = read_log(path, topics=WANTED).messages("/ude/events")
    assert [m.value["k"] for m in events] == [k for k in range(40, 70) if k % 3]


RECORDS = [
    {"t_s": 1.5, "a": [1.0, 2.0], "stage_name": "takeoff", "nested": {"t_s": 9.0, "x": 1}},
    {"nested": {"t_s": 9.0}, "t_s": 2.5, "a": [3.0]},  # a key after a nested object
    {"t_s": 3.5, "a": [math.nan, 1.0], "latency_s": math.inf, "ok": True},  # moved values
    {"t_s": 4.5, "a": [], "nested": {"deep": math.nan}, "s": 'say "t_s": 7'},
    {"t_s": 5.5, 'we"ird': 1, "a": None, "l": [[1, 2], [3]]},
    {"x": 1},  # the keys absent
]


@pytest.mark.parametrize("rec", RECORDS)
def test_decoding_some_fields_is_decoding_all_and_picking(rec: dict) -> None:
    for data in (encode_json(rec), json.dumps(rec).encode()):  # ours, and with whitespace
        full = decode_json(data)
        for keys in (("t_s",), ("t_s", "a"), ("a", "t_s", "nested"), ("latency_s", "ok"),
                     ("s", "we\"ird", "l"), ("missing",)):
            want = {k: full[k] for k in keys if k in full}
            assert _same(decode_json_fields(data, keys), want), (data, keys)


def test_state_records_with_fields(flight: Path) -> None:
    c = read_log(flight, topics=("/ude/state",))
    full = c.state_records()
    part = c.state_records(("k", "pos_err_ned_m"))
    assert len(part) == len(full) == 400
    assert all(_same(p, {"k": f["k"], "pos_err_ned_m": f["pos_err_ned_m"]})
               for p, f in zip(part, full, strict=True))
