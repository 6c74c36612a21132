"""Where the loop takes a rest pose's cable tensions from, for the stretch of elastic cables.

``robot.cable_stiffness`` (EA per cable, newtons; 0 = rigid) makes a cable elastic: the
encoder counts its unstretched length, ``l = (q + rho)(1 + T / EA)``. The tension T of a
rest pose is, in order of preference:

1. the JointState ``effort`` of the cable, averaged over the dwell (force sensors);
2. for six cables, the static tensions holding the platform's weight (``robot.mass``,
   ``robot.center_of_mass``) at the pose solved with the current geometry (the statics of
   six cables determine them). A geometry centimetres off moves them by tens of percent on
   a robot the size of the paper's, so the calibrator computes them again with each
   installed geometry at its fitted poses;
3. otherwise none: the stretch cannot be modelled and the cables are treated as rigid, which
   :attr:`StretchSource.warning` says once.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from ..model.geometry import Geometry
from ..model.kinematics import cable_tensions
from ..model.robot import Physics
from ..model.stretch import check_stiffness, is_elastic, stretch_factors
from .rest_poses import RestPose


@dataclass
class StretchSource:
    """The stretch factors of rest poses of an ``n_cables`` robot with cable ``stiffness``
    (m,, newtons, 0 = rigid; None: every cable rigid) and the platform's ``physics``."""

    n_cables: int
    stiffness: np.ndarray | None = None
    physics: Physics = Physics()
    warning: str = ""
    counts: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.stiffness is not None:
            self.stiffness = check_stiffness(self.stiffness, self.n_cables)

    @property
    def elastic(self) -> bool:
        return is_elastic(self.stiffness)

    @property
    def from_statics(self) -> bool:
        """Whether poses without measured tensions take the statics' (six elastic cables)."""
        return self.elastic and self.n_cables == 6

    def _count(self, what: str) -> None:
        self.counts[what] = self.counts.get(what, 0) + 1

    def apply(self, pose: RestPose, geometry: Geometry, position: np.ndarray, rotation: np.ndarray) -> RestPose:
        """``pose`` with its stretch factors (unchanged for rigid cables, or where there are
        no tensions to model them with; see the module docstring)."""
        if not self.elastic:
            return pose
        if pose.tensions is not None:
            self._count("stretch_from_effort")
            return replace(pose, stretch=stretch_factors(pose.tensions[None], self.stiffness)[0])
        if self.n_cables == 6:
            t = cable_tensions(
                geometry,
                position,
                rotation,
                mass=self.physics.mass,
                center_of_mass=np.asarray(self.physics.center_of_mass),
            )
            if np.all(np.isfinite(t)):
                self._count("stretch_from_statics")
                return replace(pose, stretch=stretch_factors(t, self.stiffness)[0])
        self._count("stretch_not_modelled")
        if not self.warning:
            self.warning = (
                f"cannot model cable stretch: no tensions (JointState effort) for a robot of {self.n_cables} cables "
                "(its statics do not determine them); the cables are treated as rigid"
                if self.n_cables != 6
                else "cannot model cable stretch at a pose whose statics are singular; treated as rigid"
            )
        return pose
