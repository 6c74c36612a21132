"""The bulk reader (io/mcap_chunks, bag_reader.read_batches): the library iterator's messages
in its order, and a clear BagError for a bad chunk: truncated, of an unknown compression,
failing its CRC, not decompressing, a record cut short; a topic not encoded as CDR."""

import struct
import zlib

import pytest
from mcap.writer import CompressionType, Writer

from cable_calibration.errors import BagError
from cable_calibration.io.bag_reader import read_batches, read_chunked, read_raw
from cable_calibration.io.mcap_chunks import _indexed_positions, chunk_messages, chunk_records
from test_bag import _write

TOPICS = ["/joint_states", "/inclinometer_1/imu"]


def _message(channel: int, log_time: int, data: bytes) -> bytes:
    content = struct.pack("<HIQQ", channel, 0, log_time, log_time) + data
    return struct.pack("<BQ", 5, len(content)) + content


def _chunk(records: bytes, compression: str = "", crc: int | None = None, size: int | None = None) -> bytes:
    """A Chunk record (opcode and length included) holding ``records`` as they are."""
    name = compression.encode()
    head = struct.pack(
        "<QQQI", 0, 0, len(records) if size is None else size, zlib.crc32(records) if crc is None else crc
    )
    content = head + struct.pack("<I", len(name)) + name + struct.pack("<Q", len(records)) + records
    return struct.pack("<BQ", 6, len(content)) + content


def test_the_bulk_read_is_the_iterators(tmp_path):
    _write(tmp_path / "rec", n=300)
    raw = [(t, time, bytes(d)) for t, time, d in read_raw(tmp_path / "rec", TOPICS)]
    assert [(t, time, bytes(d)) for t, time, d in read_chunked(tmp_path / "rec", TOPICS)] == raw
    assert [(t, time, bytes(d)) for t, time, d in read_chunked(tmp_path / "rec", TOPICS[:1])] == [
        m for m in raw if m[0] == TOPICS[0]
    ]


def test_a_chunk_is_read_and_its_messages_sliced():
    records = _message(1, 10, b"\x00\x01\x00\x00abc") + _message(2, 11, b"x") + _message(1, 12, b"")
    data = chunk_records(_chunk(records))
    assert [(t, time, bytes(d)) for t, time, d in chunk_messages(data, {1: "/a"})] == [
        ("/a", 10, b"\x00\x01\x00\x00abc"),
        ("/a", 12, b""),
    ]
    unknown_record = struct.pack("<BQ", 0x7F, 3) + b"xyz"  # records of other kinds are skipped
    assert len(list(chunk_messages(chunk_records(_chunk(unknown_record + records)), {2: "/b"}))) == 1


def _message_index(channel: int, entries: list[tuple[int, int]]) -> bytes:
    """A MessageIndex record: ``channel``'s (log time, offset in the chunk's records) pairs."""
    pairs = b"".join(struct.pack("<QQ", time, offset) for time, offset in entries)
    content = struct.pack("<HI", channel, len(pairs)) + pairs
    return struct.pack("<BQ", 7, len(content)) + content


def test_the_message_index_finds_the_walks_messages_or_the_walk_decides():
    a, b, c = _message(1, 10, b"\x00\x01\x00\x00abc"), _message(2, 11, b"x"), _message(1, 12, b"")
    records = a + b + c
    walked = [(t, time, bytes(d)) for t, time, d in chunk_messages(records, {1: "/a", 2: "/b"})]
    assert walked == [("/a", 10, b"\x00\x01\x00\x00abc"), ("/b", 11, b"x"), ("/a", 12, b"")]
    index = _message_index(1, [(10, 0), (12, len(a + b))]) + _message_index(2, [(11, len(a))])
    assert _indexed_positions(records, index).tolist() == [0, len(a), len(a + b)]  # the index is used
    messages = chunk_messages(records, {1: "/a", 2: "/b"}, index)
    assert [(t, time, bytes(d)) for t, time, d in messages] == walked
    assert list(messages.where()) == ["/a", "/b"] and messages.where()["/a"].tolist() == [0, 2]
    assert [(t, time, bytes(d)) for t, time, d in messages[1:]] == walked[1:]
    # an index that misses a record, points off a record, or is cut short: the walk's messages
    unknown = struct.pack("<BQ", 0x7F, 3) + b"xyz"
    for data, bad in [
        (records, _message_index(1, [(10, 0), (12, len(a + b))])),
        (records, index[:-3]),
        (unknown + records, _message_index(1, [(10, len(unknown))])),
        (records, _message_index(1, [(10, 1)])),
        (records, _message_index(1, [])),
        (records, index + _message_index(1, [(13, 2**64 - 1)])),
    ]:
        assert _indexed_positions(data, bad) is None
        expected = [(t, time, bytes(d)) for t, time, d in chunk_messages(data, {1: "/a", 2: "/b"})]
        assert [(t, time, bytes(d)) for t, time, d in chunk_messages(data, {1: "/a", 2: "/b"}, bad)] == expected
    with pytest.raises(BagError, match="runs past its end|cut short"):
        chunk_messages(records[:-2], {1: "/a"}, index)


