"""Reading an MCAP file's messages chunk by chunk, without the ``mcap`` library's per-record objects.

Replay reads every message of a few topics, in the order they were written. The library's
iterator makes a Python object per record (and reads each field through a stream object);
here each chunk (found through the summary's chunk indexes) is read in one piece, checked
(opcode, lengths, compression, the CRC of its records), decompressed with the libraries
``mcap`` itself uses (``zstandard``, ``lz4``), and its message records found in the
decompressed bytes: by the chunk's MessageIndex records (read with it, they follow it in the
file) where the records they point at chain over the whole chunk, which proves they are the
records a walk from the start finds, else by that walk. The messages are kept as arrays over
the chunk's bytes (:class:`ChunkMessages`: no Python object per message until one is asked
for). They come out in the same order as the library's ``iter_messages(log_time_order=False)``:
chunk after chunk as the summary lists them, each chunk's records in their order.

MCAP layout read (the MCAP specification, version 0): a record is an opcode (1 byte), its
content's length (uint64) and the content, little endian. A Chunk (opcode 6): start and end
log time (uint64 each), uncompressed size (uint64), uncompressed CRC32 (uint32, 0: not
computed), compression (uint32-prefixed string), records (uint64-prefixed bytes). A Message
(opcode 5) inside it: channel id (uint16), sequence (uint32), log time (uint64, ns), publish
time (uint64), and the message bytes to the end of the record. A MessageIndex (opcode 7): channel
id (uint16), then uint32-prefixed (log time, offset into the chunk's records) uint64 pairs.
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Iterator, Sequence

import numpy as np

from ..errors import BagError

CHUNK, MESSAGE, MESSAGE_INDEX = 6, 5, 7
_RECORD = struct.Struct("<BQ")  # opcode, content length
_CHUNK_HEAD = struct.Struct("<QQQII")  # start, end, uncompressed size, CRC, compression length
_MESSAGE_DATA = 1 + 8 + 2 + 4 + 8 + 8  # a message record's bytes before its data


def _decompress(compression: str, data: bytes, size: int) -> bytes:
    if compression == "":
        return data
    if compression == "zstd":
        import zstandard

        return zstandard.decompress(data, size)
    if compression == "lz4":
        import lz4.frame

        return lz4.frame.decompress(data)
    raise BagError(f"unknown chunk compression {compression!r} (MCAP chunks are zstd, lz4 or uncompressed)")


def chunk_records(record: bytes) -> bytes:
    """The decompressed records of one Chunk record (its opcode and length prefix included),
    checked: BagError if it is not a chunk, is truncated, uses an unknown compression, does not
    decompress to its stated size or fails its CRC."""
    if len(record) < _RECORD.size + _CHUNK_HEAD.size:
        raise BagError(f"truncated chunk: {len(record)} bytes")
    opcode, length = _RECORD.unpack_from(record, 0)
    if opcode != CHUNK:
        raise BagError(f"not a chunk: record opcode {opcode:#x} where the chunk index points")
    if _RECORD.size + length > len(record):
        raise BagError(f"truncated chunk: {length} bytes stated, {len(record) - _RECORD.size} there")
    _, _, size, crc, name_length = _CHUNK_HEAD.unpack_from(record, _RECORD.size)
    pos = _RECORD.size + _CHUNK_HEAD.size
    compression = record[pos : pos + name_length].decode("utf-8", errors="replace")
    pos += name_length
    if pos + 8 > len(record):
        raise BagError("truncated chunk: its header runs past its end")
    (data_length,) = struct.unpack_from("<Q", record, pos)
    pos += 8
    if pos + data_length > len(record):
        raise BagError(f"truncated chunk: {data_length} bytes of records stated, {len(record) - pos} there")
    try:
        data = _decompress(compression, record[pos : pos + data_length], size)
    except BagError:
        raise
    except Exception as err:  # zstandard and lz4 raise their own error classes
        raise BagError(f"chunk does not decompress ({compression}: {type(err).__name__}: {err})") from err
    if len(data) != size:
        raise BagError(f"chunk decompresses to {len(data)} bytes, {size} stated")
    if crc != 0 and zlib.crc32(data) != crc:
        raise BagError(f"chunk CRC mismatch: {zlib.crc32(data):#010x} computed, {crc:#010x} stated")
    return data


@dataclass(frozen=True, eq=False)  # its fields are arrays: no field-wise == or hash
class ChunkMessages(Sequence):
    """A chunk's messages on the wanted topics, in their order, as arrays over its decompressed
    records ``data``: message i is on ``topics[topic[i]]``, logged at ``log_times[i]`` ns, its
    CDR bytes ``data[starts[i]:ends[i]]``. Item i is (topic, log time ns, a view of its bytes);
    a slice, the messages of the slice."""

    data: bytes
    topics: tuple[str, ...]
    topic: np.ndarray
    log_times: np.ndarray
    starts: np.ndarray
    ends: np.ndarray

    def __len__(self) -> int:
        return len(self.topic)

    def __getitem__(self, i):
        if isinstance(i, slice):  # the messages of the slice, over the same bytes
            return ChunkMessages(
                self.data, self.topics, *(a[i] for a in (self.topic, self.log_times, self.starts, self.ends))
            )
        start, end = int(self.starts[i]), int(self.ends[i])
        return self.topics[self.topic[i]], int(self.log_times[i]), memoryview(self.data)[start:end]

    def where(self) -> dict[str, np.ndarray]:
        """Topic -> the indices (n,) of its messages, for the topics that have any, in order of first message."""
        found = np.unique(self.topic, return_index=True)
        return {self.topics[k]: np.flatnonzero(self.topic == k) for k in found[0][np.argsort(found[1])]}


def chunk_messages(data: bytes, topics: dict[int, str], index: bytes = b"") -> ChunkMessages:
    """The Message records in a chunk's decompressed records ``data`` whose channel id is in
    ``topics`` (channel id -> topic), in their order. ``index``: the chunk's MessageIndex
    records, if read; where the positions they give chain over the whole chunk (each record
    ends where the next starts, the first at 0, the last at the end) they are the records the
    walk would find and it is skipped. BagError if a record runs past the chunk's end."""
    positions = _indexed_positions(data, index) if index else None
    if positions is None:
        positions = _walked_positions(data)
    buffer = np.frombuffer(data, dtype=np.uint8)
    names = tuple(dict.fromkeys(topics.values()))
    code_of = np.full(max(topics, default=0) + 1, -1)  # channel id -> its topic's index in names, or -1
    for cid, topic in topics.items():
        code_of[cid] = names.index(topic)
    channel = _gathered(buffer, positions + _RECORD.size, "<u2").astype(np.int64)
    topic = np.where(channel < len(code_of), code_of[np.minimum(channel, len(code_of) - 1)], -1)
    kept = positions[topic >= 0]
    ends = kept + _RECORD.size + _gathered(buffer, kept + 1, "<u8").astype(np.int64)
    log_times = _gathered(buffer, kept + _RECORD.size + 6, "<u8")
    return ChunkMessages(data, names, topic[topic >= 0], log_times, kept + _MESSAGE_DATA, ends)


