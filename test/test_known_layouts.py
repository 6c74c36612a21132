"""Single messages read straight from their bytes where a stream keeps its layout
(msg_adapters.known_layout, intake/known_layouts: the node's path) give the one-message
path's samples to the last bit, and leave to it every message it would reject or judge, or
of another layout."""

from pathlib import Path

import numpy as np
import pytest
from test_batch_decode import _one_message, _router, _same, damaged_joint_states

from cable_calibration.intake.known_layouts import KnownLayouts
from cable_calibration.intake.router import MessageRouter
from cable_calibration.io.settings import Settings
from cable_calibration.online.calibrator import Calibrator
from cable_calibration.io.bag_reader import read_batches
from msg_adapters.cdr import DECODERS
from msg_adapters.cdr_encode import imus_cdr, joint_states_cdr
from msg_adapters.known_layout import ImuTiltReader, JointStateReader

ROOT = Path(__file__).resolve().parents[1]
JOINTS = [f"cable_{i}" for i in range(1, 7)]


@pytest.mark.parametrize("robot", ["paper", "eight_cable"])
def test_the_bundled_bags_read_one_by_one_from_the_bytes_as_decoded(robot):
    router = _router(robot)
    readers = KnownLayouts(router)
    streams = {topic: indices for topic, (indices, _) in router.tilt_topics().items()}
    n = read = 0
    for batch in read_batches(ROOT / "bags" / f"{robot}_robot", router.topics()):
        for topic, _, data in batch:
            data = bytes(data)
            sample = readers.intake(topic)[0](data)
            if sample is not None and topic in streams:  # the tilts paired with their streams, as the router takes them
                tilts = sample[1] if len(streams[topic]) > 1 else [sample[1]]  # (one stream: its tilt alone)
                sample = (sample[0], list(zip(streams[topic], tilts)))
            n += 1
            if sample is not None:
                read += 1
                assert _same(_lengths_as_array(router, topic, sample), _one_message(router, topic, data))
    assert read >= n - 10  # all but each stream's first messages (its layout learnt from them)


@pytest.mark.parametrize("robot", ["paper", "eight_cable"])
def test_the_nodes_per_topic_path_takes_the_bundled_bags_as_the_one_message_path(robot):
    """Each topic's reader and router step as the node binds them (KnownLayouts.intake): the
    same rest poses, counts and stamp time as every message decoded and handled."""
    bound, handled = _router(robot), _router(robot)
    intakes = {topic: KnownLayouts(bound).intake(topic) for topic in bound.topics()}
    topics = handled.topics()
    got, want = [], []
    for batch in read_batches(ROOT / "bags" / f"{robot}_robot", topics):
        for topic, _, data in batch:
            data = bytes(data)
            read, take = intakes[topic]
            sample = read(data)
            got += bound.handle(topic, DECODERS[topics[topic]](data)) if sample is None else take(*sample)
            want += handled.handle(topic, DECODERS[topics[topic]](data))
    assert len(want) > 5 and [p.key for p in got] == [p.key for p in want]
    for a, b in zip(got, want):
        assert a.values.tobytes() == b.values.tobytes() and a.sigmas.tobytes() == b.sigmas.tobytes()
    assert bound.accepted == handled.accepted and bound.rejected == handled.rejected
    a, b = bound.calibrator, handled.calibrator
    assert a.extractor.summary() == b.extractor.summary() and a.now == b.now and a.due() == b.due()


def test_a_dual_axis_topic_is_taken_by_the_nodes_path_as_by_the_one_message_path():
    """Both inclinometers on one Imu topic (a dual-axis device, axes x and y): its reader gives
    both tilts and the router's step takes them together (take_values), with the poses, counts
    and stamp time of every message decoded and handled."""
    settings = Settings.from_file(ROOT / "config" / "paper_robot.yaml")
    one = settings.values["topics.inclinometer_1"]
    dual = Settings({**settings.values, "topics.inclinometer_2": one, "topics.inclinometer_2_axis": "y"})
    bound, handled = (MessageRouter(Calibrator(dual.calibrator_config()), dual) for _ in range(2))
    topic = next(t for t in bound.topics() if t != bound.length_topic)
    assert list(bound.topics()) == [bound.length_topic, topic] and bound.tilt_topics()[topic][0] == [0, 1]
    intakes = {t: KnownLayouts(bound).intake(t) for t in bound.topics()}
    got, want, read = [], [], 0
    for batch in read_batches(ROOT / "bags" / "paper_robot", bound.topics()):
        for name, _, data in batch:
            data = bytes(data)
            sample = intakes[name][0](data)
            decoded = DECODERS[bound.topics()[name]](data)
            got += bound.handle(name, decoded) if sample is None else intakes[name][1](*sample)
            want += handled.handle(name, DECODERS[bound.topics()[name]](data))
            read += sample is not None and name == topic
    assert read > 1000 and len(want) > 5 and [p.key for p in got] == [p.key for p in want]
    assert all(a.values.tobytes() == b.values.tobytes() for a, b in zip(got, want))
    assert bound.accepted == handled.accepted and bound.rejected == handled.rejected
    assert bound.calibrator.extractor.summary() == handled.calibrator.extractor.summary()


