"""A dwell's robust average: each channel's samples cleaned of outliers by median and MAD, all
channels (columns) at once, for :mod:`.rest_poses`.

The scale is floored at half the noise and at one count of the readings' resolution: counted
readings at rest mostly repeat one count (MAD 0), and the neighbouring count is not an
outlier. Where the count is not configured but a column takes few distinct values, their
smallest spacing (the count the readings show, :func:`apparent_counts`) floors it the same
way.
"""

from __future__ import annotations

import numpy as np

QUANTIZED_SHARE = 0.25  # a column with fewer distinct values than this share of its samples is counted
MAD_TO_SD = 1.4826  # a normal's standard deviation per unit of its median absolute deviation


def apparent_counts(values: np.ndarray) -> np.ndarray:
    """Per column of ``values`` (n, k): the smallest spacing between its distinct values when
    they are few (counted readings), else 0. (NaNs count as one distinct value and make the
    spacing NaN, as :func:`numpy.unique` and :func:`numpy.diff` of the distinct values would.)"""
    ordered = np.sort(values, axis=0)  # NaNs last
    steps = np.diff(ordered, axis=0)
    rises = steps > 0.0  # between distinct neighbours (a step to a NaN is none)
    has_nan = np.isnan(ordered[-1])
    distinct = 1 + rises.sum(axis=0) + (has_nan & ~np.isnan(ordered[0]))
    counted = (distinct > 1) & (distinct <= QUANTIZED_SHARE * len(values))
    if not counted.any():
        return np.zeros(values.shape[1:])  # the usual case (readings not counted): no spacing to find
    spacing = np.where(has_nan, np.nan, np.min(np.where(rises, steps, np.inf), axis=0, initial=np.inf))
    return np.where(counted, spacing, 0.0)


def column_median(values: np.ndarray) -> np.ndarray:
    """``np.median(values, axis=0)`` to the last bit, without its general machinery when
    ``values`` is (n, k) or (n,) with n > 0: the middle one, or the mean of the middle two, of each
    column partitioned; NaN where a column has one."""
    n = len(values)
    if values.ndim == 1 and n:
        return column_median(values[:, None])[0]
    if values.ndim != 2 or n == 0:
        return np.median(values, axis=0)
    middle = [n // 2 - 1, n // 2] if n % 2 == 0 else [n // 2]
    part = np.partition(values, middle + [n - 1], axis=0)  # the last: each column's NaN, if any
    median = part[middle[0]] if n % 2 else (part[middle[0]] + part[middle[1]]) / 2.0
    return np.where(np.isnan(part[-1]), np.nan, median)


def robust_mean(values: np.ndarray, noise: float, threshold: float, resolution: float = 0.0):
    """Mean, spread, kept count, MAD and kept mask of ``values`` (n, k) per column after
    dropping samples more than ``threshold`` robust deviations from the median (see the module
    docstring for the scale's floors: half the ``noise``, one count of ``resolution``, the
    apparent count where none is configured). Units of the values."""
    median = column_median(values)
    deviation = np.abs(values - median)
    mad = MAD_TO_SD * column_median(deviation)
    scale = np.maximum(mad, max(0.5 * noise, resolution))
    if resolution <= 0.0 and values.ndim == 2:
        scale = np.maximum(scale, apparent_counts(values))
    keep = deviation <= threshold * scale
    count = keep.sum(axis=0)
    mean = np.where(count > 0, np.sum(np.where(keep, values, 0.0), axis=0) / np.maximum(count, 1), median)
    var = np.sum(np.where(keep, (values - mean) ** 2, 0.0), axis=0) / np.maximum(count - 1, 1)
    return mean, np.sqrt(var), count, mad, keep
