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


def feed_extractor(extractor, events) -> tuple[list, dict]:
    """Feed ``events`` ((stamp s, kind, value): kind ``"l"`` for the cable lengths (m,),
    0 or 1 for that inclinometer's tilt, rad), in their order, to a rest-pose ``extractor``
    and flush it: the rest poses it completed, and its summary counts."""
    poses = []
    for ts, kind, value in events:
        poses += extractor.add_lengths(ts, value) if kind == "l" else extractor.add_tilt(kind, ts, value)
    poses += extractor.flush()
    return poses, extractor.summary()
