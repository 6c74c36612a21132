import subprocess
import sys

import numpy as np
import pytest
import yaml
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore

from cable_calibration.errors import BagError
from cable_calibration.io.bag_reader import bag_files, bag_topics, check_topics, read_raw
from cable_calibration.io.bag_writer import BagWriter
from cable_calibration.io.interfaces import message_definition, type_hash, typestore
from cable_calibration.io.resources import share_path
from cable_calibration.model.rotations import from_euler_zyx
from msg_adapters import imu_tilt, joint_state_lengths, lengths_to_joint_state, tilt_state_to_imu
from msg_adapters.cdr import decode_imu, decode_joint_state

JOINTS = [f"cable_{i}" for i in range(1, 7)]
JS, IMU = "sensor_msgs/msg/JointState", "sensor_msgs/msg/Imu"


def _write(path, n=50, seed=0):
    rng = np.random.default_rng(seed)
    sent = []
    with BagWriter(path) as bag:
        bag.add_topic("/joint_states", JS)
        bag.add_topic("/inclinometer_1/imu", IMU)
        for i in range(n):
            t = 100.0 + 0.01 * i
            lengths = 0.9 + rng.normal(0, 0.01, 6)
            bag.write("/joint_states", lengths_to_joint_state(lengths, JOINTS, t, types=bag.types), int(t * 1e9))
            rot = from_euler_zyx(*rng.uniform(-0.3, 0.3, 3))
            bag.write(
                "/inclinometer_1/imu", tilt_state_to_imu(rot, t + 0.003, "imu", types=bag.types), int((t + 0.003) * 1e9)
            )
            sent.append((lengths, float(np.arcsin(rot[2, 0])), t))
    return sent


def test_round_trip_through_the_independent_reader(tmp_path):
    path = tmp_path / "rec"
    sent = _write(path)
    typestore = get_typestore(Stores.ROS2_JAZZY)
    got_js, got_imu = [], []
    with Reader(path) as reader:
        assert {c.topic: c.msgtype for c in reader.connections} == {"/joint_states": JS, "/inclinometer_1/imu": IMU}
        for conn, stamp, raw in reader.messages():
            msg = typestore.deserialize_cdr(raw, conn.msgtype)
            (got_js if conn.msgtype == JS else got_imu).append((stamp, msg))
    assert len(got_js) == len(got_imu) == len(sent)
    for (lengths, tilt, t), (stamp_js, js), (_, imu) in zip(sent, got_js, got_imu):
        assert stamp_js == int(t * 1e9)
        assert np.array_equal(joint_state_lengths(js, JOINTS), lengths)
        assert imu_tilt(imu, "x") == pytest.approx(tilt, abs=1e-12)
        assert js.header.stamp.sec == int(t)
    # Our own reader and decoders give the same messages.
    ours = list(read_raw(path, ["/joint_states", "/inclinometer_1/imu"]))
    js_ours = [decode_joint_state(d) for topic, _, d in ours if topic == "/joint_states"]
    assert all(np.array_equal(joint_state_lengths(m, JOINTS), s[0]) for m, s in zip(js_ours, sent))
    imu_ours = [decode_imu(d) for topic, _, d in ours if topic != "/joint_states"]
    assert all(imu_tilt(m) == pytest.approx(s[1], abs=1e-12) for m, s in zip(imu_ours, sent))


def test_rosbag2_layout(tmp_path):
    path = tmp_path / "rec"
    _write(path, n=5)
    assert (path / "rec_0.mcap").is_file()
    info = yaml.safe_load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["version"] == 9 and info["storage_identifier"] == "mcap" and info["message_count"] == 10
    assert info["relative_file_paths"] == ["rec_0.mcap"]
    topics = {t["topic_metadata"]["name"]: t for t in info["topics_with_message_count"]}
    assert topics["/joint_states"]["message_count"] == 5
    assert topics["/joint_states"]["topic_metadata"]["type_description_hash"].startswith("RIHS01_")
    from mcap.reader import make_reader

    with open(path / "rec_0.mcap", "rb") as f:
        reader = make_reader(f)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        assert summary.statistics.message_count == 10
        for channel in summary.channels.values():
            assert channel.message_encoding == "cdr"
            assert "offered_qos_profiles" in channel.metadata and channel.metadata["topic_type_hash"].startswith(
                "RIHS01_"
            )
            qos = yaml.safe_load(channel.metadata["offered_qos_profiles"])
            assert qos[0]["reliability"] == "reliable"
        schemas = {s.name: s for s in summary.schemas.values()}
        assert schemas[IMU].encoding == "ros2msg"
        assert "MSG: geometry_msgs/Quaternion" in schemas[IMU].data.decode()
        assert any(m.name == "rosbag2" for m in reader.iter_metadata())


