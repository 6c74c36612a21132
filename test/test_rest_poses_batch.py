"""The dwell extractor's batch entry point (``quiet_lengths`` / ``take_quiet_lengths``: cable
lengths as arrays, the spans that only extend a dwell taken at once) gives the one-by-one
path's rest poses to the last bit, at the same samples, with the same counts: on the bundled
recordings and on the edge cases (a dwell split across batches, stamps going backwards, a
repeated stamp, NaN, a gap, spikes, the sample cap, a batch of one)."""

from dataclasses import fields
from pathlib import Path

import numpy as np
import pytest
from helpers import sensor_set

from cable_calibration.intake.batch_decode import BatchDecoder
from cable_calibration.intake.router import MessageRouter
from cable_calibration.io.bag_reader import read_batches
from cable_calibration.io.settings import Settings
from cable_calibration.online.calibrator import Calibrator
from cable_calibration.online.rest_poses import RestPoseExtractor, RestSettings

ROOT = Path(__file__).resolve().parents[1]
SENSORS = sensor_set(cable_noise=1e-5, tilt_noise=2e-5)
BASE = np.array([0.90, 0.91, 0.92, 0.93, 0.94, 0.95])


def _one_by_one(extractor: RestPoseExtractor, events: list[tuple]) -> list[tuple]:
    """(event index, pose) of every pose, the samples fed one at a time. Events: ("l", stamp,
    lengths, efforts) or ("s", stamp, [(stream, value)])."""
    out = []
    for i, event in enumerate(events):
        if event[0] == "l":
            out += [(i, p) for p in extractor.add_lengths(*event[1:])]
        else:
            out += [(i, p) for k, value in event[2] for p in extractor.add_sample(k, event[1], value)]
    return out + [(len(events), p) for p in extractor.flush()]


def _batched(extractor: RestPoseExtractor, events: list[tuple], size: int) -> tuple[list[tuple], int]:
    """As :func:`_one_by_one`, the events in batches of ``size`` as replay takes a chunk: at a
    cable sample not taken yet, the quiet ones from it on in the batch are taken at once, the
    others one by one; also how many were taken at once."""
    out, quiet = [], 0
    for start in range(0, len(events), size):
        part = events[start : start + size]
        cables = [e for e in part if e[0] == "l"]
        stamps = np.array([e[1] for e in cables])
        lengths = np.array([e[2] for e in cables]).reshape(len(cables), extractor.n_cables)
        efforts = [e[3] for e in cables]
        j = taken = 0
        for i, event in enumerate(part, start):
            if event[0] == "l":
                j += 1
                if j <= taken:
                    continue
                n = extractor.quiet_lengths(stamps[j - 1 :], lengths[j - 1 :])
                if n:
                    extractor.take_quiet_lengths(
                        stamps[j - 1 : j - 1 + n], lengths[j - 1 : j - 1 + n], efforts[j - 1 : j - 1 + n]
                    )
                    taken, quiet = j - 1 + n, quiet + n
                    continue
                out += [(i, p) for p in extractor.add_lengths(*event[1:])]
            else:
                out += [(i, p) for k, value in event[2] for p in extractor.add_sample(k, event[1], value)]
    return out + [(len(events), p) for p in extractor.flush()], quiet


def _bits(value):
    if isinstance(value, np.ndarray):
        return value.dtype.str, value.shape, value.tobytes()
    return value if value is None or isinstance(value, int) else float(value).hex()


def _assert_same(events: list[tuple], make, sizes=(1, 7, 64, 100_000)) -> list[int]:
    """The batched path's poses, counts and stamps equal the one-by-one path's for each batch
    size; how many samples each size took at once."""
    reference = make()
    expected = _one_by_one(reference, events)
    taken = []
    for size in sizes:
        extractor = make()
        got, quiet = _batched(extractor, events, size)
        assert [i for i, _ in got] == [i for i, _ in expected], f"batch size {size}"
        for (_, a), (_, b) in zip(got, expected):
            for f in fields(a):
                assert _bits(getattr(a, f.name)) == _bits(getattr(b, f.name)), (size, f.name)
        assert extractor.summary() == reference.summary()
        assert (extractor.stamp, extractor.stream_stamps) == (reference.stamp, reference.stream_stamps)
        taken.append(quiet)
    return taken


def _bag_events(robot: str) -> tuple[list[tuple], MessageRouter]:
    settings = Settings.from_file(ROOT / "config" / f"{robot}_robot.yaml")
    router = MessageRouter(Calibrator(settings.calibrator_config()), settings)
    decoder = BatchDecoder(router)
    events = []
    for batch in read_batches(ROOT / "bags" / f"{robot}_robot", router.topics()):
        for (topic, _, _), sample in zip(batch, decoder.samples(batch)):
            events.append(("l", *sample) if topic == router.length_topic else ("s", *sample))
    return events, router


