"""Writing rosbag2 bags with MCAP storage that ``ros2 bag info/play`` accept, without rclpy.

Layout written (what rosbag2's MCAP plugin writes): header profile ``ros2``; one schema per
type, encoding ``ros2msg`` (see :func:`.interfaces.message_definition`); channels with
message encoding ``cdr`` and metadata ``offered_qos_profiles`` (YAML) and ``topic_type_hash``;
a metadata record ``rosbag2``; Statistics and summary. A bag is a folder ``name/`` holding
``name_0.mcap`` and ``metadata.yaml`` (rosbag2_bagfile_information, version 9).

Messages are the classes of the ``rosbags`` typestore (:attr:`BagWriter.types`), serialized
by it to CDR: the bytes rclpy writes, with the alignment padding zeroed where rclpy leaves
whatever was in its buffer, and without the bytes rclpy leaves past the message's end
(test/test_bag.py compares them).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import yaml

from ..errors import BagError
from .interfaces import message_definition, type_hash, typestore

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


@dataclass
class _Topic:
    channel_id: int
    type_name: str
    count: int = 0
    sequence: int = 0


class BagWriter:
    """Writes a rosbag2 folder ``path/`` (``path.name_0.mcap`` and ``metadata.yaml``).

    Use as a context manager: ``add_topic(topic, type_name)``, then
    ``write(topic, msg, log_time_ns)`` with messages built from :attr:`types` (e.g.
    ``msg_adapters.lengths_to_joint_state(..., types=bag.types)``), or
    ``write_serialized(topic, cdr_bytes, log_time_ns)``.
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
        self._typestore = typestore()
        self._schemas: dict[str, int] = {}
        self._topics: dict[str, _Topic] = {}
        self._start: int | None = None
        self._end = 0
        self._closed = False

    @property
    def types(self) -> dict:
        """Message classes by type name (``'sensor_msgs/msg/Imu'``): what :meth:`write` takes."""
        return self._typestore.types

    def add_topic(self, topic: str, type_name: str, qos: list[dict] | None = None) -> None:
        if topic in self._topics:
            raise BagError(f"topic {topic} is in the bag already")
        if type_name not in self._typestore.types:
            raise BagError(f"{type_name} is not a ROS 2 Jazzy message type known to rosbags' typestore")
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
        """Serialize ``msg`` (a message of :attr:`types`) to CDR and write it at ``log_time_ns``
        (nanoseconds since the epoch, or of simulated time)."""
        self.write_serialized(topic, self.serialize(topic, msg), log_time_ns)

    def serialize(self, topic: str, msg) -> bytes:
        """The CDR bytes (encapsulation header included) :meth:`write` writes for ``msg`` on
        ``topic``."""
        entry = self._topics.get(topic)
        if entry is None:
            raise BagError(f"topic {topic} was not added to the bag")
        try:
            data = self._typestore.serialize_cdr(msg, entry.type_name)
        except (AttributeError, TypeError, ValueError) as err:
            raise BagError(
                f"topic {topic}: cannot serialize a {type(msg).__module__}.{type(msg).__name__} as {entry.type_name} "
                f"(write takes messages of BagWriter.types, numpy arrays for array fields): {err}"
            ) from err
        return bytes(data)

    def write_serialized(self, topic: str, data: bytes, log_time_ns: int) -> None:
        """Write a message already serialized to CDR (encapsulation header included). The
        bytes are written as given, unchecked: any bytes, such as the corrupt or truncated
        messages a simulated bag carries to test readers, go on the topic's channel."""
        entry = self._topics.get(topic)
        if entry is None:
            raise BagError(f"topic {topic} was not added to the bag")
        self._writer.add_message(
            entry.channel_id, log_time=log_time_ns, data=data, publish_time=log_time_ns, sequence=entry.sequence
        )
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
        self._writer.add_metadata(
            "rosbag2", {"serialized_metadata": yaml.safe_dump(info, sort_keys=False), "ROS_DISTRO": "jazzy"}
        )
        self._writer.finish()
        self._stream.close()
        (self.path / "metadata.yaml").write_text(yaml.safe_dump({"rosbag2_bagfile_information": info}, sort_keys=False))

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