def test_message_definition_lists_each_dependency_once():
    text = message_definition(IMU)
    assert text.count("MSG: std_msgs/Header") == 1 and text.count("MSG: builtin_interfaces/Time") == 1
    assert text.count("MSG: geometry_msgs/Vector3") == 1
    assert text.count("=" * 80) == 4  # Header, Time, Quaternion, Vector3
    assert text.startswith(share_path("msg/Imu.msg", "sensor_msgs").read_text().rstrip("\n") + "\n" + "=" * 80)
    assert "float64 w 1" in text  # the default value rosbag2 keeps (rosbags' generate_msgdef drops it)
    with pytest.raises(BagError):
        message_definition("sensor_msgs/msg/NoSuchType")
    with pytest.raises(BagError):
        type_hash("sensor_msgs/msg/NoSuchType")


def _fields(text):
    """Per type of a ros2msg schema, its (type, name) fields: comments, defaults, constants out."""
    blocks = text.split("=" * 80 + "\n")
    out = {}
    for k, block in enumerate(blocks):
        lines = block.splitlines()
        name = "main" if k == 0 else lines.pop(0).removeprefix("MSG: ")
        tokens = [line.split("#", 1)[0].split() for line in lines]
        out[name] = [tuple(t[:2]) for t in tokens if len(t) >= 2 and "=" not in t[1]]
    return out


@pytest.mark.parametrize("type_name", [JS, IMU])
def test_definition_and_hash_agree_with_rosbags(type_name):
    """Our schema text (rosbag2's: the .msg files as installed) has the fields of rosbags'
    generated one, and the type hash rosidl wrote is the one rosbags computes."""
    ours = message_definition(type_name)
    theirs = typestore().generate_msgdef(type_name, ros_version=2)[0]
    assert ours != theirs  # comments and defaults: why we keep writing ours
    assert _fields(ours) == _fields(theirs) and len(_fields(ours)) >= 3
    assert type_hash(type_name) == typestore().hash_rihs01(type_name)
    assert type_hash(type_name).startswith("RIHS01_") and len(type_hash(type_name)) == len("RIHS01_") + 64


def _rclpy_messages(rng):
    """Pairs (rclpy message, the same message of rosbags' classes) of both types."""
    types = typestore().types
    for k in range(6):
        frame = "f" * k
        names = [f"cable_{i}" * (1 + k % 3) for i in range(k)]
        lengths = rng.normal(size=k)
        t = float(rng.uniform(0, 2e9))
        yield (
            lengths_to_joint_state(lengths, names, t, frame),
            lengths_to_joint_state(lengths, names, t, frame, types=types),
        )
        rot = from_euler_zyx(*rng.uniform(-1, 1, 3))
        kw = dict(specific_force=float(rng.uniform(9, 10)), orientation_variance=float(rng.uniform(0, 1e-4)))
        yield tilt_state_to_imu(rot, t, frame, **kw), tilt_state_to_imu(rot, t, frame, types=types, **kw)


def test_serialized_bytes_are_rclpys(rng):
    """rosbags' CDR is rclpy's byte for byte but for the alignment padding, which rclpy leaves
    as it found it in its buffer and rosbags zeroes, and for the bytes rclpy leaves past the
    end of the message (which rosbag2's own writer does not store)."""
    serialization = pytest.importorskip("rclpy.serialization")
    for msg, same in _rclpy_messages(rng):
        type_name = JS if type(msg).__name__ == "JointState" else IMU
        ours = bytes(typestore().serialize_cdr(same, type_name))
        theirs = serialization.serialize_message(msg)
        assert len(ours) <= len(theirs) < len(ours) + 9
        differ = [i for i in range(len(ours)) if ours[i] != theirs[i]]
        assert all(ours[i] == 0 for i in differ)
        # every data byte is the same: rclpy reads both to the message it serialized
        assert serialization.deserialize_message(ours, type(msg)) == msg
        assert serialization.deserialize_message(theirs[: len(ours)], type(msg)) == msg


