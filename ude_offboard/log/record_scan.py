"""The MCAP record framing, scanned fast and tolerant of truncation (docs/design.md §6).

An MCAP file is the magic, then records of (opcode u8, length u64, body), then the magic
again. `scan_records` walks the top-level records of an open file itself rather than through
mcap's StreamReader: that reader parses every record, every entry of every message index and
every message inside every chunk into Python objects, about 3 s for a 60 s flight (180 000
messages), even when one topic is wanted. Here the index records are skipped with a seek,
chunks are decompressed with the same codecs mcap uses and their records are framed with
`struct`; a message becomes a Python object only if its channel is wanted. Where the
chunk's message indexes follow it (every writer's default), they locate the messages
(`scan_indexed_chunk`: the offsets of all messages, their lengths gathered with numpy, must
tile the chunk exactly with the other records in the gaps, or the chunk is framed record by
record, `scan_chunk`): no Python work per unwanted message, which is ~90 % of a flight's.
The rare records (header, schema, channel, metadata, statistics) are parsed with mcap's own
record classes.

Truncation: a record whose length runs past the end of the file, or a file that ends inside
a record header, ends the scan ("file ends before the footer"); a chunk whose CRC, compression
or framing is bad is reported and skipped whole, and the scan goes on with the next record.
"""

from __future__ import annotations

import io
import struct
import zlib
from collections.abc import Callable, Sequence
from typing import IO, Any

import lz4.frame as lz4_frame  # mcap's own dependencies: the codecs it writes chunks with
import numpy as np
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, Header, Metadata, Schema, Statistics

MAGIC = b"\x89MCAP0\r\n"
_RECORD_HEAD = struct.Struct("<BQ")  # opcode, length
_U64 = struct.Struct("<Q")
_MESSAGE_HEAD = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
_INDEX_HEAD = struct.Struct("<HI")  # MessageIndex: channel id, byte length of its entries
_CHUNK_HEAD = struct.Struct("<QQQII")  # start, end, uncompressed size and CRC, len(compression)
_MESSAGE, _CHANNEL, _SCHEMA = int(Opcode.MESSAGE), int(Opcode.CHANNEL), int(Opcode.SCHEMA)
_CHUNK, _MESSAGE_INDEX = int(Opcode.CHUNK), int(Opcode.MESSAGE_INDEX)
_PARSED = {  # top-level records read with mcap's classes; others but chunks are skipped
    int(Opcode.HEADER): Header.read,
    int(Opcode.SCHEMA): Schema.read,
    int(Opcode.CHANNEL): Channel.read,
    int(Opcode.METADATA): Metadata.read,
    int(Opcode.STATISTICS): Statistics.read,
}


class DamagedChunk(Exception):
    """A chunk that cannot be used: bad CRC, compression or record framing."""


def _parse(read: Callable[[ReadDataStream], Any], body: bytes) -> Any:
    return read(ReadDataStream(io.BytesIO(body)))


def chunk_records(body: bytes) -> bytes:
    """The decompressed, CRC-checked records of a Chunk record's body."""
    _, _, size, crc, n = _CHUNK_HEAD.unpack_from(body, 0)
    at = _CHUNK_HEAD.size
    compression = body[at : at + n].decode()
    (length,) = _U64.unpack_from(body, at + n)
    data = body[at + n + 8 : at + n + 8 + length]
    if len(data) != length:
        raise DamagedChunk(f"chunk data is {len(data)} of {length} bytes")
    try:
        if compression == "zstd":
            data = zstandard.decompress(data, size)
        elif compression == "lz4":
            data = lz4_frame.decompress(data)
        elif compression:
            raise DamagedChunk(f"unknown chunk compression {compression!r}")
    except DamagedChunk:
        raise
    except Exception as e:  # the codec's own errors: a damaged chunk
        raise DamagedChunk(f"{type(e).__name__}: {e}") from e
    if crc != 0 and zlib.crc32(data) != crc:
        raise DamagedChunk(f"crc validation failed: expected {crc}, found {zlib.crc32(data)}")
    return data


