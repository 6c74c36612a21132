"""Changes of the real robot while it works: the world side of change detection.

A :class:`RobotChange` says how the robot differs from its truth from rest pose ``at`` on
(0-based, in the order the robot visits them): a base anchor or platform point moved (a
bumped pulley post, a re-tied cable end), an encoder offset jumped (a re-tensioned cable), the
inclinometer block remounted (turned against the platform), and an encoder offset creeping
(a new polymer cable settling, so much per rest pose). Several changes of one recording are
applied in order, each on top of the ones before.

This is the world, not the estimator: a remount turns the sensors' frames against the
platform's body (the simulator then reads each sensor's tilt off its turned axis); the
estimator's model knows no "remount" and must explain it with what it has (frame B is the
inclinometers', so the platform points turn in it, and the biases move).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..model.geometry import N_CABLES, Geometry
from ..model.rotations import exp_so3


def _pairs(name: str, value, width: int) -> tuple:
    """((cable index, values...), ...) checked: indices 0..5, finite values."""
    out = []
    for item in value:
        index, rest = int(item[0]), np.asarray(item[1], dtype=float).reshape(-1)
        if not 0 <= index < N_CABLES or rest.size != width or not np.all(np.isfinite(rest)):
            raise InputError(
                f"{name}: each entry is (cable index 0..{N_CABLES - 1}, {width} finite value(s)), got {item!r}"
            )
        out.append((index, tuple(rest.tolist()) if width > 1 else float(rest[0])))
    return tuple(out)


@dataclass(frozen=True)
class RobotChange:
    """A change from rest pose ``at`` on. ``base_shift`` and ``platform_shift``: ((cable
    index, (dx, dy, dz) metres), ...), in frame A and in the platform's body frame (B as it
    was). ``offset_jump``: ((cable index, metres), ...): the true length for a reading grows
    by that much. ``inclinometer_turn`` (3,): rotation vector (rad) of the inclinometer block
    against the platform's body, in B. ``offset_creep``: ((cable index, metres per rest
    pose), ...), growing from pose ``at`` on (0 at ``at``)."""

    at: int
    base_shift: tuple = ()
    platform_shift: tuple = ()
    offset_jump: tuple = ()
    inclinometer_turn: tuple[float, float, float] = (0.0, 0.0, 0.0)
    offset_creep: tuple = ()

    def __post_init__(self) -> None:
        if int(self.at) != self.at or self.at < 0:
            raise InputError(f"a change starts at a rest pose index >= 0, got {self.at!r}")
        object.__setattr__(self, "base_shift", _pairs("base_shift", self.base_shift, 3))
        object.__setattr__(self, "platform_shift", _pairs("platform_shift", self.platform_shift, 3))
        object.__setattr__(self, "offset_jump", _pairs("offset_jump", self.offset_jump, 1))
        object.__setattr__(self, "offset_creep", _pairs("offset_creep", self.offset_creep, 1))
        turn = np.asarray(self.inclinometer_turn, dtype=float)
        if turn.shape != (3,) or not np.all(np.isfinite(turn)):
            raise InputError(
                f"inclinometer_turn is a rotation vector of 3 finite values (rad), got {self.inclinometer_turn!r}"
            )
        object.__setattr__(self, "inclinometer_turn", tuple(turn.tolist()))

    def as_dict(self) -> dict:
        """Plain numbers and lists (a truth file's record of the change; cables 1-based)."""
        return {
            "at_rest_pose": int(self.at),
            "base_shift": [[i + 1, list(d)] for i, d in self.base_shift],
            "platform_shift": [[i + 1, list(d)] for i, d in self.platform_shift],
            "offset_jump": [[i + 1, d] for i, d in self.offset_jump],
            "inclinometer_turn": list(self.inclinometer_turn),
            "offset_creep": [[i + 1, d] for i, d in self.offset_creep],
        }

    def apply(self, geometry: Geometry, mount: np.ndarray, pose_index: int) -> tuple[Geometry, np.ndarray]:
        """The robot at rest pose ``pose_index`` after this change, from ``geometry`` and the
        inclinometer block's ``mount`` (3, 3; block to platform body) before it."""
        if pose_index < self.at:
            return geometry, mount
        base, platform, offsets = geometry.base.copy(), geometry.platform.copy(), geometry.offsets.copy()
        for i, d in self.base_shift:
            base[i] += d
        for i, d in self.platform_shift:
            platform[i] += d
        for i, d in self.offset_jump:
            offsets[i] += d
        for i, rate in self.offset_creep:
            offsets[i] += rate * (pose_index - self.at)
        turned = mount @ exp_so3(np.asarray(self.inclinometer_turn))
        return geometry.replace(base=base, platform=platform, offsets=offsets), turned


@dataclass(frozen=True)
class World:
    """The real robot over a recording: ``truth`` and the changes to it."""

    truth: Geometry
    changes: tuple[RobotChange, ...] = ()

    def at(self, pose_index: int) -> tuple[Geometry, np.ndarray]:
        """Geometry (frame A, and the platform's body frame for the points) and inclinometer
        block mount (3, 3; block to body: the sensors' frames are ``R @ mount`` times each
        sensor's own turn) at rest pose ``pose_index``."""
        geometry, mount = self.truth, np.eye(3)
        for change in self.changes:
            geometry, mount = change.apply(geometry, mount, pose_index)
        return geometry, mount

    def as_identified(self, pose_index: int) -> tuple[Geometry, np.ndarray]:
        """The robot at rest pose ``pose_index`` as the estimator describes it, frame B being
        the inclinometers': the geometry with the platform points in the block's frame
        (``mount^T b``), and the ``mount`` that turns a body rotation R into that frame's
        (``R @ mount``)."""
        geometry, mount = self.at(pose_index)
        return geometry.replace(platform=geometry.platform @ mount), mount

    @property
    def changing(self) -> bool:
        return bool(self.changes)
