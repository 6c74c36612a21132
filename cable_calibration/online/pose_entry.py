"""A new rest pose made a window entry, at the geometry in use.

The pose of the platform (position of B in A, metres; rotation B to A) is solved from the
pose's readings, started from the window member whose readings are closest (the same
assembly mode) or from home; a pose that does not hang below the base is the wrong assembly
mode and is refused. Elastic cables take their stretch at that pose (:mod:`.stretch_source`).
The entry carries the pose's information factor (:func:`~..estimation.observability.information_factors`,
over the convention's free parameters) weighted by the noise the last fit's residuals showed,
and, when the change detector listens, its projected residual (what it tells about the
geometry once its own pose is eliminated).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from ..estimation.noise_components import scaled_sigmas
from ..estimation.observability import information_factors, projected_residuals
from ..model.geometry import Geometry
from ..model.kinematics import hangs_below_base
from ..model.pose_refinement import refine_with_model
from ..model.sparse_model import ModelPoint, with_geometry_jacobian
from .rest_poses import RestPose, observations_of
from .stretch_source import StretchSource
from .window import PoseWindow, WindowEntry


@dataclass(frozen=True)
class PoseEntry:
    """A rest pose solved at ``geometry``: its window ``entry`` and, when asked for, its
    normalized projected residual ``z`` (R - 6,) for the change test (None otherwise)."""

    entry: WindowEntry
    z: np.ndarray | None


class SolveModel(NamedTuple):
    """The pose-only measurement model (:class:`~..model.sparse_model.ModelPoint`, rigid
    cables) a pose solve evaluated at the pose it found (``position`` (3,), ``rotation``
    (3, 3): the arrays the window entry holds) under ``geometry``."""

    geometry: Geometry
    position: np.ndarray
    rotation: np.ndarray
    model: ModelPoint

    def at(self, geometry: Geometry, position: np.ndarray, rotation: np.ndarray) -> ModelPoint | None:
        """The model if it is that of these very objects (the geometry and the entry's arrays,
        which a fit replaces rather than overwrites), else None."""
        same = geometry is self.geometry and position is self.position and rotation is self.rotation
        return self.model if same else None


class Start(NamedTuple):
    """Where a pose solve starts: ``position`` (3,), ``rotation`` (3, 3) and, if kept, the
    model evaluated there (:class:`SolveModel`)."""

    position: np.ndarray
    rotation: np.ndarray
    solve_model: SolveModel | None = None


def nearest_start(window: PoseWindow, pose: RestPose, home) -> Start | tuple[np.ndarray, np.ndarray]:
    """Where to start the pose solve: the pose of the ``window`` member whose readings are
    closest to ``pose``'s (the same assembly mode, :meth:`~.window.PoseWindow.nearest`), with
    the model its solve evaluated there (a :class:`Start`), else ``home`` (p (3,), R (3, 3))."""
    near = window.nearest(pose)
    return home if near is None else Start(near.position, near.rotation, near.solve_model)


def pose_entry(
    pose: RestPose,
    geometry: Geometry,
    start,
    stretch: StretchSource,
    noise_factors: np.ndarray,
    free: np.ndarray,
    with_residual: bool,
) -> PoseEntry | None:
    """``pose`` solved at ``geometry`` from ``start`` (p, R), or None if it hangs in the wrong
    assembly mode; ``noise_factors`` (one per noise group of its sensors) weigh it as the window's
    members are; ``free``: the parameters of the factor; ``with_residual``: also its
    projected residual (the change detector listens)."""
    obs = observations_of([pose], geometry.sensors)
    kept = getattr(start, "solve_model", None)  # (the model at the start: its evaluation saved)
    model0 = None if kept is None or obs.stretch is not None else kept.at(geometry, start[0], start[1])
    # A start for the joint fit, not the final pose: a loose tolerance is plenty, and a step
    # promising less than it is not tried (the evaluation that would only confirm it saved).
    position, rotation, _, model = refine_with_model(
        geometry, obs, start[0], start[1], rtol=1e-6, max_iterations=30, skip_small_steps=True, model0=model0
    )
    p0, r0 = position[0], rotation[0]  # the entry's arrays (a kept model is found by their identity)
    solve_model = None if model is None or obs.stretch is not None else SolveModel(geometry, p0, r0, model)
    # Tensions under a geometry still centimetres off are not a safe test (legitimate
    # poses come out slightly negative); the assembly mode is.
    if not hangs_below_base(geometry, position, rotation)[0]:
        return None
    if stretch.elastic:  # the stretch at the solved pose: the solve's model is not the factor's
        pose = stretch.apply(pose, geometry, position, rotation)
        obs = observations_of([pose], geometry.sensors)
        model = None
    if model is not None:  # the solve's last evaluation, its geometry Jacobian added
        model = with_geometry_jacobian(geometry, model, position, rotation, obs.inv_stretch)
    sigmas = scaled_sigmas(obs, noise_factors)
    z = None
    if with_residual:
        z, factor = projected_residuals(geometry, position, rotation, obs.values, sigmas, obs.stretch, free, model)
        z = z[0]
    else:
        factor = information_factors(geometry, position, rotation, sigmas, obs.stretch, model, free)
    return PoseEntry(WindowEntry(pose, p0, r0, factor[0], solve_model), z)
