"""Offline replay of a bag through the very loop the node runs (no DDS).

Messages are read in the order they were written, chunk by chunk, decoded (a chunk's at once
where they share a layout: :mod:`.batch_decode`), routed (:mod:`.router`) into a
:class:`calibrator.Calibrator`; identifications run when the schedule says so (stamp time),
and once more at the end of the bag if poses came since the last one.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterator

from msg_adapters.cdr import DECODERS, CdrError

from ..io.bag_reader import check_topics, read_batches
from ..io.settings import Settings
from ..online.acceptance import Decision
from ..online.calibrator import Calibrator
from ..online.loop_types import Event
from .batch_decode import BatchDecoder
from .router import MessageRouter


@dataclass
class ReplayResult:
    """What a replay leaves: the calibrator (its state, window and counters), the router (messages
    used and rejected by topic and reason), the number of messages read, each
    identification's decision in order and the stamp time (s) it ran at (``stamps``, one per
    decision)."""

    calibrator: Calibrator
    router: MessageRouter
    messages: int = 0
    decisions: list[Decision] = field(default_factory=list)
    stamps: list[float] = field(default_factory=list)
    events: list[Event] = field(default_factory=list)  # changes found and resolved, creeps followed, in order


def replay(
    bag: str | Path,
    settings: Settings,
    progress: Callable[[int, int, ReplayResult], None] | None = None,
    progress_every: int = 20000,
) -> ReplayResult:
    """Run ``bag`` through a fresh calibrator; ``progress(done, total, result)`` is called
    every ``progress_every`` messages."""
    calibrator = Calibrator(settings.calibrator_config())
    router = MessageRouter(calibrator, settings)
    wanted = router.topics()
    topics = check_topics(bag, wanted)
    total = sum(topics[t].message_count for t in wanted)
    decoders = {topic: DECODERS[type_name] for topic, type_name in wanted.items()}
    batches = BatchDecoder(router)
    out = ReplayResult(calibrator, router)
    for batch in read_batches(bag, wanted):
        for topic in _chunk(batch, batches, decoders, out):
            if calibrator.events:
                out.events += calibrator.take_events()
            if topic == router.length_topic and calibrator.due():
                _identify(out)
            if progress is not None and out.messages % progress_every == 0:
                progress(out.messages, total, out)
    calibrator.flush()
    out.events += calibrator.take_events()
    if calibrator.due(ignore_period=True):
        _identify(out)
    return out


def _chunk(batch: list, batches: BatchDecoder, decoders: dict, out: ReplayResult) -> Iterator[str]:
    """Feeds a chunk's messages to the router in order, yielding each one's topic once it is
    taken (for the schedule's question; "" for one taken before, with a span). A cable-length
    message in the arrays starts a span of them the calibrator takes at once as far as they
    only extend the dwell in course (:meth:`.router.MessageRouter.take_quiet_lengths`); the
    span's other messages are then passed over. The other topics' messages between them meet
    the same extractor state as one by one: what they touch (their own streams, the open
    dwell's start) the span does not change, and no pose can be completed in it."""
    router = out.router
    samples, rows = batches.decode(batch)
    j = taken = 0  # cable-length messages seen; how many of them are in
    for (topic, _, data), sample in zip(batch, samples):
        out.messages += 1
        if topic == router.length_topic and rows is not None:
            j += 1
            if j <= taken:
                yield ""  # taken with the span: nothing to ask
                continue
            if sample is not None:
                end = rows.held_to[j - 1]
                efforts = None if rows.efforts is None else rows.efforts[j - 1 : end]
                n = router.take_quiet_lengths(rows.stamps[j - 1 : end], rows.lengths[j - 1 : end], efforts)
                if n:
                    taken = j - 1 + n
                    yield topic
                    continue
        if sample is not None:
            router.take(topic, sample)
        else:  # the one-message path: another layout, or a message to judge
            try:
                msg = decoders[topic](data)
            except CdrError:
                router.reject(topic, "decode_error")
                continue
            router.handle(topic, msg)
        yield topic


def _identify(out: ReplayResult) -> None:
    decision = out.calibrator.identify_now()
    if decision is not None:
        out.decisions.append(decision)
        out.stamps.append(float(out.calibrator.now))
    out.events += out.calibrator.take_events()
