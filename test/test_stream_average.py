"""The other streams' statistics taken together (:mod:`cable_calibration.online.stream_average`)
are each stream's alone to the last bit: one-channel streams of one length side by side, a
stream of several channels and streams of other lengths on their own; noisy, counted and
outlying samples, uneven stamps."""

import numpy as np
import pytest

from cable_calibration.online.dwell_average import robust_average
from cable_calibration.online.dwell_noise import lag_sums
from cable_calibration.online.stream_average import stream_statistics


def _alone(block, noise, threshold):
    stamps, values = block
    mean, count, mad, keep = robust_average(values, noise, threshold)
    return mean, count, mad, lag_sums(values, keep, mean, stamps, count)


def _block(rng, n, channels=1, counted=False):
    stamps = np.cumsum(rng.uniform(0.008, 0.012, n)) + rng.uniform(0, 5)
    stamps[rng.integers(1, n)] += 0.05 if n > 2 else 0.0  # a hole: one uneven step
    values = rng.uniform(-0.2, 0.2, channels) + 2e-5 * rng.standard_normal((n, channels))
    if counted:
        values = np.round(values / 3e-5) * 3e-5  # few distinct values: the apparent count
    values[rng.integers(0, n)] += 1e-3  # an outlier
    return stamps, values


@pytest.mark.parametrize("n", [2, 3, 57, 128, 129, 300])
def test_streams_together_are_each_stream_alone(n):
    rng = np.random.default_rng(n)
    blocks = [
        _block(rng, n),
        _block(rng, n, counted=True),
        None,  # a silent stream
        _block(rng, n, channels=3),  # several channels: alone
        _block(rng, n + 1),  # another length: alone
        _block(rng, n),
    ]
    noises = [1.7e-5, 2e-5, 1e-5, 1e-4, 1.7e-5, 3e-5]
    got = stream_statistics(blocks, noises, 5.0)
    assert got[2] is None
    for block, noise, stats in zip(blocks, noises, got):
        if block is None:
            continue
        want = _alone(block, noise, 5.0)
        for a, b in zip([*stats[:3], *stats[3]], [*want[:3], *want[3]]):
            assert a.dtype == b.dtype and np.array_equal(a, b, equal_nan=True)