def _gathered(buffer: np.ndarray, at: np.ndarray, dtype: str) -> np.ndarray:
    """The little-endian values of ``dtype`` at byte offsets ``at`` of ``buffer``, as an array."""
    if len(at) == 0:  # (a buffer shorter than one value has no windows to take)
        return np.zeros(0, dtype=dtype)
    windows = np.lib.stride_tricks.sliding_window_view(buffer, np.dtype(dtype).itemsize)  # a view
    return np.ascontiguousarray(windows[at]).view(dtype)[:, 0]


def _walked_positions(data: bytes) -> np.ndarray:
    """Where the Message records of ``data`` start, walking record after record."""
    end = len(data)
    pos = 0
    found = []
    record = _RECORD.unpack_from
    while pos < end:
        opcode, length = record(data, pos) if pos + _RECORD.size <= end else (None, 0)
        if opcode is None or (opcode == MESSAGE and pos + _MESSAGE_DATA > end):
            raise BagError(f"a record in a chunk is cut short at byte {pos} of {end}")
        if opcode == MESSAGE and length < _MESSAGE_DATA - _RECORD.size:
            raise BagError(f"a message record at byte {pos} of a chunk is shorter ({length} bytes) than its header")
        following = pos + _RECORD.size + length
        if following > end:
            raise BagError(f"a record in a chunk runs past its end ({following} of {end} bytes)")
        if opcode == MESSAGE:
            found.append(pos)
        pos = following
    return np.array(found, dtype=np.int64)


