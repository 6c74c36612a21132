"""One CDR message of a stream's usual layout read straight from its bytes into numbers
(seconds, metres, radians): the node's messages arrive one at a time, and decoding each into
an object and adapting it costs more than what the calibration then does with it.

A reader learns a layout from a message the one-message path (:mod:`.cdr` and
:mod:`.adapters`) accepted: the bytes that say the layout (encapsulation, frame id, names,
sequence counts and the padding between them: all but the stamp and the values) and where
the values are. A later message with exactly those bytes and the same size has its stamp
and values read at those places; anything else (another layout, a stamp or value the
one-message path would reject or judge) gives None and goes the one-message path, where
rejections are counted by reason. The arithmetic is the one-message path's (the same
functions or the same operations in the same order), so the numbers are the same to the
last bit.
"""

from __future__ import annotations

import math
import struct
from operator import itemgetter
from typing import Callable, Sequence

import numpy as np

from .adapters import (
    STANDARD_GRAVITY,
    Rejected,
    _axis,
    axis_tilts,
    joint_state_efforts,
    joint_state_lengths,
    stamp_seconds,
)
from .batch import LITTLE, _joint_state_layout, _u32
from .cdr import CdrError, decode_imu, decode_joint_state

_STAMP = struct.Struct("<iI")  # sec, nanosec, after the encapsulation header
# A stamp's nanosec at or above this the one-message path rejects; below it the stamp (s) is
# sec + nanosec * 1e-9, as adapters.stamp_seconds computes it.
NANOSEC_LIMIT = 1_000_000_000


class JointStateReader:
    """Cable lengths (m) of ``joint_names`` and, if ``with_efforts``, their efforts (N, or
    None as :func:`.adapters.joint_state_efforts` says) from JointState bytes of the learnt
    layout; :meth:`read` gives (stamp s, lengths (m,), efforts) or None."""

    def __init__(self, joint_names: Sequence[str], with_efforts: bool):
        self.joint_names = list(joint_names)
        self.with_efforts = with_efforts
        self._size = -1
        self._layout: list[tuple[bytes, int]] = []  # (bytes, where they start) of each layout piece
        self._positions: tuple[struct.Struct, int, Callable] | None = None  # format, offset, the joints' columns
        self._efforts: tuple[struct.Struct, int] | None = None

    def read(self, data: bytes) -> tuple[float, np.ndarray, np.ndarray | None] | None:
        """``data``: one message's CDR bytes (``bytes``: the layout checks are ``bytes.startswith``;
        convert a memoryview first)."""
        if len(data) != self._size:
            return self._learn(data)
        for piece, start in self._layout:
            if not data.startswith(piece, start):
                return self._learn(data)
        sec, nanosec = _STAMP.unpack_from(data, 4)
        form, offset, pick = self._positions
        values = pick(form.unpack_from(data, offset))
        if nanosec >= NANOSEC_LIMIT or not all(map(math.isfinite, values)):
            return None  # (a Python float's test: as the adapter's, without an array per message)
        efforts = None
        if self._efforts is not None:
            form, offset = self._efforts
            tensions = pick(form.unpack_from(data, offset))
            efforts = np.array(tensions, dtype=float) if all(map(math.isfinite, tensions)) else None
        return sec + nanosec * 1e-9, np.array(values, dtype=float), efforts

    def _learn(self, data) -> None:
        """A message of another layout: learnt if the one-message path takes it (the next
        of that layout is read here); None either way (this one goes that path)."""
        self._size = -1
        if bytes(data[:2]) != LITTLE:
            return None
        try:
            msg = decode_joint_state(data)
            stamp_seconds(msg)
            joint_state_lengths(msg, self.joint_names)
            if self.with_efforts:
                joint_state_efforts(msg, self.joint_names)
            blocks, end, _ = _joint_state_layout(data)
        except (CdrError, Rejected):
            return None
        if end != len(data) - 4:
            return None  # bytes after the values: the one-message path judges
        cuts, start = [(0, 4)], 12  # the encapsulation header; then all but the stamp and the values
        for count, pos in blocks:
            if start == cuts[-1][1]:
                cuts[-1] = (cuts[-1][0], 4 + pos)
            else:
                cuts.append((start, 4 + pos))
            start = 4 + pos + 8 * count
        self._layout, self._size = [(bytes(data[a:b]), a) for a, b in cuts], len(data)
        columns = [msg.name.index(j) for j in self.joint_names]
        (n, pos), _, (n_effort, pos_effort) = blocks
        pick = itemgetter(*columns) if len(columns) > 1 else lambda values: (values[columns[0]],)
        self._positions = (struct.Struct(f"<{n}d"), 4 + pos, pick)
        self._efforts = (struct.Struct(f"<{n}d"), 4 + pos_effort) if self.with_efforts and n_effort else None
        return None


class ImuTiltReader:
    """The tilt (radians) of each sensor axis of ``axes`` from Imu bytes of the learnt
    layout, as :func:`.adapters.imu_tilt` computes it (:func:`.adapters.axis_tilts`);
    :meth:`read` gives (stamp s, [tilt per axis]) or None."""

    def __init__(
        self,
        axes: Sequence,
        *,
        quaternion_tolerance: float = 1e-3,
        min_gravity: float = 0.1 * STANDARD_GRAVITY,
    ):
        self.axes = [_axis(a) for a in axes]
        self.quaternion_tolerance, self.min_gravity = quaternion_tolerance, min_gravity
        self._size = -1
        self._layout = (b"", b"")  # the encapsulation header; the frame id and the padding after it (from byte 12)
        self._read = _STAMP  # the stamp, the orientation and its covariance's first, the same of the acceleration

    def read(self, data: bytes) -> tuple[float, list[float]] | None:
        """``data``: one message's CDR bytes (``bytes``: the layout checks are ``bytes.startswith``;
        convert a memoryview first)."""
        header, frame = self._layout
        if len(data) != self._size or not (data.startswith(header) and data.startswith(frame, 12)):
            return self._learn(data)
        values = self._read.unpack_from(data, 4)  # sec, nanosec, then the reading axis_tilts takes
        sec, nanosec = values[0], values[1]
        if nanosec >= NANOSEC_LIMIT:
            return None  # (the one-message path rejects it)
        try:
            return sec + nanosec * 1e-9, axis_tilts(self.axes, values[2:], self.quaternion_tolerance, self.min_gravity)
        except Rejected:
            return None

    def _learn(self, data) -> None:
        self._size = -1
        if bytes(data[:2]) != LITTLE:
            return None
        try:
            decode_imu(data)
        except CdrError:
            return None
        frame = 12 + _u32(data, 8)  # where the frame id ends (after the encapsulation header)
        pos = frame + (-frame & 7)
        if 4 + pos + 8 * 37 != len(data):
            return None  # bytes after the values: the one-message path judges
        self._layout = (bytes(data[:4]), bytes(data[12 : 4 + pos]))  # all before the values but the stamp
        self._size = len(data)
        # after the stamp: padding to the values, orientation (4) and its covariance's first,
        # 8 + 3 + 9 doubles skipped, linear acceleration (3) and its covariance's first
        self._read = struct.Struct(f"<iI{pos - 8}x5d160x4d")
        return None
