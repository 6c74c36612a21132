"""The dwell extractor's array entry points (online/rest_arrays: cable lengths that extend a
dwell or are a move, and the other streams' samples while no dwell waits, taken at once)
give the one-by-one path's rest poses to the last bit, at the same samples, with the same
counts: on the bundled recordings and on the edge cases (a dwell split across batches, stamps
going backwards, a repeated stamp, NaN, a gap, spikes, the same of a tilt stream, the sample
cap, a batch of one)."""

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


def _batched(extractor: RestPoseExtractor, events: list[tuple], size: int) -> tuple[list[tuple], int, int]:
    """As :func:`_one_by_one`, the events in batches of ``size`` as replay takes a chunk
    (intake/chunk_feed): at a cable sample not taken yet, the other streams' samples before
    it are taken at once per stream as far as they can, the rest one by one in order; then
    the cable samples from it on in the batch that extend the dwell or are a move are taken at
    once, else it goes alone. Also how many cable and other samples were taken at once."""
    out, quiet, stored = [], 0, 0
    for start in range(0, len(events), size):
        part = events[start : start + size]
        cables = [e for e in part if e[0] == "l"]
        stamps = np.array([e[1] for e in cables])
        lengths = np.array([e[2] for e in cables]).reshape(len(cables), extractor.n_cables)
        efforts = [e[3] for e in cables]
        j = taken = 0
        held: list[tuple] = []  # (event index, stream, stamp, value) not taken yet
        for i, event in enumerate(part, start):
            if event[0] == "s":
                held += [(i, k, event[1], value) for k, value in event[2]]
                continue
            j += 1
            if j <= taken:
                continue
            stored += _take_held(extractor, held, out)
            held = []
            n = extractor.quiet_lengths(stamps[j - 1 :], lengths[j - 1 :])
            if n:
                extractor.take_quiet_lengths(
                    stamps[j - 1 : j - 1 + n], lengths[j - 1 : j - 1 + n], efforts[j - 1 : j - 1 + n]
                )
                taken, quiet = j - 1 + n, quiet + n
                continue
            out += [(i, p) for p in extractor.add_lengths(*event[1:])]
        stored += _take_held(extractor, held, out)
    return out + [(len(events), p) for p in extractor.flush()], quiet, stored


def _take_held(extractor: RestPoseExtractor, held: list[tuple], out: list) -> int:
    """The held samples: per stream the leading ones at once as far as they can be, the rest
    one by one in their order (their poses onto ``out``); how many went at once."""
    alone, stored = [], 0
    for k in sorted({k for _, k, _, _ in held}):
        mine = [h for h in held if h[1] == k]
        stamps = np.array([h[2] for h in mine])
        n = extractor.quiet_samples(k, stamps)
        if n:
            extractor.take_quiet_samples(k, stamps[:n], np.array([h[3] for h in mine[:n]]))
        alone += mine[n:]
        stored += n
    for i, k, stamp, value in sorted(alone, key=lambda h: h[0]):
        out += [(i, p) for p in extractor.add_sample(k, stamp, value)]
    return stored


def _bits(value):
    if isinstance(value, np.ndarray):
        return value.dtype.str, value.shape, value.tobytes()
    return value if value is None or isinstance(value, int) else float(value).hex()


def _assert_same(events: list[tuple], make, sizes=(1, 7, 64, 100_000), stored: list | None = None) -> list[int]:
    """The batched path's poses, counts and stamps equal the one-by-one path's for each batch
    size; how many cable samples each size took at once (and onto ``stored`` how many of the
    other streams')."""
    reference = make()
    expected = _one_by_one(reference, events)
    taken = []
    for size in sizes:
        extractor = make()
        got, quiet, at_once = _batched(extractor, events, size)
        if stored is not None:
            stored.append(at_once)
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
    stored: list[int] = []
    taken = _assert_same(
        events, lambda: RestPoseExtractor(cal.config.rest, cal.sensors), sizes=(13, 4000), stored=stored
    )
    cables = sum(e[0] == "l" for e in events)
    assert min(taken) > 0.3 * cables  # the dwells' samples mostly go at once, or this test proves little
    assert taken[-1] > 0.95 * cables  # in large batches the moves' samples too
    assert stored[-1] > 0.9 * sum(len(e[2]) for e in events if e[0] == "s")  # and the other streams'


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
    "a NaN beside a spike": lambda ev, rows: _set(ev, rows[200], lengths=ev[rows[200]][2] + [1e-3, np.nan, 0, 0, 0, 0]),
    "a spike": lambda ev, rows: _set(ev, rows[200], lengths=ev[rows[200]][2] + 1e-3),
    "two spikes": lambda ev, rows: [_set(ev, r, lengths=ev[r][2] + 1e-3) for r in rows[200:202]],
    "a gap": lambda ev, rows: [ev.__setitem__(r, ("s", ev[r][1], [])) for r in rows[180:220]],
    "a tilt glitch in the past": lambda ev, _: _tilt(ev, 300, stamp=-50.0),
    "a tilt glitch far ahead": lambda ev, _: _tilt(ev, 300, stamp=2.0**31 - 1),
    "a repeated tilt stamp": lambda ev, _: _tilt(ev, 300, stamp=_tilts(ev)[299][1]),
    "a NaN tilt": lambda ev, _: _tilt(ev, 300, value=np.nan),
    "a tilt stream pausing": lambda ev, _: [ev.__setitem__(i, ("s", ev[i][1], [])) for i in _tilt_rows(ev)[250:350]],
}


def _tilt_rows(events) -> list[int]:
    return [i for i, e in enumerate(events) if e[0] == "s" and e[2] and e[2][0][0] == 0]


def _tilts(events) -> list[tuple]:
    return [events[i] for i in _tilt_rows(events)]


def _tilt(events, n, stamp=None, value=None):
    """The ``n``-th sample of the first inclinometer given another stamp or value."""
    i = _tilt_rows(events)[n]
    _, t, [(k, v)] = events[i]
    events[i] = ("s", t if stamp is None else stamp, [(k, v if value is None else value)])


@pytest.mark.parametrize("edit", list(EDITS))
def test_edge_cases_give_the_same_poses_in_batches(rng, edit):
    events = _edited(_stream(rng, SEGMENTS), EDITS[edit])
    stored: list[int] = []
    taken = _assert_same(events, lambda: RestPoseExtractor(RestSettings(), SENSORS), stored=stored)
    assert min(taken) > 100
    assert taken[-1] > 0.9 * len(_cable_rows(events))  # the moves' samples too
    assert stored[-1] > 0.7 * sum(len(e[2]) for e in events if e[0] == "s")  # and the tilts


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
    monkeypatch.setattr(MessageRouter, "take_quiet_tilts", lambda *_: 0)
    assert _replayed("paper") == at_once
