"""The node's messages read one at a time straight from their bytes where a stream keeps its
layout (:mod:`msg_adapters.known_layout`), into what the router takes
(:meth:`.router.MessageRouter.take`): (stamp s, lengths m, tensions N or None) for the cable
lengths, (stamp s, [(stream index, tilt rad)]) for the Imu tilts. None for a message of
another layout or one to judge, for every message of a topic these readers do not read (other
adapters, streams riding on the JointState), and the message goes the one-message path
(decode, :meth:`.router.MessageRouter.handle`), where rejections are counted by reason. The
samples are the one-message path's to the last bit.
"""

from __future__ import annotations

from msg_adapters.known_layout import ImuTiltReader, JointStateReader

from .router import MessageRouter


class KnownLayouts:
    """Reads single messages for ``router`` (see the module docstring)."""

    def __init__(self, router: MessageRouter):
        self.length_topic = router.length_topic
        self._lengths = None if router.on_lengths else JointStateReader(router.joints, router.wants_efforts)
        self._tilts = {topic: (indices, ImuTiltReader(axes)) for topic, (indices, axes) in router.tilt_topics().items()}

    def sample(self, topic: str, data) -> tuple | None:
        """The sample of the CDR bytes ``data`` of ``topic``, or None (see the module docstring)."""
        if topic == self.length_topic:
            return None if self._lengths is None else self._lengths.read(data)
        entry = self._tilts.get(topic)
        if entry is None:
            return None
        indices, reader = entry
        read = reader.read(data)
        return None if read is None else (read[0], list(zip(indices, read[1])))
