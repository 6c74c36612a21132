"""Elastic cables: the stretch factor of a cable under tension.

A cable of stiffness EA (newtons: Young's modulus times cross-section) and unstretched
length L_0 is ``L_0 (1 + T / EA)`` long under tension T (newtons). The encoder counts the
unstretched cable, so the model's reading is ``l / (1 + T / EA) - rho``
(:class:`~cable_calibration.model.measurement.Observations` ``stretch``). EA = 0 means a
rigid cable (factor 1).
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError


def check_stiffness(stiffness, n_cables: int) -> np.ndarray:
    """``stiffness`` as an (m,) array of EA values (newtons, 0 = rigid); raises
    :class:`InputError` for a wrong count, a negative or a non-finite value."""
    k = np.asarray(stiffness, dtype=float).ravel()
    if k.shape != (n_cables,):
        raise InputError(f"cable stiffness takes {n_cables} values (one per cable, N; 0 = rigid), got {k.size}")
    if not np.all(np.isfinite(k)) or np.any(k < 0):
        raise InputError(f"cable stiffness must be finite and >= 0 N (0 = rigid), got {k.tolist()}")
    return k


def stretch_factors(tensions: np.ndarray, stiffness: np.ndarray) -> np.ndarray:
    """``1 + T / EA`` per pose and cable (N, m) for tensions (N, m, newtons) and stiffness
    (m,, newtons; 0 = rigid: factor 1). A cable does not push: negative tensions count as 0."""
    t = np.asarray(tensions, dtype=float)
    k = check_stiffness(stiffness, t.shape[-1])
    if not np.all(np.isfinite(t)):
        raise InputError("cable tensions hold NaN or infinite values")
    safe = np.where(k > 0, k, 1.0)
    return 1.0 + np.where(k > 0, np.maximum(t, 0.0) / safe, 0.0)


def is_elastic(stiffness) -> bool:
    """Whether any cable stretches (a stiffness above 0)."""
    return stiffness is not None and bool(np.any(np.asarray(stiffness, dtype=float) > 0))