class Scanner:
    """Receives the records of one file. `wanted(channel)` says whether a channel's messages
    are kept; those go to `on_message(channel_id, sequence, log_time, publish_time, data)`,
    the messages of the other known channels are only counted (`other_messages`), and the
    header, schema, channel, metadata and statistics records go to `on_record`."""

    def __init__(self, wanted: Callable[[Channel], bool],
                 on_message: Callable[[int, int, int, int, bytes], None],
                 on_record: Callable[[Any], None]) -> None:
        self._wanted = wanted
        self._on_message = on_message
        self.on_record = on_record
        self.keep: dict[int, bool] = {}  # channel id -> its messages are kept
        self.other_messages = 0

    def channel(self, ch: Channel) -> None:
        if ch.id not in self.keep:
            self.keep[ch.id] = self._wanted(ch)
        self.on_record(ch)

    def _message(self, data: bytes, start: int, stop: int) -> None:
        channel_id, seq, log_time, publish_time = _MESSAGE_HEAD.unpack_from(data, start)
        kept = self.keep.get(channel_id)
        if kept:
            self._on_message(channel_id, seq, log_time, publish_time,
                             data[start + _MESSAGE_HEAD.size : stop])
        elif kept is not None:  # a message before its channel is not from a known writer
            self.other_messages += 1

    def scan_chunk(self, data: bytes) -> None:
        """Frame the records of a decompressed chunk one by one; a framing error raises
        DamagedChunk before anything of the chunk is passed on, so a damaged chunk is
        dropped whole."""
        self._apply(data, _frame(data, 0, len(data)))

    def _apply(self, data: bytes, found: Sequence[tuple[int, int, int]]) -> None:
        for opcode, start, stop in found:
            if opcode == _MESSAGE:
                self._message(data, start, stop)
            elif opcode == _CHANNEL:
                self.channel(_parse(Channel.read, data[start:stop]))
            elif opcode == _SCHEMA:
                self.on_record(_parse(Schema.read, data[start:stop]))

    def scan_indexed_chunk(self, data: bytes, indexes: Sequence[bytes]) -> None:
        """The chunk's records, its messages located by its MessageIndex records' bodies;
        falls back to `scan_chunk` unless the indexed messages and the other records tile
        the chunk exactly (so nothing in it is missed: a channel record without messages
        in this chunk, a writer that indexes only some channels)."""
        located = _locate(data, indexes)
        if located is None:
            self.scan_chunk(data)
            return
        counts, owner, starts, ends, gaps = located
        self._apply(data, gaps)  # channel and schema records, before their messages
        emit, unpack = self._on_message, _MESSAGE_HEAD.unpack_from
        for channel_id, count in counts.items():
            kept = self.keep.get(channel_id)
            if not kept:
                if kept is not None:
                    self.other_messages += count
                continue
            mine = owner == channel_id
            for start, stop in zip(starts[mine].tolist(), ends[mine].tolist(), strict=True):
                _, seq, log_time, publish_time = unpack(data, start)
                emit(channel_id, seq, log_time, publish_time,
                     data[start + _MESSAGE_HEAD.size : stop])

    def top_level_message(self, body: bytes) -> None:
        if len(body) < _MESSAGE_HEAD.size:
            raise ValueError("message record shorter than its header")
        self._message(body, 0, len(body))


def _frame(data: bytes, pos: int, end: int) -> list[tuple[int, int, int]]:
    """(opcode, body start, body end) of the records in data[pos:end]."""
    found: list[tuple[int, int, int]] = []
    head, unpack_head = _RECORD_HEAD.size, _RECORD_HEAD.unpack_from
    while pos < end:
        if pos + head > end:
            raise DamagedChunk("chunk ends inside a record header")
        opcode, length = unpack_head(data, pos)
        start = pos + head
        pos = start + length
        if pos > end:
            raise DamagedChunk("a record runs past the end of its chunk")
        if opcode == _MESSAGE and length < _MESSAGE_HEAD.size:
            raise DamagedChunk("message record shorter than its header")
        found.append((opcode, start, pos))
    return found


def _gather(buf: np.ndarray, at: np.ndarray, dtype: str) -> np.ndarray:
    """The little-endian integers of type ``dtype`` that start at the byte offsets ``at``."""
    width = np.dtype(dtype).itemsize
    return buf[at[:, None] + np.arange(width)].view(dtype).ravel()


_Located = tuple[dict[int, int], np.ndarray, np.ndarray, np.ndarray, list[tuple[int, int, int]]]


