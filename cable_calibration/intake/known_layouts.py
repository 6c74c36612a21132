"""The node's messages read one at a time straight from their bytes where a stream keeps its
layout (:mod:`msg_adapters.known_layout`), into what the router takes
(:meth:`.router.MessageRouter.take`): (stamp s, lengths m as a tuple of floats, tensions N or
None) for the cable lengths, (stamp s, [(stream index, tilt rad)]) for the Imu tilts. None for a message of
another layout or one to judge, for every message of a topic these readers do not read (other
adapters, streams riding on the JointState), and the message goes the one-message path
(decode, :meth:`.router.MessageRouter.handle`), where rejections are counted by reason. The
samples are the one-message path's to the last bit. The node takes each topic's reader and
the router's step for it bound once (:meth:`KnownLayouts.intake`: no dispatch by topic per
message, and the tilts go to the calibrator without being paired with their streams first).
"""

from __future__ import annotations

from functools import partial
from typing import Callable

from msg_adapters.known_layout import ImuTiltReader, JointStateReader

from .router import MessageRouter


def _not_read(_data) -> None:
    """The reader of a topic these readers do not read: every message to the one-message path."""
    return None


def _tilt_intake(router: MessageRouter, topic: str, indices: list[int], axes: list) -> tuple[Callable, Callable]:
    """The reader of an Imu topic's tilts and the router's step for it: for one stream (the
    usual case) the reader gives its one tilt and the step takes it alone."""
    if len(indices) == 1:
        return ImuTiltReader(axes, one=True).read, partial(router.take_value, topic, indices[0])
    return ImuTiltReader(axes).read, partial(router.take_values, topic, indices)


class KnownLayouts:
    """Reads single messages for ``router`` (see the module docstring)."""

    def __init__(self, router: MessageRouter):
        self.length_topic = router.length_topic
        # topic -> (read the bytes into a sample or None, take the sample's parts into the router)
        self._intakes: dict[str, tuple[Callable, Callable]] = {
            topic: _tilt_intake(router, topic, indices, axes) for topic, (indices, axes) in router.tilt_topics().items()
        }
        if not router.on_lengths:
            lengths = JointStateReader(router.joints, router.wants_efforts)
            self._intakes[self.length_topic] = (lengths.read, router.take_lengths)

    def intake(self, topic: str) -> tuple[Callable, Callable | None]:
        """The node's per-message path of ``topic``, bound once: ``read(data)`` gives the CDR
        bytes ``data`` read into a tuple, (stamp s, lengths m, tensions N or None), (stamp s,
        [tilt rad of each stream on the topic]) or, for a topic of one stream, (stamp s, its
        tilt rad), or None (see the module docstring), and ``take(*read)`` feeds it to the
        router and returns the rest poses it completed
        (:meth:`.router.MessageRouter.take_lengths`, ``take_value`` with the topic's stream
        index bound, or ``take_values`` with its stream indices). (``_not_read``, None) for a
        topic these readers do not read."""
        return self._intakes.get(topic, (_not_read, None))