@pytest.mark.parametrize("robot", ["paper", "eight_cable"])
def test_the_bundled_recordings_give_the_same_poses_in_batches(robot):
    events, router = _bag_events(robot)
    cal = router.calibrator
    taken = _assert_same(events, lambda: RestPoseExtractor(cal.config.rest, cal.sensors), sizes=(13, 4000))
    cables = sum(e[0] == "l" for e in events)
    assert min(taken) > 0.3 * cables  # the dwells' samples mostly go at once, or this test proves little


def _stream(rng, segments, rate=100.0, tilt_rate=80.0, efforts=False) -> list[tuple]:
    """Events of dwells and moves: segments (duration s, lengths or None for a move)."""
    events, t = [], 0.0
    for duration, lengths in segments:
        for i in range(int(duration * rate)):
            ts = t + i / rate
            q = BASE + 0.05 * np.sin(ts) if lengths is None else lengths + rng.normal(0, 1e-5, 6)
            events.append(("l", ts, q, 100.0 + rng.normal(0, 0.5, 6) if efforts else None))
        for k in range(2):
            for i in range(int(duration * tilt_rate)):
                ts = t + (i + 0.3 + 0.2 * k) / tilt_rate
                tilt = (0.1 * (k + 1) if lengths is not None else 0.1 * np.sin(ts)) + rng.normal(0, 2e-5)
                events.append(("s", ts, [(k, tilt)]))
        t += duration
    return sorted(events, key=lambda e: e[1])


SEGMENTS = [(1.0, None), (2.5, BASE), (1.0, None), (3.0, BASE + 0.01), (0.5, None)]


def _cable_rows(events):
    return [i for i, e in enumerate(events) if e[0] == "l"]


def _edited(events, edit) -> list[tuple]:
    events = list(events)
    edit(events, _cable_rows(events))
    return events


def _set(events, i, stamp=None, lengths=None):
    kind, t, q, f = events[i]
    events[i] = (kind, t if stamp is None else stamp, q if lengths is None else lengths, f)


EDITS = {
    "clean": lambda *_: None,
    "a glitch in the past": lambda ev, rows: _set(ev, rows[200], stamp=ev[rows[200]][1] - 50.0),
    "a glitch far ahead": lambda ev, rows: _set(ev, rows[200], stamp=2.0**31 - 1),
    "a repeated stamp": lambda ev, rows: _set(ev, rows[200], stamp=ev[rows[199]][1]),
    "NaN lengths": lambda ev, rows: _set(ev, rows[200], lengths=np.full(6, np.nan)),
    "a spike": lambda ev, rows: _set(ev, rows[200], lengths=ev[rows[200]][2] + 1e-3),
    "two spikes": lambda ev, rows: [_set(ev, r, lengths=ev[r][2] + 1e-3) for r in rows[200:202]],
    "a gap": lambda ev, rows: [ev.__setitem__(r, ("s", ev[r][1], [])) for r in rows[180:220]],
}


@pytest.mark.parametrize("edit", list(EDITS))
def test_edge_cases_give_the_same_poses_in_batches(rng, edit):
    events = _edited(_stream(rng, SEGMENTS), EDITS[edit])
    taken = _assert_same(events, lambda: RestPoseExtractor(RestSettings(), SENSORS))
    assert min(taken) > 100


def test_a_recording_played_twice_and_tensions_give_the_same_poses_in_batches(rng):
    once = _stream(rng, SEGMENTS, efforts=True)
    events = once + once  # time goes backwards: a bag played in a loop
    _assert_same(events, lambda: RestPoseExtractor(RestSettings(), SENSORS))


def test_the_sample_cap_gives_the_same_poses_in_batches(rng):
    events = _stream(rng, SEGMENTS)
    _assert_same(events, lambda: RestPoseExtractor(RestSettings(max_samples=120), SENSORS))


def _replayed(robot: str):
    from cable_calibration.intake.replay import replay

    out = replay(ROOT / "bags" / f"{robot}_robot", Settings.from_file(ROOT / "config" / f"{robot}_robot.yaml"))
    cal = out.calibrator
    poses = [tuple(_bits(getattr(e.pose, f.name)) for f in fields(e.pose)) for e in cal.window.entries]
    decisions = [(d.summary, _bits(s)) for d, s in zip(out.decisions, out.stamps)]
    return poses, decisions, _bits(cal.state.geometry.to_vector()), _bits(cal.state.std), out.router.accepted


def test_replay_with_the_quiet_spans_at_once_is_the_replay_one_by_one(monkeypatch):
    at_once = _replayed("paper")
    monkeypatch.setattr(MessageRouter, "take_quiet_lengths", lambda *_: 0)
    assert _replayed("paper") == at_once
