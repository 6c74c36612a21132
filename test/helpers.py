"""Helpers shared by the tests (importable as ``helpers``: pytest puts test/ on sys.path)."""

from __future__ import annotations

import time

import numpy as np

from cable_calibration.model.pose_solver import apply_pose_increment


def wait_until(predicate, timeout: float, step: float = 0.1) -> bool:
    """Poll ``predicate()`` every ``step`` seconds until it is true (True) or ``timeout``
    seconds have passed (False)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(step)
    return False


def central_differences(f, x, h: float) -> np.ndarray:
    """The derivatives of ``f`` at ``x`` by central differences: for each element k of ``x``
    (a float or an array of any shape), ``(f(x + h e_k) - f(x - h e_k)) / (2 h)``, placed on
    trailing axes in the shape of ``x``: the result has shape ``f(x).shape + x.shape``. Every
    other element of ``x`` is passed unchanged, so an output that does not depend on element
    k differs by exactly 0."""
    x = np.asarray(x, dtype=float)
    out = None
    for k in np.ndindex(x.shape):
        step = np.zeros_like(x)
        step[k] = h
        derivative = (np.asarray(f(x + step)) - np.asarray(f(x - step))) / (2 * h)
        if out is None:
            out = np.empty(derivative.shape + x.shape)
        out[(...,) + k] = derivative
    return out


def pose_differences(f, position: np.ndarray, rotation: np.ndarray, h: float) -> np.ndarray:
    """The derivatives of ``f(position, rotation)`` by central differences with respect to
    the pose increment (6,; metres, then radians, as :func:`apply_pose_increment` applies
    it), the same increment applied to every pose (N, 3) and (N, 3, 3) at once: shape
    ``f(...).shape + (6,)``. For an ``f`` whose row n depends on pose n alone, row n is that
    pose's Jacobian."""

    def at(increment):
        return f(*apply_pose_increment(position, rotation, np.tile(increment, (len(position), 1))))

    return central_differences(at, np.zeros(6), h)


def assert_model_jacobians(geometry, position: np.ndarray, rotation: np.ndarray, residual) -> None:
    """The measurement model's Jacobians of ``geometry`` at the poses (N, 3), (N, 3, 3), by the
    pose increment and by every entry of the packed vector, against central differences of
    ``residual(values)`` (the residual of the model's values against fixed readings)."""
    from cable_calibration.model.measurement import dense_prediction
    from cable_calibration.model.sparse_model import model_point

    point = model_point(geometry, position, rotation)
    fd_pose = pose_differences(lambda p, r: residual(model_point(geometry, p, r).values), position, rotation, 1e-6)
    np.testing.assert_allclose(fd_pose, point.pose, rtol=0, atol=1e-7)
    fd = central_differences(
        lambda v: residual(model_point(geometry.with_vector(v), position, rotation).values), geometry.to_vector(), 1e-7
    )
    np.testing.assert_allclose(dense_prediction(point, geometry.layout).geometry, fd, rtol=0, atol=1e-6)


def feed_extractor(extractor, events) -> tuple[list, dict]:
    """Feed ``events`` ((stamp s, kind, value): kind ``"l"`` for the cable lengths (m,),
    0 or 1 for that inclinometer's tilt, rad), in their order, to a rest-pose ``extractor``
    and flush it: the rest poses it completed, and its summary counts."""
    poses = []
    for ts, kind, value in events:
        poses += extractor.add_lengths(ts, value) if kind == "l" else extractor.add_sample(kind, ts, value)
    poses += extractor.flush()
    return poses, extractor.summary()


# --- the paper's sensor set (cables and two inclinometers), as the tests build it ----------


def sensor_set(n_cables: int = 6, *, cable_noise=None, tilt_noise=None, cable_resolution=None, **inclinometers):
    """The cables and two inclinometers (``inclinometers``: their settings by field), with
    the noise settings given (None: the default)."""
    from dataclasses import replace

    from cable_calibration.model.sensors import default_sensors

    sensors = default_sensors(n_cables)
    cables = {"noise": cable_noise, "resolution": cable_resolution}
    cables = replace(sensors.cables, **{k: v for k, v in cables.items() if v is not None})
    if tilt_noise is not None:
        inclinometers["noise"] = tilt_noise
    return replace(sensors, cables=cables, others=(replace(sensors.others[0], **inclinometers),))


def with_sensor_settings(geometry, **inclinometers):
    """``geometry`` measured by its sensors with the inclinometers' settings changed."""
    from dataclasses import replace

    sensors = geometry.sensors
    others = tuple(replace(s, **inclinometers) if s.kind == "inclinometers" else s for s in sensors.others)
    return geometry.with_sensors(replace(sensors, others=others))


def observations(readings, tilts, sigma_readings, sigma_tilts, stretch=None):
    """Observations of m cables (the readings' columns) and two inclinometers."""
    from cable_calibration.model.measurement import Observations

    readings = np.asarray(readings, dtype=float)
    sensors = sensor_set(readings.shape[1]) if readings.ndim == 2 and readings.shape[1] >= 6 else sensor_set()
    return Observations.from_parts(sensors, ((readings, sigma_readings), (tilts, sigma_tilts)), stretch)


def rest_pose(
    start, end, readings, tilts, sigma_readings, sigma_tilts, n_lengths, n_tilts, tensions=None, stretch=None
):
    """A rest pose of m cables and two inclinometers, as the loop makes it."""
    from cable_calibration.online.rest_poses import RestPose

    readings = np.asarray(readings, dtype=float)
    m = len(readings)
    counts = np.concatenate([np.full(m, int(n_lengths)), np.asarray(n_tilts, dtype=int)])
    values = np.concatenate([readings, np.asarray(tilts, dtype=float)])
    sigmas = np.concatenate([np.broadcast_to(sigma_readings, (m,)), np.broadcast_to(sigma_tilts, (2,))])
    return RestPose(start, end, values, sigmas, counts, m, tensions, stretch)


def tilts_of(item) -> np.ndarray:
    """The inclinometers' readings of a rest pose (2,) or of observations (N, 2)."""
    if hasattr(item, "n_cables") and hasattr(item, "counts"):
        return item.values[item.n_cables :]
    return item.of("inclinometers")[0]


def sigma_tilts_of(item) -> np.ndarray:
    """Their standard deviations, as :func:`tilts_of`."""
    if hasattr(item, "n_cables") and hasattr(item, "counts"):
        return item.sigmas[item.n_cables :]
    return item.of("inclinometers")[1]


def n_tilts_of(pose) -> tuple[int, ...]:
    """The inclinometer samples a rest pose kept, per inclinometer."""
    return tuple(int(c) for c in pose.counts[pose.n_cables :])


def window_entry(rng, start, end, factor):
    """A window entry (:class:`~cable_calibration.online.window.WindowEntry`) of a rest pose of six
    cables and two inclinometers over ``start`` .. ``end`` (s), readings and tilts drawn from
    ``rng``, at the origin pose, with information factor ``factor`` (an array, or a callable
    drawing it after the pose's draws)."""
    from cable_calibration.online.window import WindowEntry

    pose = rest_pose(
        start=start,
        end=end,
        readings=rng.normal(size=6),
        tilts=rng.uniform(-0.2, 0.2, size=2),
        sigma_readings=np.full(6, 1e-6),
        sigma_tilts=np.full(2, 1e-6),
        n_lengths=100,
        n_tilts=(100, 100),
    )
    return WindowEntry(pose, np.zeros(3), np.eye(3), factor() if callable(factor) else factor)
