"""rosbag2 bags with MCAP storage: writing what ``ros2 bag info/play`` accept, and reading.

Layout written (what rosbag2's MCAP plugin writes): header profile ``ros2``; one schema per
type, encoding ``ros2msg``, data = the ``.msg`` definition followed, per dependency, by a
line of 80 ``=``, ``MSG: pkg/Type`` and its definition; channels with message encoding
``cdr`` and metadata ``offered_qos_profiles`` (YAML) and ``topic_type_hash``; a metadata
record ``rosbag2``; Statistics and summary. A bag is a folder ``name/`` holding
``name_0.mcap`` and ``metadata.yaml`` (rosbag2_bagfile_information, version 9).

Messages are serialized with rclpy (the reference CDR) and decoded with the fast decoders of
:mod:`msg_adapters.cdr`. This is an edge module: the engine never imports it.
"""
from __future__ import annotations

import json
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Iterator

import yaml

from ..errors import BagError

SEPARATOR = "=" * 80
PRIMITIVES = {
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
    "int32", "uint32", "int64", "uint64", "string", "wstring",
}  # fmt: skip
INFINITE = {"sec": 9223372036, "nsec": 854775807}  # rmw's infinite duration, as rosbag2 writes it
QOS_RELIABLE = [
    {
        "history": "keep_last",
        "depth": 10,
        "reliability": "reliable",
        "durability": "volatile",
        "deadline": INFINITE,
        "lifespan": INFINITE,
        "liveliness": "automatic",
        "liveliness_lease_duration": INFINITE,
        "avoid_ros_namespace_conventions": False,
    }
]


