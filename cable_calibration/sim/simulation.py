"""Simulated calibration data, following the paper's procedure.

Random poses are drawn around the home pose, kept where every cable pulls (static
equilibrium under gravity with tensions within limits:
:func:`~cable_calibration.model.workspace_poses.sample_poses`, importable from here too),
measured by the true geometry with noise on both sensors, and the best-conditioned k are
selected.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model.geometry import FrameConvention, Geometry
from ..model.kinematics import encoder_readings
from ..model.robot import Noise, Physics, Workspace
from ..model.measurement import Observations
from ..model.sensors import SensorSet
from ..model.workspace_poses import sample_poses
from ..estimation.observability import information_factors, select_poses
from ..model.stretch import stretch_factors
from .sensor_world import dwell_readings, noisy_readings, sample_noise
from .world import World


def measure(
    geometry: Geometry,
    position: np.ndarray,
    rotation: np.ndarray,
    rng: np.random.Generator,
    noise: Noise = Noise(),
    samples: int = 1,
    world: World | None = None,
    tension_noise: float = 0.0,
    sensors: SensorSet | None = None,
) -> Observations:
    """Observations of these poses by ``sensors`` (default: ``geometry``'s), each reading with
    noise, the mean of ``samples`` sensor samples (so their standard deviation is the noise
    over sqrt(samples)); every other sensor reads with its own truth, ``geometry``'s values
    of its parameters (:func:`.sensor_world.dwell_readings`).

    ``world``: the real robot (pulleys, elastic cables, :mod:`.world`) measured instead of
    ``geometry``'s rigid point-anchor model; with elastic cables the observations carry the
    stretch factors of the tensions its force sensors measure (``tension_noise`` newtons of
    noise, over sqrt(samples)), for the stiffness the world has."""
    sensors = geometry.sensors if sensors is None else sensors
    if world is None:
        readings = encoder_readings(geometry, position, rotation)
    else:
        readings, tension = world.measure(position, rotation)
    seen = geometry.with_sensors(sensors)
    scale = 1.0 / np.sqrt(samples)
    parts = [(readings + rng.normal(0.0, noise.cable * scale, readings.shape), noise.cable * scale)]
    for sensor, values in zip(sensors.others, seen.sensor_values):
        clean, sd = dwell_readings(sensor, values, position, rotation, noise, seen)
        parts.append((noisy_readings(sensor, clean, sd * scale, rng), sd * scale))
    stretch = None
    if world is not None and world.elastic:
        measured = tension + rng.normal(0.0, tension_noise * scale, tension.shape) if tension_noise > 0 else tension
        stretch = stretch_factors(measured, world.stiffness)
    return Observations.from_parts(sensors, parts, stretch)


@dataclass(frozen=True)
class SimulatedData:
    """Observations of ``truth`` at the poses (``position``, ``rotation``) that made them."""

    truth: Geometry
    observations: Observations
    position: np.ndarray
    rotation: np.ndarray


def select_feasible_poses(
    truth: Geometry,
    model: Geometry,
    n_candidates: int,
    k: int,
    rng: np.random.Generator,
    *,
    workspace: Workspace = Workspace(),
    physics: Physics = Physics(),
    noise: Noise = Noise(),
    criterion: str = "d_optimal",
    free_indices: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The paper's steps 1-2: ``n_candidates`` feasible poses of the real robot ``truth``, and
    the ``k`` best for identification chosen with the ``model`` geometry (what the user knows:
    the nominal one) over ``free_indices`` (default: the default convention's free set), in
    the order they were chosen."""
    position, rotation = sample_poses(truth, max(n_candidates, k), rng, workspace, physics)
    if k >= len(position):
        return position, rotation
    sigmas = np.concatenate([np.full(s.rows, sample_noise(s, noise)) for s in model.sensors.all])
    free = FrameConvention().free(model.layout) if free_indices is None else np.asarray(free_indices)
    factors = information_factors(model, position, rotation, sigmas)[:, :, free]
    if factors.shape[1] == 1:  # (six cables, one inclinometer) a zero row adds no information
        factors = np.concatenate([factors, np.zeros_like(factors)], axis=1)
    chosen = select_poses(factors, k, criterion)
    return position[chosen], rotation[chosen]


def simulate_calibration(
    truth: Geometry,
    model: Geometry,
    n_candidates: int,
    k: int,
    rng: np.random.Generator,
    *,
    workspace: Workspace = Workspace(),
    physics: Physics = Physics(),
    noise: Noise = Noise(),
    samples: int = 1,
    criterion: str = "d_optimal",
    free_indices: np.ndarray | None = None,
    world: World | None = None,
) -> SimulatedData:
    """The paper's simulation: :func:`select_feasible_poses`, then measured with noise by the
    ``model``'s sensors (``world``: the real robot measured, see :func:`measure`)."""
    position, rotation = select_feasible_poses(
        truth,
        model,
        n_candidates,
        k,
        rng,
        workspace=workspace,
        physics=physics,
        noise=noise,
        criterion=criterion,
        free_indices=free_indices,
    )
    obs = measure(truth, position, rotation, rng, noise, samples, world, sensors=model.sensors)
    return SimulatedData(truth.with_sensors(model.sensors), obs, position, rotation)
