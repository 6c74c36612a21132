"""A chunk's messages fed to the router as arrays where the loop only stores them, else one
by one, with the very results of feeding every message one by one in order.

The chunk is decoded topic by topic (:mod:`.batch_decode`). Walking it in order, at each
cable-length message not taken yet:

- the other topics' messages before it are taken at once, topic by topic, as far as the dwell
  extractor only stores them (no dwell waits to be finished:
  :meth:`.router.MessageRouter.take_quiet_tilts`), the rest one by one in order;
- the cable lengths from it on are taken at once as far as they only extend the dwell in
  course or are a move (:meth:`.router.MessageRouter.take_quiet_lengths`: no pose completed,
  up to the one at which an identification falls due), then the other topics' messages among
  them as above. What they touch (their own streams) the lengths' span does not read, and no
  pose can be completed in it, so the order between them does not matter;
- else the cable-length message goes alone.

After each cable-length step the schedule is asked (:func:`.replay.replay`), as one by one
after each cable-length message.
"""

from __future__ import annotations

from typing import Callable, Iterator, Sequence

import numpy as np
from msg_adapters.cdr import CdrError

from .batch_decode import BatchDecoder, Chunk, LengthRows, TiltRows
from .router import MessageRouter


class ChunkFeed:
    """Feeds chunks of (topic, log time, CDR bytes) to ``router``; ``decoders``: topic -> the
    one-message path's decoder of its messages (see the module docstring)."""

    def __init__(self, router: MessageRouter, decoders: dict[str, Callable]):
        self.router = router
        self.decoders = decoders
        self.batches = BatchDecoder(router)

    def feed(self, batch: Sequence[tuple[str, int, bytes]]) -> Iterator[int]:
        """Feeds ``batch``, yielding after each cable-length step how many of its messages are
        taken so far (not after a message that does not decode, as one by one)."""
        chunk = self.batches.decode(batch)
        length_topic = self.router.length_topic
        lengths = chunk.rows.get(length_topic)
        at = chunk.where.get(length_topic, np.zeros(0, dtype=int)).tolist()
        others = _Others(self, batch, chunk)
        j = 0
        while j < len(at):
            others.take_before(at[j])
            n = self._quiet_lengths(lengths, j) if lengths is not None and lengths.ok[j] else 0
            if n:
                others.take_before(at[j + n - 1])
                j += n
                yield at[j - 1] + 1
            else:
                j += 1
                if self.one(batch, at[j - 1], lengths, j - 1):
                    yield at[j - 1] + 1
        others.take_before(len(batch))

    def _quiet_lengths(self, rows: LengthRows, j: int) -> int:
        end = rows.held_to[j]
        efforts = None if rows.efforts is None else rows.efforts[j:end]
        return self.router.take_quiet_lengths(rows.stamps[j:end], rows.lengths[j:end], efforts)

    def one(self, batch: Sequence, i: int, rows: LengthRows | TiltRows | None, j: int) -> bool:
        """Message ``i`` of ``batch`` alone: its row ``j`` of ``rows`` if the arrays hold it,
        else the one-message path (decode, :meth:`.router.MessageRouter.handle`). False if it
        does not decode (counted as a rejection)."""
        topic, _, data = batch[i]
        if rows is not None and rows.ok[j]:
            self.router.take(topic, rows.sample(j))
            return True
        try:
            msg = self.decoders[topic](data)
        except CdrError:
            self.router.reject(topic, "decode_error")
            return False
        self.router.handle(topic, msg)
        return True


class _Others:
    """The chunk's messages of the topics other than the cable lengths, taken up to a point in
    the chunk (see the module docstring); each topic's next message not taken yet."""

    def __init__(self, feed: ChunkFeed, batch: Sequence, chunk: Chunk):
        self.feed, self.batch = feed, batch
        self.topics = [
            (topic, where, chunk.rows.get(topic))
            for topic, where in chunk.where.items()
            if topic != feed.router.length_topic
        ]
        self.next = [0] * len(self.topics)

    def take_before(self, stop: int) -> None:
        """Takes the messages before index ``stop`` of the chunk."""
        alone = []
        for t, (topic, where, rows) in enumerate(self.topics):
            start, end = self.next[t], int(np.searchsorted(where, stop))
            if end <= start:
                continue
            self.next[t] = end
            if isinstance(rows, TiltRows):
                start += self._quiet(topic, rows, start, end)
            alone += [(int(where[j]), rows, j) for j in range(start, end)]
        for i, rows, j in sorted(alone, key=lambda item: item[0]):  # in the chunk's order
            self.feed.one(self.batch, i, rows, j)

    def _quiet(self, topic: str, rows: TiltRows, start: int, end: int) -> int:
        """Of rows ``start``..``end``, how many leading ones the arrays hold were taken at once."""
        stop = min(rows.held_to[start], end)
        if stop == start:
            return 0
        return self.feed.router.take_quiet_tilts(topic, rows.stamps[start:stop], rows.tilts[start:stop], rows.streams)