def _indexed_positions(data: bytes, index: bytes) -> np.ndarray | None:
    """Where the Message records of ``data`` start, by the chunk's MessageIndex records
    ``index`` (opcode 7: channel id uint16, then uint32-prefixed (log time, offset) uint64
    pairs), if those records are well formed and their Message records chain over the whole
    chunk; else None (the walk decides)."""
    offsets, pos = [], 0
    while pos + _RECORD.size + 6 <= len(index):
        opcode, length = _RECORD.unpack_from(index, pos)
        content = pos + _RECORD.size
        (size,) = struct.unpack_from("<I", index, content + 2)
        if opcode != MESSAGE_INDEX or size % 16 or content + 6 + size > min(len(index), content + length):
            return None
        offsets.append(np.frombuffer(index, dtype="<u8", count=size // 8, offset=content + 6)[1::2])
        pos = content + length
    positions = np.sort(np.concatenate(offsets)) if offsets else np.zeros(0, dtype="<u8")
    end = len(data)
    if pos != len(index) or not len(positions) or positions[0] != 0 or int(positions[-1]) + _MESSAGE_DATA > end:
        return None
    positions = positions.astype(np.int64)  # each below the chunk's end: exact
    buffer = np.frombuffer(data, dtype=np.uint8)
    lengths = _gathered(buffer, positions + 1, "<u8")
    if (buffer[positions] != MESSAGE).any() or ((lengths < _MESSAGE_DATA - _RECORD.size) | (lengths > end)).any():
        return None
    following = positions + _RECORD.size + lengths.astype(np.int64)
    return positions if (following[:-1] == positions[1:]).all() and following[-1] == end else None


def read_file_chunks(file: Path, summary, topics: Iterable[str]) -> Iterator[ChunkMessages]:
    """The messages on ``topics`` in one MCAP ``file`` whose ``summary`` (the ``mcap``
    library's, with chunk indexes) is given, in write order: a :class:`ChunkMessages` of
    (topic, log time in ns, CDR bytes) per chunk. BagError if a wanted topic is not CDR or a chunk is bad."""
    wanted = set(topics)
    channels = {cid: ch for cid, ch in summary.channels.items() if ch.topic in wanted}
    for channel in channels.values():
        if channel.message_encoding != "cdr":
            raise BagError(f"{file}: topic {channel.topic} is encoded {channel.message_encoding!r}, expected cdr")
    by_id = {cid: ch.topic for cid, ch in channels.items()}
    with open(file, "rb") as stream:
        for index in summary.chunk_indexes:
            if index.message_index_offsets and not by_id.keys() & index.message_index_offsets.keys():
                continue  # the chunk holds none of the wanted channels (as the library skips it)
            stream.seek(index.chunk_start_offset)
            record = stream.read(index.chunk_length)
            message_index = stream.read(index.message_index_length)  # the chunk's MessageIndex records follow it
            try:
                yield chunk_messages(chunk_records(record), by_id, message_index)
            except BagError as err:
                raise BagError(f"{file}: chunk at byte {index.chunk_start_offset}: {err}") from None