def _locate(data: bytes, indexes: Sequence[bytes]) -> _Located | None:
    """The chunk's messages from its indexes: (channel id -> message count, and in file
    order each message's channel id, body start and body end), and the framed records
    between the messages; None where the indexes do not account for the chunk exactly."""
    offsets_by_channel: dict[int, np.ndarray] = {}
    for body in indexes:
        if len(body) < _INDEX_HEAD.size:
            return None
        channel_id, n = _INDEX_HEAD.unpack_from(body, 0)
        if n % 16 or _INDEX_HEAD.size + n > len(body) or channel_id in offsets_by_channel:
            return None
        entries = np.frombuffer(body, dtype="<u8", count=n // 8, offset=_INDEX_HEAD.size)
        offsets_by_channel[channel_id] = np.sort(entries[1::2].astype(np.int64))
    size = len(data)
    buf = np.frombuffer(data, dtype=np.uint8)
    channels = list(offsets_by_channel)
    if not channels:
        return None
    counts = [len(offsets_by_channel[c]) for c in channels]
    at = np.concatenate([offsets_by_channel[c] for c in channels])
    owner = np.repeat(np.array(channels, dtype=np.int64), counts)
    order = np.argsort(at, kind="stable")
    at, owner = at[order], owner[order]
    if at.size == 0 or at[0] < 0 or at[-1] + _RECORD_HEAD.size + _MESSAGE_HEAD.size > size:
        return None
    if (buf[at] != _MESSAGE).any():
        return None
    lengths = _gather(buf, at + 1, "<u8").astype(np.int64)
    if (lengths < _MESSAGE_HEAD.size).any():
        return None
    starts = at + _RECORD_HEAD.size
    ends = starts + lengths
    if ends[-1] > size or (ends[:-1] > at[1:]).any():
        return None
    if (_gather(buf, starts, "<u2").astype(np.int64) != owner).any():
        return None
    gaps: list[tuple[int, int, int]] = []
    edges = np.concatenate(([0], ends))  # each gap runs from a message's end to the next
    nexts = np.concatenate((at, [size]))
    try:
        for i in np.nonzero(edges != nexts)[0]:
            gaps += _frame(data, int(edges[i]), int(nexts[i]))
    except DamagedChunk:
        return None
    if any(opcode == _MESSAGE for opcode, _, _ in gaps):
        return None  # a message the indexes do not list
    return dict(zip(channels, counts, strict=True)), owner, starts, ends, gaps


def scan_records(f: IO[bytes], size: int, scanner: Scanner,
                 on_damaged_chunk: Callable[[str], None]) -> tuple[int, bool, str | None]:
    """Scan a file whose 8-byte magic has been checked; returns (bytes read completely,
    footer and closing magic seen, why the scan stopped early or None). A chunk's records
    are passed on once the records after it show whether its message indexes are all
    there (else, a file cut among them, it is framed record by record)."""
    pos = len(MAGIC)
    f.seek(pos)
    head = _RECORD_HEAD.size
    chunk: bytes | None = None  # the last chunk's records, until its indexes are read
    indexes: list[bytes] = []

    def pass_chunk(indexed: bool) -> None:
        nonlocal chunk
        if chunk is None:
            return
        data, chunk = chunk, None
        try:
            if indexed and indexes:
                scanner.scan_indexed_chunk(data, indexes)
            else:
                scanner.scan_chunk(data)
        except Exception as e:  # framing or a record inside the chunk: drop the chunk
            on_damaged_chunk(f"{type(e).__name__}: {e}")
        indexes.clear()

    while True:
        raw = f.read(head)
        if len(raw) < head:
            pass_chunk(False)
            return pos, False, f"file ends before the footer (at byte {size})"
        opcode, length = _RECORD_HEAD.unpack(raw)
        if length > size - pos - head:
            pass_chunk(False)
            return pos, False, f"file ends before the footer (at byte {size})"
        if opcode == _MESSAGE_INDEX and chunk is not None:
            indexes.append(f.read(length))
            pos += head + length
            continue
        pass_chunk(True)
        if opcode == Opcode.FOOTER:
            f.seek(length, io.SEEK_CUR)
            pos += head + length
            magic = f.read(len(MAGIC))
            if len(magic) < len(MAGIC):
                return pos, True, "file ends inside the closing magic"
            if magic != MAGIC:
                return pos, True, "bad closing magic"
            return pos + len(MAGIC), True, None
        if opcode == _CHUNK:
            try:
                chunk = chunk_records(f.read(length))
            except (DamagedChunk, struct.error, UnicodeDecodeError) as e:
                on_damaged_chunk(f"{type(e).__name__}: {e}")
        elif opcode == _MESSAGE or opcode in _PARSED:
            body = f.read(length)
            try:
                if opcode == _MESSAGE:
                    scanner.top_level_message(body)
                elif opcode == _CHANNEL:
                    scanner.channel(_parse(Channel.read, body))
                else:
                    scanner.on_record(_parse(_PARSED[opcode], body))
            except Exception as e:  # a damaged record outside a chunk: stop and report
                return pos, False, f"damaged record: {type(e).__name__}: {e}"
        else:  # indexes, summary offsets, data end, attachments: not needed
            f.seek(length, io.SEEK_CUR)
        pos += head + length
