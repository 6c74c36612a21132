"""A chunk's messages decoded topic by topic as arrays (:mod:`msg_adapters.batch`), for replay.

Replay reads a bag chunk by chunk (:func:`~..io.bag_reader.read_batches`); decoding each
message into an object and adapting it costs more than reading it. Here each topic's messages
of a chunk are decoded at once into arrays (:class:`Chunk`): the cable lengths as
:class:`LengthRows` (stamps s, lengths m, tensions N or None), each Imu topic's tilts as
:class:`TiltRows` (stamps s, one tilt in radians per stream on the topic). A message the
arrays leave out (another layout, or one the adapters are to judge), every message of a topic
whose adapter has no array form, and the JointState where other streams ride on it (swivel
encoders), goes the one-message path (decode, :meth:`.router.MessageRouter.handle`), where
rejections are counted by reason. A row's sample (:meth:`LengthRows.sample`,
:meth:`TiltRows.sample`) is the one-message path's to the last bit.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
from msg_adapters.batch import Slices, imu_tilt_arrays, joint_state_arrays

from ..io.mcap_chunks import ChunkMessages
from .router import MessageRouter


@dataclass(frozen=True)
class LengthRows:
    """A chunk's cable-length messages as arrays, in order: ``ok`` (n,) which ones the arrays
    hold (the others take the one-message path), their ``stamps`` (n,) s, ``lengths`` (n, m)
    m and ``efforts`` (each message's (m,) newtons or None; None for all when tensions are
    not read); ``held_to`` (n,): for each row, where the rows the arrays hold from it on end."""

    ok: np.ndarray
    stamps: np.ndarray
    lengths: np.ndarray
    efforts: list | None
    held_to: list[int]

    def sample(self, i: int) -> tuple:
        """Row ``i`` as the router takes it (:meth:`.router.MessageRouter.take`): (stamp s,
        lengths (m,) m, tensions (m,) N or None)."""
        return float(self.stamps[i]), self.lengths[i], None if self.efforts is None else self.efforts[i]


@dataclass(frozen=True)
class TiltRows:
    """A chunk's messages of one Imu topic as arrays, in order: ``ok`` (n,) which ones the
    arrays hold, their ``stamps`` (n,) s and ``tilts`` (n, c) rad, column j the tilt of the
    sensors' stream ``streams[j]``; ``held_to`` (n,) as :class:`LengthRows`'."""

    ok: np.ndarray
    stamps: np.ndarray
    tilts: np.ndarray
    streams: list[int]
    held_to: list[int]

    def sample(self, i: int) -> tuple:
        """Row ``i`` as the router takes it: (stamp s, [(stream index, tilt rad)])."""
        return float(self.stamps[i]), list(zip(self.streams, self.tilts[i].tolist()))


@dataclass(frozen=True)
class Chunk:
    """A chunk's messages by topic: ``where`` topic -> (n,) the indices of its messages in
    the chunk; ``rows`` topic -> its arrays (topics without an array form are absent)."""

    where: dict[str, np.ndarray]
    rows: dict[str, LengthRows | TiltRows]


class BatchDecoder:
    """Decodes a chunk's messages for ``router`` (see the module docstring)."""

    def __init__(self, router: MessageRouter):
        self.router = router
        self._decoders: dict[str, Callable[[Sequence], LengthRows | TiltRows]] = {}
        # streams riding on the JointState (swivel angles) take the one-message path
        if not router.on_lengths:
            self._decoders[router.length_topic] = self._lengths
        for topic, (indices, axes) in router.tilt_topics().items():
            self._decoders[topic] = self._tilts_of(indices, axes)

    def decode(self, batch: Sequence[tuple[str, int, bytes]]) -> Chunk:
        """The (topic, log time, CDR bytes) of ``batch`` (a list, or a chunk's
        :class:`~..io.mcap_chunks.ChunkMessages`: its bytes sliced at once) as a :class:`Chunk`."""
        if isinstance(batch, ChunkMessages):
            where = batch.where()
            datas = {topic: Slices(batch.data, batch.starts[at], batch.ends[at]) for topic, at in where.items()}
        else:
            listed: dict[str, list[int]] = {}
            for i, (topic, _, _) in enumerate(batch):
                listed.setdefault(topic, []).append(i)
            where = {topic: np.array(indices) for topic, indices in listed.items()}
            datas = {topic: [batch[i][2] for i in indices] for topic, indices in listed.items()}
        rows = {}
        for topic, messages in datas.items():
            decode = self._decoders.get(topic)
            if decode is not None:
                rows[topic] = decode(messages)
        return Chunk(where, rows)

    def samples(self, batch: Sequence[tuple[str, int, bytes]]) -> list[tuple | None]:
        """For each message of ``batch``, in order: its sample as the router takes it, or None
        (the one-message path's)."""
        chunk = self.decode(batch)
        out: list[tuple | None] = [None] * len(batch)
        for topic, rows in chunk.rows.items():
            for j, (i, good) in enumerate(zip(chunk.where[topic].tolist(), rows.ok.tolist())):
                out[i] = rows.sample(j) if good else None
        return out

    def _lengths(self, datas: Sequence) -> LengthRows:
        router = self.router
        ok, stamps, lengths, efforts = joint_state_arrays(datas, router.joints, router.wants_efforts)
        return LengthRows(ok, stamps, lengths, efforts, _held_to(ok))

    @staticmethod
    def _tilts_of(indices: list[int], axes: list) -> Callable[[Sequence], TiltRows]:
        def decode(datas: Sequence) -> TiltRows:
            ok, stamps, tilts = imu_tilt_arrays(datas, axes)
            tilts = np.asarray(tilts, dtype=float).reshape(len(datas), len(axes))
            return TiltRows(ok, stamps, tilts, indices, _held_to(ok))

        return decode


def _held_to(ok: np.ndarray) -> list[int]:
    """For each row, the first row at or after it that the arrays do not hold (n if none)."""
    return np.minimum.accumulate(np.where(ok, len(ok), np.arange(len(ok)))[::-1])[::-1].tolist()
