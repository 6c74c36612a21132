"""A dwell's robust average: each channel's samples cleaned of outliers by median and MAD, all
channels (columns) at once, for :mod:`.rest_poses`.

The scale is floored at half the noise and at one count of the readings' resolution: counted
readings at rest mostly repeat one count (MAD 0), and the neighbouring count is not an
outlier. Where the count is not configured but a column takes few distinct values, their
smallest spacing (the count the readings show, :func:`apparent_counts`) floors it the same
way.
"""

from __future__ import annotations

import math

import numpy as np

QUANTIZED_SHARE = 0.25  # a column with fewer distinct values than this share of its samples is counted
MAD_TO_SD = 1.4826  # a normal's standard deviation per unit of its median absolute deviation


def apparent_counts(values: np.ndarray) -> np.ndarray:
    """Per column of ``values`` (n, k): the smallest spacing between its distinct values when
    they are few (counted readings), else 0. (NaNs count as one distinct value and make the
    spacing NaN, as :func:`numpy.unique` and :func:`numpy.diff` of the distinct values would.)"""
    spacing = _apparent_counts_of_sorted(np.sort(values, axis=0))
    return np.zeros(values.shape[1:]) if spacing is None else spacing


def _apparent_counts_of_sorted(ordered: np.ndarray) -> np.ndarray | None:
    """:func:`apparent_counts` of values (n, k) already sorted per column (NaNs last); None
    where no column is counted (every spacing 0)."""
    steps = ordered[1:] - ordered[:-1]
    rises = steps > 0.0  # between distinct neighbours (a step to a NaN is none)
    rising = np.add.reduce(rises, axis=0)
    few = QUANTIZED_SHARE * len(ordered)
    if rising.size and 1 + least_count(rising) > few:  # every column has more distinct values than few: none counted
        return None  # the usual case (readings not counted): no spacing to find
    has_nan = np.isnan(ordered[-1])
    distinct = 1 + rising + (has_nan & ~np.isnan(ordered[0]))
    counted = (distinct > 1) & (distinct <= few)
    if not counted.any():
        return None
    spacing = np.where(has_nan, np.nan, np.min(np.where(rises, steps, np.inf), axis=0, initial=np.inf))
    return np.where(counted, spacing, 0.0)


def column_median(values: np.ndarray) -> np.ndarray:
    """``np.median(values, axis=0)`` to the last bit, without its general machinery when
    ``values`` is (n, k) or (n,) with n > 0: the middle one, or the mean of the middle two, of each
    column partitioned; NaN where a column has one."""
    n = len(values)
    if values.ndim > 2 or n == 0:
        return np.median(values, axis=0)
    middle = [n // 2 - 1, n // 2] if n % 2 == 0 else [n // 2]
    part = values.copy(order="K")  # (what np.partition does, without its wrapping)
    part.partition(middle + [n - 1], axis=0)  # the last: each column's NaN, if any
    return _middle(part, middle)


def _middle(part: np.ndarray, middle: list[int]) -> np.ndarray:
    """The median of each column of ``part`` (n, k) or (n,), partitioned at the ``middle``
    rows and at the last (or sorted): NaN where the last is."""
    median = part[middle[0]] if len(middle) == 1 else (part[middle[0]] + part[middle[1]]) / 2.0
    if part.ndim == 1:  # numpy scalars (a scalar for (n,), as np.median gives), without an array's calls
        return np.float64(np.nan) if np.isnan(part[-1]) else median
    if part.dtype == float and not math.isnan(sum(part[-1].tolist())):  # no NaN (the floats' sum would be one)
        return median  # (what np.where gives then, without its copy)
    return np.where(np.isnan(part[-1]), np.nan, median)


def robust_average(values: np.ndarray, noise: float | np.ndarray, threshold: float, resolution: float = 0.0):
    """Mean, kept count, MAD and kept mask of ``values`` (n, k) per column after dropping
    samples more than ``threshold`` robust deviations from the median (see the module
    docstring for the scale's floors: half the ``noise``, one count of ``resolution``, the
    apparent count where none is configured). Units of the values; ``noise`` one for every
    column or (k,) one a column. Every step runs down each column on its own: a column's
    figures are those it would have alone (to the last bit where it is contiguous alone and
    here, as in a column-major block: numpy sums a contiguous column pairwise)."""
    n = len(values)
    counts_apparent = resolution <= 0.0 and values.ndim == 2 and n > 0
    if counts_apparent:  # one sort gives the median and the apparent counts
        ordered = values.T.copy()  # each column a contiguous row: sorted in place, faster than down strided columns
        ordered.sort(axis=1)
        ordered = ordered.T
        median = _middle(ordered, [n // 2 - 1, n // 2] if n % 2 == 0 else [n // 2])
    else:
        median = column_median(values)
    deviation = values - median
    np.abs(deviation, out=deviation)  # (in place: no second array)
    mad = MAD_TO_SD * column_median(deviation)
    floor = np.maximum(0.5 * noise, resolution) if isinstance(noise, np.ndarray) else max(0.5 * noise, resolution)
    scale = np.maximum(mad, floor)
    if counts_apparent:
        spacing = _apparent_counts_of_sorted(ordered)
        # None counted: every spacing 0, of which a float64 scale (>= 0 or NaN) is the maximum
        # as it is; a scale of another dtype is promoted by that maximum, as it always was.
        if spacing is not None or scale.dtype != np.float64:
            scale = np.maximum(scale, np.zeros(ordered.shape[1:]) if spacing is None else spacing)
    keep = deviation <= threshold * scale
    count = np.add.reduce(keep, axis=0)
    total = np.add.reduce(np.where(keep, values, 0.0), axis=0)
    if n and least_count(count) > 0:
        mean = total / count
    else:  # a column with none kept keeps its median
        mean = np.where(count > 0, total / np.maximum(count, 1), median)
    return mean, count, mad, keep


def least_count(counts) -> int:
    """The least of ``counts`` (a few columns' counts, or one column's as a numpy scalar) by
    Python's ``min`` on their ints: the array's ``min`` costs several times more."""
    listed = counts.tolist()
    return min(listed) if isinstance(listed, list) else listed
