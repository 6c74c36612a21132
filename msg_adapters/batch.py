"""Many CDR messages of one topic at once: their stamps and values as arrays (seconds, metres,
radians), the same numbers the one-message path (:mod:`.cdr` and :mod:`.adapters`) gives.

A stream's messages mostly have one layout (the same frame id, joint names and sequence
lengths, so the same size): the messages of that size whose layout bytes (encapsulation,
frame id, names, counts; not the stamp, the values, nor the alignment padding, which the
decoders skip and writers may leave unset) equal the first one's are stacked into a 2-D
byte array and their fields read as
columns. Each function returns ``ok`` (n,), which messages it read; the others (another
layout, a message the one-message path would reject or is to judge: a bad stamp, a value not
finite, a quaternion off norm) are left to the one-message path, so that every rejection is
counted there, by its reason. The arithmetic is the one-message path's, operation by
operation in the same order (IEEE results are then the same to the last bit; the arcsine is
the same ``math.asin``).
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from .adapters import NANOSEC_LIMIT, STANDARD_GRAVITY, _axis
from .cdr import CdrError, decode_imu, decode_joint_state

LITTLE = b"\x00\x01"  # the encapsulation read here (big-endian messages take the one-message path)
_STAMP = slice(4, 12)  # sec (int32), nanosec (uint32), after the encapsulation header


class Slices(Sequence):
    """Messages as slices of one buffer: message i is ``buffer[starts[i]:ends[i]]`` (bytes,
    starts and ends (n,) integer arrays); item i is a view of its bytes. The messages of one
    size are stacked (:func:`_stacked`) by one gather, not message by message."""

    def __init__(self, buffer: bytes, starts: np.ndarray, ends: np.ndarray):
        self.buffer, self.starts, self.ends = buffer, starts, ends

    def __len__(self) -> int:
        return len(self.starts)

    def __getitem__(self, i: int) -> memoryview:
        return memoryview(self.buffer)[int(self.starts[i]) : int(self.ends[i])]

    def rows(self, size: int) -> tuple[np.ndarray, np.ndarray]:
        """The messages as rows of a (n, size) byte array (others than of ``size`` bytes get a
        zero row) and which have that size."""
        same = self.ends - self.starts == size
        rows = np.zeros((len(self), size), dtype=np.uint8)
        at = self.starts[same]
        # every window of size bytes of the buffer as a row (a view), the messages' rows taken from it
        rows[same] = np.lib.stride_tricks.sliding_window_view(np.frombuffer(self.buffer, dtype=np.uint8), size)[at]
        return rows, same


def _stacked(datas: Sequence, layout: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The messages as rows of a (n, size) byte array (size: the first message's; others get
    a zero row) and which rows have that size and the first row's bytes where ``layout`` is
    true (what is neither stamp nor value)."""
    size = len(datas[0])
    if isinstance(datas, Slices):
        rows, same = datas.rows(size)
    else:
        same = np.array([len(d) == size for d in datas])
        rows = np.zeros((len(datas), size), dtype=np.uint8)
        if same.all():
            rows[:] = np.frombuffer(b"".join(datas), dtype=np.uint8).reshape(len(datas), size)
        else:
            for i in np.flatnonzero(same):
                rows[i] = np.frombuffer(datas[i], dtype=np.uint8)
    same &= (rows[:, layout] == rows[0, layout]).all(axis=1)
    return rows, same


