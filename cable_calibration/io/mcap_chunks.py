"""Reading an MCAP file's messages chunk by chunk, without the ``mcap`` library's per-record objects.

Replay reads every message of a few topics, in the order they were written. The library's
iterator makes a Python object per record (and reads each field through a stream object);
here each chunk (found through the summary's chunk indexes) is read in one piece, checked
(opcode, lengths, compression, the CRC of its records), decompressed with the libraries
``mcap`` itself uses (``zstandard``, ``lz4``), and its message records sliced out of the
decompressed bytes by offset. The messages come out in the same order as the library's
``iter_messages(log_time_order=False)``: chunk after chunk as the summary lists them, each
chunk's records in their order.

MCAP layout read (the MCAP specification, version 0): a record is an opcode (1 byte), its
content's length (uint64) and the content, little endian. A Chunk (opcode 6): start and end
log time (uint64 each), uncompressed size (uint64), uncompressed CRC32 (uint32, 0: not
computed), compression (uint32-prefixed string), records (uint64-prefixed bytes). A Message
(opcode 5) inside it: channel id (uint16), sequence (uint32), log time (uint64, ns), publish
time (uint64), and the message bytes to the end of the record.
"""

from __future__ import annotations

import struct
import zlib
from pathlib import Path
from typing import Iterable, Iterator

from ..errors import BagError

CHUNK, MESSAGE = 6, 5
_RECORD = struct.Struct("<BQ")  # opcode, content length
_CHUNK_HEAD = struct.Struct("<QQQII")  # start, end, uncompressed size, CRC, compression length
_MESSAGE_HEAD = struct.Struct("<BQHIQ")  # opcode, length, channel id, sequence, log time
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


def chunk_messages(data: bytes, topics: dict[int, str]) -> Iterator[tuple[str, int, memoryview]]:
    """(topic, log time in ns, message bytes) of the Message records in a chunk's decompressed
    records ``data`` whose channel id is in ``topics`` (channel id -> topic), in their order.
    The bytes are views into ``data``. BagError if a record runs past the chunk's end."""
    view = memoryview(data)
    end = len(data)
    pos = 0
    head, record = _MESSAGE_HEAD.unpack_from, _RECORD.unpack_from
    while pos < end:
        if pos + _MESSAGE_DATA <= end:
            opcode, length, channel, _, log_time = head(data, pos)
        else:
            opcode, length = record(data, pos) if pos + _RECORD.size <= end else (None, 0)
            if opcode is None or opcode == MESSAGE:
                raise BagError(f"a record in a chunk is cut short at byte {pos} of {end}")
        following = pos + _RECORD.size + length
        if following > end:
            raise BagError(f"a record in a chunk runs past its end ({following} of {end} bytes)")
        if opcode == MESSAGE:
            topic = topics.get(channel)
            if topic is not None:
                yield topic, log_time, view[pos + _MESSAGE_DATA : following]
        pos = following


def read_file_chunks(file: Path, summary, topics: Iterable[str]) -> Iterator[list[tuple[str, int, memoryview]]]:
    """The messages on ``topics`` in one MCAP ``file`` whose ``summary`` (the ``mcap``
    library's, with chunk indexes) is given, in write order: a list of (topic, log time in ns,
    CDR bytes) per chunk. BagError if a wanted topic is not CDR or a chunk is bad."""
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
            try:
                yield list(chunk_messages(chunk_records(stream.read(index.chunk_length)), by_id))
            except BagError as err:
                raise BagError(f"{file}: chunk at byte {index.chunk_start_offset}: {err}") from None