def _share_dirs() -> list[Path]:
    dirs = [Path(p) / "share" for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    dirs.append(Path(sys.prefix) / "share")
    return dirs


def _interface_file(type_name: str, suffix: str) -> Path:
    """The installed interface file of ``pkg/msg/Type`` (``.msg`` or ``.json``)."""
    pkg, kind, name = _split_type(type_name)
    for share in _share_dirs():
        path = share / pkg / kind / f"{name}{suffix}"
        if path.is_file():
            return path
    raise BagError(f"no {suffix} file for {type_name} under the share/ folders of AMENT_PREFIX_PATH or {sys.prefix}")


def _split_type(type_name: str) -> tuple[str, str, str]:
    parts = type_name.split("/")
    if len(parts) == 2:
        return parts[0], "msg", parts[1]
    if len(parts) == 3:
        return parts[0], parts[1], parts[2]
    raise BagError(f"not a ROS type name: {type_name!r} (expected pkg/msg/Type)")


def _field_types(text: str, package: str) -> list[str]:
    """Non-primitive field types (``pkg/msg/Type``) used by a .msg definition. Constants
    (``TYPE NAME=value``) are always of primitive types, so they drop out too."""
    out = []
    for line in text.splitlines():
        tokens = line.split("#", 1)[0].split()
        if len(tokens) < 2:
            continue
        base = tokens[0].split("[", 1)[0].split("<=", 1)[0]
        if base in PRIMITIVES:
            continue
        pkg, _, name = base.rpartition("/")
        out.append(f"{pkg or package}/msg/{name}")
    return out


def message_definition(type_name: str) -> str:
    """The ``ros2msg`` schema text of a type: its definition, then each dependency's."""
    pkg, _, _ = _split_type(type_name)
    main = _interface_file(type_name, ".msg").read_text()
    seen: list[str] = []
    queue = _field_types(main, pkg)
    while queue:
        dep = queue.pop(0)
        if dep in seen:
            continue
        seen.append(dep)
        queue.extend(_field_types(_interface_file(dep, ".msg").read_text(), _split_type(dep)[0]))
    parts = [main.rstrip("\n")]
    for dep in seen:
        dpkg, _, dname = _split_type(dep)
        parts.append(f"{SEPARATOR}\nMSG: {dpkg}/{dname}\n{_interface_file(dep, '.msg').read_text().rstrip()}")
    return "\n".join(parts) + "\n"


def type_hash(type_name: str) -> str:
    """The RIHS01 type hash rosidl generated for a type."""
    data = json.loads(_interface_file(type_name, ".json").read_text())
    for entry in data.get("type_hashes", []):
        if entry.get("type_name") == type_name:
            return entry["hash_string"]
    raise BagError(f"no type hash for {type_name} in its .json description")


def message_class(type_name: str):
    """The rclpy message class of ``pkg/msg/Type``."""
    import importlib

    pkg, kind, name = _split_type(type_name)
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


@dataclass
class _Topic:
    channel_id: int
    type_name: str
    count: int = 0
    sequence: int = 0


class BagWriter:
    """Writes a rosbag2 folder ``path/`` (``path.name_0.mcap`` and ``metadata.yaml``).

    Use as a context manager; ``write(topic, msg, log_time_ns)`` serializes an rclpy message.
    """

    def __init__(self, path: str | Path):
        from mcap.writer import CompressionType, Writer

        self.path = Path(path)
        if self.path.exists():
            raise BagError(f"{self.path} exists already: rosbag2 does not overwrite bags either")
        self.path.mkdir(parents=True)
        self.file_name = f"{self.path.name}_0.mcap"
        self._stream = open(self.path / self.file_name, "wb")
        self._writer = Writer(self._stream, compression=CompressionType.ZSTD)
        self._writer.start(profile="ros2", library="cable_calibration")
        self._schemas: dict[str, int] = {}
        self._topics: dict[str, _Topic] = {}
        self._start: int | None = None
        self._end = 0
        self._closed = False

    def add_topic(self, topic: str, type_name: str, qos: list[dict] | None = None) -> None:
        if topic in self._topics:
            raise BagError(f"topic {topic} is in the bag already")
        if type_name not in self._schemas:
            self._schemas[type_name] = self._writer.register_schema(
                name=type_name, encoding="ros2msg", data=message_definition(type_name).encode()
            )
        qos_text = yaml.safe_dump(qos or QOS_RELIABLE, sort_keys=False)
        channel = self._writer.register_channel(
            topic=topic,
            message_encoding="cdr",
            schema_id=self._schemas[type_name],
            metadata={"offered_qos_profiles": qos_text, "topic_type_hash": type_hash(type_name)},
        )
        self._topics[topic] = _Topic(channel, type_name)

    def write(self, topic: str, msg, log_time_ns: int) -> None:
        """Serialize an rclpy message (cut to its real CDR length, see
        :func:`msg_adapters.cdr.cdr_size`) and write it."""
        from rclpy.serialization import serialize_message

        from msg_adapters.cdr import DECODERS, cdr_size

        data = serialize_message(msg)
        type_name = self._topics[topic].type_name if topic in self._topics else ""
        if type_name in DECODERS:
            data = data[: cdr_size(data, type_name)]
        self.write_serialized(topic, data, log_time_ns)

    def write_serialized(self, topic: str, data: bytes, log_time_ns: int) -> None:
        entry = self._topics.get(topic)
        if entry is None:
            raise BagError(f"topic {topic} was not added to the bag")
        self._writer.add_message(entry.channel_id, log_time=log_time_ns, data=data, publish_time=log_time_ns, sequence=entry.sequence)
        entry.sequence += 1
        entry.count += 1
        self._start = log_time_ns if self._start is None else min(self._start, log_time_ns)
        self._end = max(self._end, log_time_ns)

    def _metadata(self) -> dict:
        start = self._start or 0
        duration = max(0, self._end - start)
        count = sum(t.count for t in self._topics.values())
        return {
            "version": 9,
            "storage_identifier": "mcap",
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": count,
            "topics_with_message_count": [
                {
                    "topic_metadata": {
                        "name": name,
                        "type": t.type_name,
                        "serialization_format": "cdr",
                        "offered_qos_profiles": QOS_RELIABLE,
                        "type_description_hash": type_hash(t.type_name),
                    },
                    "message_count": t.count,
                }
                for name, t in self._topics.items()
            ],
            "compression_format": "",
            "compression_mode": "",
            "relative_file_paths": [self.file_name],
            "files": [
                {
                    "path": self.file_name,
                    "starting_time": {"nanoseconds_since_epoch": start},
                    "duration": {"nanoseconds": duration},
                    "message_count": count,
                }
            ],
            "custom_data": {},
            "ros_distro": "jazzy",
        }

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        info = self._metadata()
        self._writer.add_metadata("rosbag2", {"serialized_metadata": yaml.safe_dump(info, sort_keys=False), "ROS_DISTRO": "jazzy"})
        self._writer.finish()
        self._stream.close()
        (self.path / "metadata.yaml").write_text(yaml.safe_dump({"rosbag2_bagfile_information": info}, sort_keys=False))

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# --- reading --------------------------------------------------------------------------------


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
                raise BagError(f"{file} has no summary section: it is truncated (was the recording stopped abruptly? try ros2 bag reindex)")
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
    order if ``ordered`` (for playing a bag back in time)."""
    wanted = list(topics)
    for file in bag_files(path):
        with open(file, "rb") as stream:
            reader = _reader(stream, file)
            try:
                for _, channel, message in reader.iter_messages(topics=wanted, log_time_order=ordered):
                    if channel.message_encoding != "cdr":
                        raise BagError(f"{file}: topic {channel.topic} is encoded {channel.message_encoding!r}, expected cdr")
                    yield channel.topic, message.log_time, message.data
            except BagError:
                raise
            except Exception as err:
                raise BagError(f"{file}: corrupt or truncated MCAP data ({type(err).__name__}: {err})") from err