def _stamps(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(n,) stamps in seconds, as :func:`.adapters.stamp_seconds` computes them, and whether
    each nanosec is in range."""
    fields = np.ascontiguousarray(rows[:, _STAMP])
    sec = fields[:, :4].view("<i4")[:, 0].astype(np.float64)
    nanosec = fields[:, 4:].view("<u4")[:, 0]
    return sec + nanosec.astype(np.float64) * 1e-9, nanosec < NANOSEC_LIMIT


def _doubles(rows: np.ndarray, start: int, count: int) -> np.ndarray:
    return np.ascontiguousarray(rows[:, start : start + 8 * count]).view("<f8")


def _u32(data, pos: int) -> int:
    """The little-endian uint32 at ``pos`` (offsets after the encapsulation header, aligned to 4)."""
    pos += -pos & 3
    return int.from_bytes(bytes(data[4 + pos : 8 + pos]), "little")


def _joint_state_layout(data) -> tuple[list[tuple[int, int]], int, np.ndarray]:
    """Where a JointState's position, velocity and effort values are: (count, start) each
    (offsets after the encapsulation header, aligned as :mod:`.cdr` aligns them), where the
    message ends, and the mask of the bytes that say its layout (encapsulation, frame id,
    names, counts; not the stamp, the values or the alignment padding, which the decoders
    do not read)."""
    layout = np.zeros(len(data), dtype=bool)
    layout[:2] = True

    def read_u32(pos: int) -> tuple[int, int]:
        pos += -pos & 3
        layout[4 + pos : 8 + pos] = True
        return _u32(data, pos), pos + 4

    frame, pos = read_u32(8)  # after the stamp
    layout[4 + pos : 4 + pos + frame] = True
    names, pos = read_u32(pos + frame)
    for _ in range(names):
        size, pos = read_u32(pos)
        layout[4 + pos : 4 + pos + size] = True
        pos += size
    blocks = []
    for _ in range(3):
        count, pos = read_u32(pos)
        if count:
            pos += -pos & 7
        blocks.append((count, pos))
        pos += 8 * count
    return blocks, pos, layout


def joint_state_arrays(
    datas: Sequence, joint_names: Sequence[str], with_efforts: bool
) -> tuple[np.ndarray, np.ndarray, np.ndarray, list | None]:
    """JointState messages' (CDR bytes) stamps (n,) s and positions of ``joint_names`` (n, m)
    m, and, if ``with_efforts``, each message's efforts of those joints ((m,) newtons, or None
    as :func:`.adapters.joint_state_efforts` says); with ``ok`` (n,) first (see the module
    docstring)."""
    n, m = len(datas), len(joint_names)
    none = (np.zeros(n, dtype=bool), np.zeros(n), np.zeros((n, m)), None)
    first = datas[0]
    try:
        msg = decode_joint_state(first)
    except CdrError:
        return none
    names = msg.name
    if bytes(first[:2]) != LITTLE or len(names) != len(msg.position) or len(set(names)) != len(names):
        return none
    if not set(joint_names) <= set(names) or (with_efforts and len(msg.effort) not in (0, len(names))):
        return none
    blocks, end, layout = _joint_state_layout(first)
    if end + 4 > len(first):
        return none  # cut short: the one-message path judges
    rows, ok = _stacked(datas, layout)
    stamps, ok_stamp = _stamps(rows)
    columns = [names.index(j) for j in joint_names]
    lengths = _doubles(rows, 4 + blocks[0][1], blocks[0][0])[:, columns]
    ok &= ok_stamp & np.isfinite(lengths).all(axis=1)
    efforts = None
    if with_efforts:
        count, start = blocks[2]
        if count == 0:
            efforts = [None] * n
        else:
            values = _doubles(rows, 4 + start, count)[:, columns]
            finite = np.isfinite(values).all(axis=1)
            efforts = [v if f else None for v, f in zip(values, finite)]
    return ok, stamps, lengths, efforts


def imu_tilt_arrays(
    datas: Sequence,
    axes: Sequence,
    *,
    quaternion_tolerance: float = 1e-3,
    min_gravity: float = 0.1 * STANDARD_GRAVITY,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Imu messages' (CDR bytes) stamps (n,) s and the tilt (radians) of each sensor axis of
    ``axes`` (n, len(axes)), as :func:`.adapters.imu_tilt` computes them; ``ok`` (n,) first."""
    n = len(datas)
    first = datas[0]
    none = (np.zeros(n, dtype=bool), np.zeros(n), np.zeros((n, len(axes))))
    try:
        decode_imu(first)
    except CdrError:
        return none
    if bytes(first[:2]) != LITTLE:
        return none
    frame = 12 + _u32(first, 8)  # where the frame id ends (after the encapsulation header)
    pos = frame + (-frame & 7)
    if pos + 8 * 37 > len(first) - 4:
        return none  # cut short: the one-message path judges (bytes after the values are not read)
    layout = np.zeros(len(first), dtype=bool)
    layout[:2] = layout[12 : 4 + frame] = True  # the encapsulation, the frame id's length and bytes
    rows, ok = _stacked(datas, layout)
    stamps, ok_stamp = _stamps(rows)
    v = _doubles(rows, 4 + pos, 37)
    x, y, z, w = v[:, 0], v[:, 1], v[:, 2], v[:, 3]
    f_x, f_y, f_z = v[:, 25], v[:, 26], v[:, 27]
    oriented = v[:, 4] != -1.0
    with np.errstate(all="ignore"):
        q_norm = np.sqrt(x * x + y * y + z * z + w * w)
        x, y, z, w = x / q_norm, y / q_norm, z / q_norm, w / q_norm
        f_norm = np.sqrt(f_x * f_x + f_y * f_y + f_z * f_z)
        good_q = np.isfinite(q_norm) & (np.abs(q_norm - 1.0) <= quaternion_tolerance)
        good_f = (v[:, 28] != -1.0) & np.isfinite(f_norm) & (f_norm >= min_gravity)
        ok &= ok_stamp & np.where(oriented, good_q, good_f)
        tilts = np.empty((n, len(axes)))
        for a, axis in enumerate(axes):
            ex, ey, ez = _axis(axis)
            # the orientation's bottom row along the axis, or the specific force's component (adapters.imu_tilt)
            up_q = ex * 2 * (x * z - y * w) + ey * 2 * (y * z + x * w) + ez * (1 - 2 * (x * x + y * y))
            up_f = (ex * f_x + ey * f_y + ez * f_z) / f_norm
            up = np.where(oriented, up_q, up_f)
            # clipped to [-1, 1] as the one-message path clips (a message read here has a finite up), 0 where not read
            tilts[:, a] = list(map(math.asin, np.clip(np.where(ok, up, 0.0), -1.0, 1.0).tolist()))
    return ok, stamps, tilts
