"""A change of a simulated robot written as text, for the command line and a node's
parameter: ``KIND=VALUES[@T]``.

- ``base_shift=CABLE:DX,DY,DZ``: base anchor CABLE (1-based) moves by (DX, DY, DZ) m in A;
- ``platform_shift=CABLE:DX,DY,DZ``: platform point CABLE moves by that much in B;
- ``offset_jump=CABLE:D``: cable CABLE's encoder offset grows by D m (re-tensioned);
- ``inclinometer_turn=RX,RY,RZ``: the inclinometer block is remounted, turned by that
  rotation vector (rad, in B) against the platform's body.

``@T``: T seconds of simulated time after the start (none: at once). For any number of
cables; :class:`~.changes.RobotChange` is the same world's change by rest pose index.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..model.geometry import Geometry
from ..model.rotations import exp_so3

KINDS = {"base_shift": 3, "platform_shift": 3, "offset_jump": 1, "inclinometer_turn": 3}  # values after CABLE:
PER_CABLE = ("base_shift", "platform_shift", "offset_jump")


@dataclass(frozen=True)
class ChangeSpec:
    """One change: ``kind`` (see the module docstring), ``cable`` (0-based, None for a
    remount), ``values`` (m or rad), ``at`` (s after the start, None: at once), ``text``
    (as written)."""

    kind: str
    cable: int | None
    values: tuple[float, ...]
    at: float | None
    text: str

    def apply(self, geometry: Geometry, mount: np.ndarray) -> tuple[Geometry, np.ndarray]:
        """The robot after this change: its geometry and the inclinometer block's mount (3, 3;
        block to body) from those before it."""
        if self.cable is not None and self.cable >= geometry.n_cables:
            raise InputError(f"change {self.text!r}: the robot has {geometry.n_cables} cables")
        v = np.asarray(self.values, dtype=float)
        if self.kind == "inclinometer_turn":
            return geometry, np.asarray(mount) @ exp_so3(v)
        if self.kind == "offset_jump":
            offsets = geometry.offsets.copy()
            offsets[self.cable] += v[0]
            return geometry.replace(offsets=offsets), mount
        field = "base" if self.kind == "base_shift" else "platform"
        points = getattr(geometry, field).copy()
        points[self.cable] += v
        return geometry.replace(**{field: points}), mount


def parse_change(text: str) -> ChangeSpec:
    """The change ``text`` says (see the module docstring); :class:`InputError` saying what
    is expected otherwise."""
    expected = (
        f"expected KIND=VALUES[@T] with KIND one of {', '.join(KINDS)} "
        "(base_shift=5:0.004,0,0@300, offset_jump=2:0.002, inclinometer_turn=0.002,0,0), got "
    )
    body, _, at = text.strip().partition("@")
    kind, _, values = body.partition("=")
    kind = kind.strip()
    if kind not in KINDS or not values:
        raise InputError(expected + repr(text))
    cable = None
    if kind in PER_CABLE:
        number, _, values = values.partition(":")
        try:
            cable = int(number) - 1
        except ValueError:
            raise InputError(expected + repr(text)) from None
        if cable < 0:
            raise InputError(f"change {text!r}: cables are numbered from 1")
    try:
        numbers = tuple(float(v) for v in values.split(","))
        when = float(at) if at else None
    except ValueError:
        raise InputError(expected + repr(text)) from None
    if len(numbers) != KINDS[kind] or not np.all(np.isfinite(numbers)) or (when is not None and when < 0):
        raise InputError(expected + repr(text))
    return ChangeSpec(kind, cable, numbers, when, text.strip())
