"""Reading rosbag2 bags with MCAP storage: their files, topics and raw CDR messages.

A bag is a ``.mcap`` file or a rosbag2 folder. Messages come out as CDR bytes, to be decoded
by :mod:`msg_adapters.cdr` (or rosbags, or rclpy); nothing here needs rclpy.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import islice
from pathlib import Path
from typing import Iterable, Iterator, Sequence

import yaml

from ..errors import BagError
from .mcap_chunks import read_file_chunks


def bag_files(path: str | Path) -> list[Path]:
    """The MCAP files of a bag: a ``.mcap`` file, or a rosbag2 folder (its metadata.yaml's
    ``relative_file_paths``, or its ``*.mcap`` files when it has no metadata.yaml)."""
    path = Path(path)
    if path.is_file():
        return [path]
    if not path.is_dir():
        raise BagError(f"no bag at {path}: neither an .mcap file nor a rosbag2 folder")
    meta = path / "metadata.yaml"
    if meta.is_file():
        try:
            info = yaml.safe_load(meta.read_text())["rosbag2_bagfile_information"]
            storage = info.get("storage_identifier")
            files = [path / p for p in info["relative_file_paths"]]
        except (yaml.YAMLError, KeyError, TypeError) as err:
            raise BagError(f"{meta} is not a rosbag2 metadata file: {err}") from err
        if storage != "mcap":
            raise BagError(f"{path} uses storage {storage!r}: only MCAP bags are read (convert with ros2 bag convert)")
        if info.get("compression_mode"):
            raise BagError(f"{path} is compressed per file ({info.get('compression_format')}): decompress it first")
        missing = [str(f) for f in files if not f.is_file()]
        if missing:
            raise BagError(f"{path}: files listed in metadata.yaml are missing: {missing}")
        return files
    files = sorted(path.glob("*.mcap"))
    if not files:
        raise BagError(f"{path} holds no .mcap file")
    return files


@dataclass(frozen=True)
class BagTopic:
    """A topic of a bag: its ``name``, message ``type_name`` (``sensor_msgs/msg/Imu``) and how
    many messages it holds (over all of the bag's files)."""

    name: str
    type_name: str
    message_count: int


def _reader(stream, file: Path):
    from mcap.reader import make_reader

    try:
        return make_reader(stream)
    except Exception as err:  # mcap raises its own exception classes and struct errors
        raise BagError(f"{file}: not a readable MCAP file ({type(err).__name__}: {err})") from err


def bag_topics(path: str | Path) -> dict[str, BagTopic]:
    """Topics of a bag with their types and message counts (from the files' summaries)."""
    out: dict[str, BagTopic] = {}
    for file in bag_files(path):
        with open(file, "rb") as stream:
            try:
                summary = _reader(stream, file).get_summary()
            except BagError:
                raise
            except Exception as err:
                raise BagError(f"{file}: corrupt or truncated MCAP summary ({type(err).__name__}: {err})") from err
            if summary is None:
                raise BagError(
                    f"{file} has no summary section: it is truncated (was the recording stopped abruptly? try ros2 "
                    "bag reindex)"
                )
            counts = summary.statistics.channel_message_counts if summary.statistics else {}
            for cid, channel in summary.channels.items():
                schema = summary.schemas.get(channel.schema_id)
                type_name = schema.name if schema else ""
                prev = out.get(channel.topic)
                if prev and prev.type_name != type_name:
                    raise BagError(f"{file}: topic {channel.topic} has type {type_name}, elsewhere {prev.type_name}")
                n = counts.get(cid, 0) + (prev.message_count if prev else 0)
                out[channel.topic] = BagTopic(channel.topic, type_name, n)
    return out


def check_topics(path: str | Path, wanted: dict[str, str]) -> dict[str, BagTopic]:
    """Check that each wanted topic is in the bag with the wanted type; BagError otherwise."""
    topics = bag_topics(path)
    for topic, type_name in wanted.items():
        found = topics.get(topic)
        if found is None:
            have = ", ".join(f"{t.name} ({t.type_name})" for t in topics.values()) or "none"
            raise BagError(f"{path}: topic {topic} ({type_name}) is not in the bag; it has: {have}")
        if found.type_name != type_name:
            raise BagError(f"{path}: topic {topic} has type {found.type_name}, expected {type_name}")
        if found.message_count == 0:
            raise BagError(f"{path}: topic {topic} has no messages")
    return topics


def read_raw(path: str | Path, topics: Iterable[str], ordered: bool = False) -> Iterator[tuple[str, int, bytes]]:
    """(topic, log time in ns, CDR bytes) of the messages on ``topics``, file by file in the
    order they were written (rosbag2 writes them as they arrive, so each topic is in order;
    sorting every message by log time costs more than all the decoding), or in log time
    order if ``ordered`` (for playing a bag back in time). Read by the ``mcap`` library's iterator."""
    wanted = list(topics)
    for file in bag_files(path):
        with open(file, "rb") as stream:
            yield from _iterated(_reader(stream, file), file, wanted, ordered)


def read_chunked(path: str | Path, topics: Iterable[str]) -> Iterator[tuple[str, int, memoryview]]:
    """The messages of :func:`read_raw` (not ``ordered``), in the same order, read chunk by
    chunk (:func:`read_batches`); the CDR bytes are views into the chunk's."""
    for batch in read_batches(path, topics):
        yield from batch


def read_batches(
    path: str | Path, topics: Iterable[str], size: int = 4096
) -> Iterator[Sequence[tuple[str, int, bytes]]]:
    """The messages of :func:`read_raw` (not ``ordered``), in the same order, in batches: one
    per chunk (:class:`.mcap_chunks.ChunkMessages`: a chunk read at once, its records found by
    offset, the CDR bytes views into it), or lists of ``size`` messages from the library's
    iterator for a file without chunk indexes."""
    wanted = list(topics)
    for file in bag_files(path):
        with open(file, "rb") as stream:
            reader = _reader(stream, file)
            try:
                summary = reader.get_summary()
            except Exception as err:
                raise BagError(f"{file}: corrupt or truncated MCAP summary ({type(err).__name__}: {err})") from err
            if summary is None or not summary.chunk_indexes:
                messages = _iterated(reader, file, wanted, False)
                while batch := list(islice(messages, size)):
                    yield batch
                continue
        yield from read_file_chunks(file, summary, wanted)


def _iterated(reader, file: Path, wanted: list[str], ordered: bool) -> Iterator[tuple[str, int, bytes]]:
    try:
        for _, channel, message in reader.iter_messages(topics=wanted, log_time_order=ordered):
            if channel.message_encoding != "cdr":
                raise BagError(f"{file}: topic {channel.topic} is encoded {channel.message_encoding!r}, expected cdr")
            yield channel.topic, message.log_time, message.data
    except BagError:
        raise
    except Exception as err:
        raise BagError(f"{file}: corrupt or truncated MCAP data ({type(err).__name__}: {err})") from err
