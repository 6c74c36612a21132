"""The robust averages and lag sums of a dwell's other streams (inclinometers, swivels, motion
capture), for :mod:`.rest_poses`.

Each stream's samples over a dwell's span are averaged (:func:`.dwell_average.robust_average`)
and summed for their noise (:func:`.dwell_noise.lag_sums`). Streams of one channel whose spans
hold as many samples (two inclinometers at one rate) go through together: their columns side by
side, each contiguous (a column-major block), so that every sort, partition, comparison and sum
runs down each column as it would on the column alone (numpy sums a contiguous column pairwise,
alone or beside others): the same numbers to the last bit, in half the numpy calls. A stream of
several channels keeps its own row-major block (its sums run row by row, as they always did).
"""

from __future__ import annotations

import numpy as np

from .dwell_average import robust_average
from .dwell_noise import lag_sums


def stream_statistics(blocks: list, noises: list[float], threshold: float) -> list:
    """For each stream k, its samples ``blocks[k]``: (stamps (n,) s, values (n, c) in its
    units), or None (no statistics); ``noises[k]`` its noise (units of its values),
    ``threshold`` the outlier cut (robust deviations). Returns per stream (mean (c,), kept
    count (c,), MAD (c,), lag sums: kept count, pairs, s0, s1, each (c,)), or None where its
    block is None."""
    groups: dict = {}  # one block's streams: one-channel streams of one length together, others alone
    for k, block in enumerate(blocks):
        if block is not None:
            groups.setdefault(("one channel", len(block[0])) if block[1].shape[1] == 1 else k, []).append(k)
    out: list = [None] * len(blocks)
    for streams in groups.values():
        stamps, values = _side_by_side([blocks[k] for k in streams])
        group_noises = [noises[k] for k in streams]  # one float when they agree (two inclinometers): the same floors
        noise = group_noises[0] if group_noises.count(group_noises[0]) == len(streams) else np.array(group_noises)
        mean, count, mad, keep = robust_average(values, noise, threshold)
        sums = lag_sums(values, keep, mean, stamps, count)
        first = 0
        for k in streams:
            columns = slice(first, first + blocks[k][1].shape[1])
            first = columns.stop
            out[k] = mean[columns], count[columns], mad[columns], tuple(x[columns] for x in sums)
    return out


def _side_by_side(blocks: list[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
    """One block as it is (stamps (n,), values (n, c)); several one-channel blocks of n samples
    as stamps and values (n, G) column-major (each column contiguous)."""
    if len(blocks) == 1:
        return blocks[0]
    g, n = len(blocks), len(blocks[0][0])
    stamps = np.concatenate([t for t, _ in blocks]).reshape(g, n).T
    return stamps, np.concatenate([v.ravel() for _, v in blocks]).reshape(g, n).T
