"""The reader recovers a log cut at any byte (docs/design.md §6: a crash loses at most ~1 s)."""

from __future__ import annotations

import io
import random
from pathlib import Path

import pytest
from log_testkit import write_flight
from mcap.reader import make_reader

from ude_offboard.errors import LogError
from ude_offboard.log import read_log
from ude_offboard.log.reader import FlightLogContents


@pytest.fixture(scope="module")
def full_log(tmp_path_factory: pytest.TempPathFactory) -> tuple[bytes, FlightLogContents]:
    path = tmp_path_factory.mktemp("trunc") / "flight.mcap"
    # 2 s at 200 Hz, a chunk per 0.1 s of log time: ~20 chunks, then the summary section
    write_flight(str(path), ticks=400, flush_interval_s=0.1)
    return path.read_bytes(), read_log(path)


def _chunks(data: bytes) -> list[tuple[int, int, int, int]]:
    """(start offset, end offset, first log time, last log time) of every chunk, from the
    summary section (read with mcap's seeking reader)."""
    summary = make_reader(io.BytesIO(data)).get_summary()
    assert summary is not None
    return [
        (
            c.chunk_start_offset,
            c.chunk_start_offset + c.chunk_length,
            c.message_start_time,
            c.message_end_time,
        )
        for c in summary.chunk_indexes
    ]


def _cut_offsets(data: bytes) -> list[int]:
    """Seeded random offsets plus the edges of every record region of the file."""
    rng = random.Random(20260613)
    offsets = {rng.randrange(0, len(data)) for _ in range(100)}
    offsets.update(range(0, 40))  # the magic and the header record
    offsets.update(range(len(data) - 40, len(data) + 1))  # footer and closing magic
    chunks = _chunks(data)
    offsets.update(range(8, chunks[0][0], 13))  # header and metadata records
    for start, end, _, _ in chunks:
        offsets.update({start - 1, start, start + 1, start + 30, end - 1, end, end + 1})
    return sorted(o for o in offsets if 0 <= o <= len(data))


def test_cut_at_any_byte_recovers_a_growing_prefix(
    full_log: tuple[bytes, FlightLogContents], tmp_path: Path
) -> None:
    data, full = full_log
    assert not full.truncated
    cut_path = tmp_path / "cut.mcap"
    previous = -1
    for offset in _cut_offsets(data):
        cut_path.write_bytes(data[:offset])
        if offset < 8:
            with pytest.raises(LogError, match="expected an MCAP file"):
                read_log(cut_path)
            continue
        c = read_log(cut_path)  # never raises once the magic is complete
        assert c.recovered_messages >= previous, f"cut at {offset}"
        previous = c.recovered_messages
        if offset < len(data):
            assert c.truncated and c.error, f"cut at {offset} not reported"
            assert str(c.recovered_messages) in c.describe()
        # what is recovered is exactly the start of every topic
        for topic, messages in c.by_topic.items():
            reference = full.messages(topic)[: len(messages)]
            assert [m.data for m in messages] == [m.data for m in reference], topic
            assert [m.log_time_ns for m in messages] == [m.log_time_ns for m in reference]
        assert c.recovered_messages == sum(len(m) for m in c.by_topic.values())
    assert previous == full.recovered_messages


def test_cut_in_the_summary_or_closing_magic_keeps_every_message(
    full_log: tuple[bytes, FlightLogContents], tmp_path: Path
) -> None:
    data, full = full_log
    cut_path = tmp_path / "cut.mcap"
    for offset in (len(data) - 1, len(data) - 8, len(data) - 30, len(data) - 200):
        cut_path.write_bytes(data[:offset])
        c = read_log(cut_path)
        assert c.truncated
        assert c.recovered_messages == full.recovered_messages
        assert c.metadata == full.metadata


def test_loss_is_bounded_by_the_flush_interval(
    full_log: tuple[bytes, FlightLogContents], tmp_path: Path
) -> None:
    # a cut inside a chunk loses that chunk only: at most one flush interval (0.1 s here)
    # before the newest message written when the file was cut
    data, _ = full_log
    chunks = _chunks(data)
    assert len(chunks) >= 15
    rng = random.Random(7)
    cut_path = tmp_path / "cut.mcap"
    for start, end, t_first, t_last in rng.sample(chunks[1:], 8):
        assert t_last - t_first <= 100_000_000 + 5_000_000 + 10_000  # interval + 1 tick
        offset = rng.randrange(start, end)
        cut_path.write_bytes(data[:offset])
        c = read_log(cut_path)
        newest = max(m[-1].log_time_ns for m in c.by_topic.values())
        assert t_last - newest <= 100_000_000 + 5_000_000 + 10_000, f"cut at {offset}"


def test_file_of_garbage_after_the_magic_is_reported_not_raised(tmp_path: Path) -> None:
    path = tmp_path / "garbage.mcap"
    path.write_bytes(b"\x89MCAP0\r\n" + bytes(range(256)) * 10)
    c = read_log(path)
    assert c.truncated and c.recovered_messages == 0 and c.error


def test_a_damaged_chunk_is_skipped_and_reading_goes_on(
    full_log: tuple[bytes, FlightLogContents], tmp_path: Path
) -> None:
    data, full = full_log
    start, end, _, _ = _chunks(data)[5]
    damaged = bytearray(data)
    middle = (start + end) // 2
    damaged[middle] ^= 0xFF
    path = tmp_path / "damaged.mcap"
    path.write_bytes(bytes(damaged))
    c = read_log(path)
    assert c.truncated and c.damaged_chunks == 1 and "damaged chunk" in (c.error or "")
    assert c.expected_messages == full.recovered_messages  # the summary was still reached
    assert 0 < c.recovered_messages < full.recovered_messages
    states = [m.value["k"] for m in c.state()]
    lost = sorted(set(range(400)) - set(states))
    assert lost and lost == list(range(lost[0], lost[-1] + 1))  # one contiguous gap
    assert len(lost) <= 21  # one chunk: 0.1 s of 200 Hz ticks


@pytest.mark.parametrize("chunked", [True, False])
def test_files_from_other_mcap_writers_are_read(tmp_path: Path, chunked: bool) -> None:
    from mcap.writer import Writer

    path = tmp_path / "other.mcap"
    with open(path, "wb") as f:
        w = Writer(f, use_chunking=chunked, chunk_size=200)
        w.start()
        schema = w.register_schema("x.Thing", "jsonschema", b'{"type": "object"}')
        channel = w.register_channel("/thing", "json", schema)
        for k in range(50):
            w.add_message(channel, k, b'{"k": %d}' % k, k)
        w.finish()
    data = path.read_bytes()
    c = read_log(path)
    assert not c.truncated and [m.value["k"] for m in c.messages("/thing")] == list(range(50))
    previous = 0
    for offset in range(8, len(data), 37):
        path.write_bytes(data[:offset])
        n = read_log(path).recovered_messages
        assert n >= previous
        previous = n