def test_writer_refuses_rclpy_messages_and_unknown_types(tmp_path):
    pytest.importorskip("sensor_msgs.msg")
    with BagWriter(tmp_path / "rec") as bag:
        bag.add_topic("/joint_states", JS)
        with pytest.raises(BagError, match="write takes messages of BagWriter.types"):
            bag.write("/joint_states", lengths_to_joint_state([1.0], ["j"], 0.0), 0)
        with pytest.raises(BagError, match="not a ROS 2 Jazzy message type"):
            bag.add_topic("/x", "sensor_msgs/msg/NoSuchType")
        with pytest.raises(BagError, match="was not added"):
            bag.write("/y", None, 0)


def test_topics_and_checks(tmp_path):
    path = tmp_path / "rec"
    _write(path, n=3)
    topics = bag_topics(path)
    assert topics["/joint_states"].message_count == 3
    assert bag_topics(path / "rec_0.mcap") == topics  # the file alone reads the same
    check_topics(path, {"/joint_states": JS})
    with pytest.raises(BagError, match=r"/inclinometer_2/imu .* is not in the bag"):
        check_topics(path, {"/inclinometer_2/imu": IMU})
    with pytest.raises(BagError, match="has type sensor_msgs/msg/Imu, expected sensor_msgs/msg/JointState"):
        check_topics(path, {"/inclinometer_1/imu": JS})


def test_bad_bags(tmp_path):
    with pytest.raises(BagError, match="no bag at"):
        bag_files(tmp_path / "absent")
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(BagError, match="holds no .mcap"):
        bag_files(empty)
    path = tmp_path / "rec"
    _write(path, n=200)
    data = (path / "rec_0.mcap").read_bytes()
    truncated = tmp_path / "truncated.mcap"
    truncated.write_bytes(data[: len(data) // 2])
    with pytest.raises(BagError, match="truncated.mcap"):
        bag_topics(truncated)
    with pytest.raises(BagError, match="truncated.mcap"):
        list(read_raw(truncated, ["/joint_states"]))
    garbage = tmp_path / "garbage.mcap"
    garbage.write_bytes(b"not an mcap file at all" * 10)
    with pytest.raises(BagError, match="garbage.mcap"):
        bag_topics(garbage)
    sqlite = tmp_path / "sqlite"
    sqlite.mkdir()
    (sqlite / "metadata.yaml").write_text(
        "rosbag2_bagfile_information: {version: 5, storage_identifier: sqlite3, relative_file_paths: [a.db3]}\n"
    )
    with pytest.raises(BagError, match="only MCAP"):
        bag_files(sqlite)
    (path / "metadata.yaml").write_text(
        "rosbag2_bagfile_information: {relative_file_paths: [x.mcap], storage_identifier: mcap}\n"
    )
    with pytest.raises(BagError, match="missing"):
        bag_files(path)
    with pytest.raises(BagError, match="exists already"):
        BagWriter(path)


def test_writing_and_reading_a_bag_loads_no_rclpy(tmp_path):
    """The static contract (.importlinter, io imports no rclpy) checked at run time: a bag
    written with the builders and read back, in a fresh interpreter, imports no ROS package."""
    code = f"""
import sys
import subprocess
import sys

import numpy as np
from cable_calibration.io.bag_writer import BagWriter
from cable_calibration.io.bag_reader import read_raw
from msg_adapters import joint_state_lengths, lengths_to_joint_state, tilt_state_to_imu
from msg_adapters.cdr import decode_joint_state
with BagWriter({str(tmp_path / "rec")!r}) as bag:
    bag.add_topic("/js", "{JS}")
    bag.add_topic("/imu", "{IMU}")
    bag.write("/js", lengths_to_joint_state(np.ones(6), {JOINTS!r}, 1.0, types=bag.types), 10**9)
    bag.write("/imu", tilt_state_to_imu(np.eye(3), 1.0, "imu", types=bag.types), 10**9)
(_, _, data), = read_raw({str(tmp_path / "rec")!r}, ["/js"])
assert joint_state_lengths(decode_joint_state(data), {JOINTS!r}).tolist() == [1.0] * 6
ros = {{"rclpy", "sensor_msgs", "std_msgs", "geometry_msgs", "builtin_interfaces"}}
print(sorted({{m.split(".")[0] for m in sys.modules}} & ros))
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"
