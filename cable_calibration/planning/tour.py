"""A short tour through a campaign's poses.

A cable robot moves by winding its cables, each winch at its own speed: the time of a move
is about the largest change of a cable length. So the distance between two poses is the
largest difference of their encoder readings (metres), and the tour starts at the pose
nearest the start (the home pose), goes on to the nearest pose not yet visited, and is then
shortened by 2-opt moves (reversing a stretch of the tour while that makes it shorter) until
none helps. An open path: the robot need not come back.
"""

from __future__ import annotations

import numpy as np


def tour_length(readings: np.ndarray, start: np.ndarray) -> float:
    """The length (metres) of the path from the readings ``start`` (m,) through ``readings``
    (N, m) in their order: the sum over its moves of the largest cable-length change."""
    points = np.vstack([np.asarray(start, dtype=float)[None], np.asarray(readings, dtype=float)])
    return float(np.sum(np.max(np.abs(np.diff(points, axis=0)), axis=1)))


def tour(readings: np.ndarray, start: np.ndarray) -> np.ndarray:
    """The order (N,) to visit the poses whose encoder readings are ``readings`` (N, m),
    starting from the readings ``start`` (m,)."""
    readings = np.asarray(readings, dtype=float)
    n = len(readings)
    points = np.vstack([np.asarray(start, dtype=float)[None], readings])  # 0: the start
    distance = np.max(np.abs(points[:, None, :] - points[None, :, :]), axis=2)
    order, left = [0], set(range(1, n + 1))
    while left:
        nearest = min(left, key=lambda j: distance[order[-1], j])
        order.append(nearest)
        left.remove(nearest)
    improved = True
    while improved:
        improved = False
        for i in range(1, n):
            for j in range(i + 1, n + 1):
                # Reverse order[i..j]: the edges (i-1, i) and (j, j+1) become (i-1, j) and (i, j+1).
                a, b = order[i - 1], order[i]
                c, d = order[j], order[j + 1] if j + 1 <= n else None
                before = distance[a, b] + (distance[c, d] if d is not None else 0.0)
                after = distance[a, c] + (distance[b, d] if d is not None else 0.0)
                if after < before - 1e-12:
                    order[i : j + 1] = order[i : j + 1][::-1]
                    improved = True
    return np.array(order[1:]) - 1
