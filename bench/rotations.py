"""Benchmark: our SO(3) logarithm against scipy's, and scipy's exponential against Rodrigues'
formula written out, for batches of N rotations (what the pose solver and the accuracy
metric pass).

Prints, for N = 1, 100 and 10,000, the time per call of each and the ratio (how many times
the slower one takes). Usage: python bench/rotations.py
"""

from __future__ import annotations

import timeit

import numpy as np
from scipy.spatial.transform import Rotation

from cable_calibration.model.rotations import log_so3


def rodrigues(w: np.ndarray) -> np.ndarray:
    """exp of rotation vectors (N, 3) written out (what the model had before scipy)."""
    theta = np.linalg.norm(w, axis=-1)[..., None, None]
    k = np.zeros(w.shape[:-1] + (3, 3))
    k[..., 0, 1], k[..., 0, 2], k[..., 1, 2] = -w[..., 2], w[..., 1], -w[..., 0]
    k -= np.swapaxes(k, -1, -2)
    small = theta < 1e-8
    safe = np.where(small, 1.0, theta)
    a = np.where(small, 1.0 - theta**2 / 6.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - theta**2 / 24.0, (1.0 - np.cos(safe)) / safe**2)
    return np.eye(3) + a * k + b * (k @ k)


def per_call_us(fun, n: int) -> float:
    number = max(20, 20_000 // n)
    return min(timeit.repeat(fun, number=number, repeat=5)) / number * 1e6


def main() -> None:
    rng = np.random.default_rng(0)
    for n in (1, 100, 10_000):
        w = rng.normal(size=(n, 3))
        rot = Rotation.from_rotvec(w).as_matrix()
        assert np.allclose(rodrigues(w), rot, atol=1e-12) and np.allclose(
            log_so3(rot), Rotation.from_matrix(rot).as_rotvec(), atol=1e-8
        )
        exp_scipy = per_call_us(lambda: Rotation.from_rotvec(w).as_matrix(), n)
        exp_ours = per_call_us(lambda: rodrigues(w), n)
        log_scipy = per_call_us(lambda: Rotation.from_matrix(rot).as_rotvec(), n)
        log_ours = per_call_us(lambda: log_so3(rot), n)
        print(
            f"N={n:>6}: exp scipy {exp_scipy:8.1f} us, Rodrigues {exp_ours:8.1f} us (scipy "
            f"{exp_ours / exp_scipy:4.1f} x faster); "
            f"log ours {log_ours:8.1f} us, scipy {log_scipy:8.1f} us (ours {log_scipy / log_ours:4.1f} x faster)"
        )


if __name__ == "__main__":
    main()
