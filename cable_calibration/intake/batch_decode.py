"""A chunk's messages decoded topic by topic as arrays (:mod:`msg_adapters.batch`), for replay.

Replay reads a bag chunk by chunk (:func:`~..io.bag_reader.read_batches`); decoding each
message into an object and adapting it costs more than reading it. Here each topic's messages
of a chunk are decoded at once into what the router takes (:meth:`.router.MessageRouter.take`):
(stamp s, lengths m, tensions N or None) for the cable lengths, (stamp s, [(stream index,
value)]) for the other sensors' streams. A message the arrays leave out (another layout, or
one the adapters are to judge), every message of a topic whose adapter has no array form, and
the JointState where other streams ride on it (swivel encoders), gets None: it goes the
one-message path (decode, :meth:`.router.MessageRouter.handle`), where rejections are
counted by reason. The samples are the one-message path's to the last bit. The cable lengths
come as arrays too (:class:`LengthRows`): replay hands the dwell extractor the spans that only
extend a dwell at once (:meth:`.router.MessageRouter.take_quiet_lengths`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
from msg_adapters.batch import imu_tilt_arrays, joint_state_arrays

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


class BatchDecoder:
    """Decodes a chunk's messages for ``router`` (see the module docstring)."""

    def __init__(self, router: MessageRouter):
        self.router = router
        self._decoders: dict[str, Callable[[Sequence], list]] = {}
        # streams riding on the JointState (swivel angles) take the one-message path
        self._reads_lengths = not router.on_lengths
        for topic, (indices, axes) in router.tilt_topics().items():
            self._decoders[topic] = self._tilts_of(indices, axes)

    def samples(self, batch: list[tuple[str, int, bytes]]) -> list[tuple | None]:
        """For each (topic, log time, CDR bytes) of ``batch``, in order: its sample, or None."""
        return self.decode(batch)[0]

    def decode(self, batch: list[tuple[str, int, bytes]]) -> tuple[list[tuple | None], LengthRows | None]:
        """:meth:`samples`, and the cable-length messages as arrays (None where they take
        the one-message path, or the chunk has none)."""
        rows: dict[str, list[int]] = {}
        for i, (topic, _, _) in enumerate(batch):
            rows.setdefault(topic, []).append(i)
        out: list[tuple | None] = [None] * len(batch)
        for topic, where in rows.items():
            decode = self._decoders.get(topic)
            if decode is not None:
                for i, sample in zip(where, decode([batch[i][2] for i in where])):
                    out[i] = sample
        where = rows.get(self.router.length_topic)
        if not (self._reads_lengths and where):
            return out, None
        lengths = self._lengths([batch[i][2] for i in where])
        for i, sample in zip(where, self._length_samples(lengths)):
            out[i] = sample
        return out, lengths

    def _lengths(self, datas: Sequence) -> LengthRows:
        router = self.router
        ok, stamps, lengths, efforts = joint_state_arrays(datas, router.joints, router.wants_efforts)
        # the first row not held at or after each row (n if none)
        held_to = np.minimum.accumulate(np.where(ok, len(ok), np.arange(len(ok)))[::-1])[::-1]
        return LengthRows(ok, stamps, lengths, efforts, held_to.tolist())

    @staticmethod
    def _length_samples(rows: LengthRows) -> list[tuple | None]:
        stamps, lengths, efforts = rows.stamps.tolist(), rows.lengths, rows.efforts
        return [
            (stamps[i], lengths[i], efforts[i] if efforts is not None else None) if good else None
            for i, good in enumerate(rows.ok.tolist())
        ]

    @staticmethod
    def _tilts_of(indices: list[int], axes: list) -> Callable[[Sequence], list]:
        def decode(datas: Sequence) -> list[tuple | None]:
            ok, stamps, tilts = imu_tilt_arrays(datas, axes)
            stamps, tilts = stamps.tolist(), tilts.tolist()
            return [(stamps[i], list(zip(indices, tilts[i]))) if good else None for i, good in enumerate(ok.tolist())]

        return decode
