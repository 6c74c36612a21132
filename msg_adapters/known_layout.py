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

import struct
from functools import partial
from math import isfinite
from operator import itemgetter
from typing import Callable, Sequence

import numpy as np

from .adapters import (
    NANOSEC_LIMIT,
    STANDARD_GRAVITY,
    Rejected,
    _axis,
    axis_tilts,
    joint_state_efforts,
    joint_state_lengths,
    one_axis_tilt,
    stamp_seconds,
)
from .batch import LITTLE, _joint_state_layout, _u32
from .cdr import CdrError, decode_imu, decode_joint_state

_NOTHING_LEARNT = struct.Struct("<0s")  # a reader's form before it learnt a layout (b"" only)
_IMU_LAYOUT = itemgetter(0, 3)  # an Imu's fields of its layout's bytes: the encapsulation header; frame id, padding


class JointStateReader:
    """Cable lengths (m) of ``joint_names`` and, if ``with_efforts``, their efforts (N, or
    None as :func:`.adapters.joint_state_efforts` says) from JointState bytes of the learnt
    layout; :meth:`read` gives (stamp s, lengths (a tuple of floats), efforts) or None.

    One struct reads a whole message of the learnt layout: its size is the layout's, the
    layout's bytes come out as ``bytes`` fields compared with the learnt ones in one tuple
    comparison, and the stamp and values come out as numbers (the values not read, velocities
    and unwanted efforts, are skipped as padding)."""

    def __init__(self, joint_names: Sequence[str], with_efforts: bool):
        self.joint_names = list(joint_names)
        self.with_efforts = with_efforts
        self._form = _NOTHING_LEARNT  # the whole message: layout bytes, stamp, values
        self._layout_of: Callable = itemgetter(0)  # the fields of the layout's bytes ...
        self._layout: tuple | None = None  # ... as learnt (None: nothing learnt yet)
        self._positions_of: Callable = itemgetter(0)  # the joints' positions among the fields
        self._efforts_of: Callable | None = None  # their efforts, if wanted and sent

    def read(self, data: bytes) -> tuple[float, tuple[float, ...], np.ndarray | None] | None:
        """``data``: one message's CDR bytes (anything with the buffer protocol)."""
        try:
            fields = self._form.unpack(data)
        except struct.error:  # not the learnt layout's size
            return self._learn(data)
        if self._layout_of(fields) != self._layout:
            return self._learn(data)
        nanosec = fields[2]
        values = self._positions_of(fields)
        if nanosec >= NANOSEC_LIMIT or not isfinite(sum(values)):
            # A sum of floats is finite only if each is (one call where a test of each costs three);
            # finite values whose sum overflows (no cable's length) go the one-message path too.
            return None
        efforts = None
        if self._efforts_of is not None:
            tensions = self._efforts_of(fields)
            efforts = np.array(tensions) if all(map(isfinite, tensions)) else None  # (float64, as dtype=float)
        # (the lengths as Python floats: the dwell extractor keeps them so, no array made per message)
        return fields[1] + nanosec * 1e-9, values, efforts

    def _learn(self, data) -> None:
        """A message of another layout: learnt if the one-message path takes it (the next
        of that layout is read here); None either way (this one goes that path)."""
        self._layout = None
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
        # The fields in the message's order: the encapsulation header, the stamp (sec,
        # nanosec), then before each block of values the layout's bytes from where the last
        # ended (frame id, names, counts, padding), and the block read or skipped.
        form, layout, done = ["<4s", "iI"], [0], 12
        starts, field = [], 3  # the field index of each block's first value (None: skipped); the next field's
        for k, (count, pos) in enumerate(blocks):
            if 4 + pos > done:
                form.append(f"{4 + pos - done}s")
                layout.append(field)
                field += 1
            read = count and (k == 0 or (k == 2 and self.with_efforts))
            starts.append(field if read else None)
            form.append(f"{count}d" if read else f"{8 * count}x")
            field += count if read else 0
            done = 4 + pos + 8 * count
        self._form = struct.Struct("".join(form))
        self._layout_of = itemgetter(*layout)
        self._layout = self._layout_of(self._form.unpack(data))
        columns = [msg.name.index(j) for j in self.joint_names]
        self._positions_of = _picker([starts[0] + c for c in columns])
        self._efforts_of = None if starts[2] is None else _picker([starts[2] + c for c in columns])
        return None


def _picker(indices: list[int]) -> Callable:
    """The fields at ``indices`` of a tuple, as a tuple (one index too)."""
    if len(indices) > 1:
        return itemgetter(*indices)
    (index,) = indices
    return lambda fields: (fields[index],)


class ImuTiltReader:
    """The tilt (radians) of each sensor axis of ``axes`` from Imu bytes of the learnt
    layout, as :func:`.adapters.imu_tilt` computes it (:func:`.adapters.axis_tilts`);
    :meth:`read` gives (stamp s, [tilt per axis]) or None, or for one axis (``one``)
    (stamp s, its tilt) (:func:`.adapters.one_axis_tilt`: a coordinate axis in about half
    the time, the same float)."""

    def __init__(
        self,
        axes: Sequence,
        *,
        quaternion_tolerance: float = 1e-3,
        min_gravity: float = 0.1 * STANDARD_GRAVITY,
        one: bool = False,
    ):
        self.axes = [_axis(a) for a in axes]
        if one and len(self.axes) != 1:
            raise ValueError(f"one axis asked for, {len(self.axes)} given")
        self.quaternion_tolerance, self.min_gravity = quaternion_tolerance, min_gravity
        # the reading (a tuple as axis_tilts takes it) into the tilts, or the one tilt
        self._tilts = one_axis_tilt(self.axes[0]) if one else partial(axis_tilts, self.axes)
        self._form = _NOTHING_LEARNT  # the whole message: layout bytes, stamp, the reading axis_tilts takes
        self._layout: tuple | None = None  # the encapsulation header; the frame id and the padding after it

    def read(self, data: bytes) -> tuple[float, list[float] | float] | None:
        """``data``: one message's CDR bytes (anything with the buffer protocol)."""
        try:
            fields = self._form.unpack(data)
        except struct.error:  # not the learnt layout's size
            return self._learn(data)
        if _IMU_LAYOUT(fields) != self._layout:
            return self._learn(data)
        nanosec = fields[2]
        if nanosec >= NANOSEC_LIMIT:
            return None  # (the one-message path rejects it)
        try:
            return fields[1] + nanosec * 1e-9, self._tilts(fields[4:], self.quaternion_tolerance, self.min_gravity)
        except Rejected:
            return None

    def _learn(self, data) -> None:
        self._layout = None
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
        # The encapsulation header, the stamp, the frame id and the padding after it; then
        # orientation (4) and its covariance's first, 8 + 3 + 9 doubles skipped, linear
        # acceleration (3) and its covariance's first, its 8 others skipped.
        self._form = struct.Struct(f"<4siI{pos - 8}s5d160x4d64x")
        self._layout = _IMU_LAYOUT(self._form.unpack(data))
        return None