def _lengths_as_array(router, topic, sample):
    """A read sample with its cable lengths (Python floats, as the reader gives them) as the
    one-message path's array (float64: the same numbers)."""
    if topic != router.length_topic:
        return sample
    stamp, lengths, efforts = sample
    assert type(lengths) is tuple and all(type(x) is float for x in lengths)
    return stamp, np.array(lengths), efforts


def _lengths_of(reader, datas):
    got = [reader.read(bytes(d)) for d in datas]
    return [g is not None for g in got], got


def test_joint_states_to_judge_or_of_another_layout_are_left_to_the_one_message_path():
    rng = np.random.default_rng(0)
    stamps = 100.0 + 0.01 * np.arange(9)
    js = damaged_joint_states(rng, JOINTS, stamps, 2)
    reader = JointStateReader(JOINTS, False)
    read, got = _lengths_of(reader, js)
    # the first teaches the layout; after a message of another layout the next teaches it again
    assert read == [False, True, False, False, False, False, False, False, True]
    assert abs(got[1][0] - stamps[1]) < 1e-9 and got[1][2] is None


def test_tensions_are_read_as_the_adapter_reads_them():
    rng = np.random.default_rng(1)
    stamps = 50.0 + 0.01 * np.arange(4)
    lengths, efforts = 0.9 + rng.normal(0, 0.01, (4, 6)), 100.0 + rng.normal(0, 1.0, (4, 6))
    js = [bytearray(d) for d in joint_states_cdr(lengths, JOINTS[::-1], stamps, efforts=efforts)]
    js[3][-8:] = np.float64(np.inf).tobytes()  # the last effort: tensions not measured, lengths kept
    read, got = _lengths_of(JointStateReader(JOINTS, True), js)
    assert read == [False, True, True, True]
    assert np.array(got[1][1]).tobytes() == lengths[1][::-1].tobytes()
    assert got[1][2].tobytes() == efforts[1][::-1].tobytes()
    assert got[3][2] is None


def test_imus_to_judge_or_of_another_layout_are_left_to_the_one_message_path():
    turns = np.array([np.eye(3)] * 6)
    stamps = 100.0 + 0.01 * np.arange(6)
    imu = [bytearray(d) for d in imus_cdr(turns, stamps, "imu")]
    imu[2][-37 * 8 : -36 * 8] = np.float64(1.5).tobytes()  # quaternion x: off norm
    imu[3] = bytearray(imus_cdr(turns[:1], stamps[:1], "another_frame")[0])
    reader = ImuTiltReader(["x", "y"])
    got = [reader.read(bytes(d)) for d in imu]
    assert [g is not None for g in got] == [False, True, False, False, False, True]
    assert abs(got[1][0] - stamps[1]) < 1e-9 and got[1][1] == [0.0, 0.0]
    one = ImuTiltReader(["y"], one=True)  # one axis: its tilt alone, the same message left to that path
    assert [one.read(bytes(d)) for d in imu][1:3] == [(got[1][0], 0.0), None]
    with pytest.raises(ValueError, match="one axis"):
        ImuTiltReader(["x", "y"], one=True)


def test_finite_lengths_whose_sum_overflows_are_left_to_the_one_message_path():
    # The reader tests the lengths' sum for finiteness: finite lengths that overflow it are
    # not rejected, only left to the one-message path, which takes them.
    stamps = 10.0 + 0.01 * np.arange(3)
    lengths = np.full((3, 6), 0.9)
    lengths[2, :2] = 1e308
    js = joint_states_cdr(lengths, JOINTS, stamps)
    read, got = _lengths_of(JointStateReader(JOINTS, False), js)
    assert read == [False, True, False]
    router = _router("paper")
    assert _one_message(router, router.length_topic, js[2])[1].tobytes() == lengths[2].tobytes()
