"""Offline replay of a bag through the very loop the node runs (no DDS).

Messages are read in the order they were written, chunk by chunk, decoded (a chunk's at once
where they share a layout: :mod:`.batch_decode`), routed (:mod:`.router`) into a
:class:`calibrator.Calibrator` as arrays where the loop only stores them (:mod:`.chunk_feed`);
identifications run when the schedule says so (stamp time), and once more at the end of the
bag if poses came since the last one.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from msg_adapters.cdr import DECODERS

from ..io.bag_reader import check_topics, read_batches
from ..io.settings import Settings
from ..online.acceptance import Decision
from ..online.calibrator import Calibrator
from ..online.loop_types import Event
from .chunk_feed import ChunkFeed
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
    feed = ChunkFeed(router, {topic: DECODERS[type_name] for topic, type_name in wanted.items()})
    out = ReplayResult(calibrator, router)
    for batch in read_batches(bag, wanted):
        before = out.messages
        for taken in feed.feed(batch):
            if calibrator.events:
                out.events += calibrator.take_events()
            if calibrator.due():
                _identify(out)
            _count(out, before + taken, progress, progress_every, total)
        _count(out, before + len(batch), progress, progress_every, total)
    calibrator.flush()
    out.events += calibrator.take_events()
    if calibrator.due(ignore_period=True):
        _identify(out)
    return out


def _count(out: ReplayResult, messages: int, progress: Callable | None, every: int, total: int) -> None:
    """``messages`` read so far; ``progress`` called when they pass a multiple of ``every``."""
    done, out.messages = out.messages, messages
    if progress is not None and done // every < messages // every:
        progress(messages, total, out)


def _identify(out: ReplayResult) -> None:
    decision = out.calibrator.identify_now()
    if decision is not None:
        out.decisions.append(decision)
        out.stamps.append(float(out.calibrator.now))
    out.events += out.calibrator.take_events()