def test_bad_chunks_are_clear_errors():
    records = _message(1, 10, b"\x00\x01\x00\x00abc") * 3
    good = _chunk(records)
    with pytest.raises(BagError, match="truncated chunk"):
        chunk_records(good[:-5])
    with pytest.raises(BagError, match="truncated chunk"):
        chunk_records(good[:20])
    with pytest.raises(BagError, match="unknown chunk compression 'brotli'"):
        chunk_records(_chunk(records, "brotli"))
    with pytest.raises(BagError, match="CRC mismatch"):
        chunk_records(_chunk(records, crc=zlib.crc32(records) ^ 1))
    with pytest.raises(BagError, match="decompresses to"):
        chunk_records(_chunk(records, size=len(records) + 1))
    with pytest.raises(BagError, match="does not decompress"):
        chunk_records(_chunk(b"not zstd at all", "zstd", crc=0))
    with pytest.raises(BagError, match="not a chunk"):
        chunk_records(b"\x05" + good[1:])
    with pytest.raises(BagError, match="runs past its end|cut short"):
        list(chunk_messages(records[:-2], {1: "/a"}))
    short = struct.pack("<BQ", 5, 10) + bytes(10)  # a message record whose length leaves out its header's end
    with pytest.raises(BagError, match="shorter .* than its header"):
        chunk_messages(short + records, {1: "/a"})


def test_a_chunk_without_records_has_no_messages():
    for data in (b"", struct.pack("<BQ", 2, 3) + b"abc"):  # nothing; one record that is not a message
        assert len(chunk_messages(data, {1: "/a"})) == 0


def test_a_bag_with_a_bad_chunk_or_no_summary_is_refused(tmp_path):
    _write(tmp_path / "rec", n=300)
    data = bytearray((tmp_path / "rec" / "rec_0.mcap").read_bytes())
    at = data.index(b"zstd") + 4 + 8 + 40  # inside the first chunk's compressed records
    data[at : at + 8] = bytes(8)
    (tmp_path / "bad.mcap").write_bytes(bytes(data))
    with pytest.raises(BagError, match=r"bad\.mcap: chunk at byte \d+: "):
        list(read_batches(tmp_path / "bad.mcap", TOPICS))
    whole = (tmp_path / "rec" / "rec_0.mcap").read_bytes()
    (tmp_path / "truncated.mcap").write_bytes(whole[: len(whole) // 2])
    with pytest.raises(BagError, match="truncated.mcap"):
        list(read_batches(tmp_path / "truncated.mcap", TOPICS))


def test_lz4_chunks_are_read_and_a_topic_not_in_cdr_is_refused(tmp_path):
    path = tmp_path / "json.mcap"
    with open(path, "wb") as stream:
        writer = Writer(stream, compression=CompressionType.LZ4)
        writer.start("ros2", "test")
        schema = writer.register_schema("sensor_msgs/msg/Imu", "jsonschema", b"{}")
        channel = writer.register_channel("/inclinometer_1/imu", "json", schema)
        writer.add_message(channel, 1, b"{}", 1)
        cdr = writer.register_channel("/joint_states", "cdr", schema)
        writer.add_message(cdr, 2, b"\x00\x01\x00\x00cdr", 2)
        writer.finish()
    assert [[(t, time, bytes(d)) for t, time, d in batch] for batch in read_batches(path, TOPICS[:1])] == [
        [("/joint_states", 2, b"\x00\x01\x00\x00cdr")]
    ]
    with pytest.raises(BagError, match="encoded 'json', expected cdr"):
        list(read_batches(path, TOPICS))
