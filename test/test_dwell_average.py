"""The dwell's robust average (:mod:`cable_calibration.online.dwell_average`) is the former
algorithm to the last bit: the medians by partition against ``np.median``, the apparent counts
of all columns at once against ``np.unique`` column by column; on every stream of every dwell of
the bundled recordings and on edge cases (NaN, counted readings, one or two samples)."""

from pathlib import Path

import numpy as np
import pytest

from cable_calibration.intake.batch_decode import BatchDecoder
from cable_calibration.intake.router import MessageRouter
from cable_calibration.io.bag_reader import read_batches
from cable_calibration.io.settings import Settings
from cable_calibration.online import rest_poses, stream_average
from cable_calibration.online.calibrator import Calibrator
from cable_calibration.online.dwell_average import apparent_counts, column_median, robust_average

ROOT = Path(__file__).resolve().parents[1]


def _former_apparent_counts(values):
    """The former algorithm, column by column: the distinct values and their spacing."""
    out = np.zeros(values.shape[1])
    for c in range(values.shape[1]):
        distinct = np.unique(values[:, c])
        if 1 < len(distinct) <= 0.25 * len(values):
            out[c] = float(np.min(np.diff(distinct)))
    return out


def _former_robust_mean(values, noise, threshold, resolution=0.0):
    """The former algorithm (``np.median``, the column-by-column apparent counts)."""
    median = np.median(values, axis=0)
    mad = 1.4826 * np.median(np.abs(values - median), axis=0)
    scale = np.maximum(mad, max(0.5 * noise, resolution))
    if resolution <= 0.0 and values.ndim == 2:
        scale = np.maximum(scale, _former_apparent_counts(values))
    keep = np.abs(values - median) <= threshold * scale
    count = keep.sum(axis=0)
    mean = np.where(count > 0, np.sum(np.where(keep, values, 0.0), axis=0) / np.maximum(count, 1), median)
    return mean, count, mad, keep


def _assert_same(values, noise, threshold, resolution=0.0):
    got = robust_average(values, noise, threshold, resolution)
    if np.ndim(noise):  # streams side by side (stream_average), a noise each: each column as it would be alone
        for c, alone in enumerate(noise):
            want = _former_robust_mean(np.ascontiguousarray(values[:, c : c + 1]), alone, threshold, resolution)
            for a, b in zip(got, want):
                assert a.dtype == b.dtype and np.array_equal(a[..., c], b[..., 0], equal_nan=True)
        return
    want = _former_robust_mean(values, noise, threshold, resolution)
    for a, b in zip(got, want):
        assert a.dtype == b.dtype and np.array_equal(a, b, equal_nan=True)


def _dwell_inputs(robot: str, monkeypatch) -> list[tuple]:
    """Every robust average the extractor takes (robust_average: its cables, its streams) on the bundled recording of
    ``robot``."""
    settings = Settings.from_file(ROOT / "config" / f"{robot}_robot.yaml")
    router = MessageRouter(Calibrator(settings.calibrator_config()), settings)
    cal, decoder = router.calibrator, BatchDecoder(router)
    calls = []

    def recorded(values, *args):
        calls.append((values.copy(order="K"), *args))  # (a block of streams side by side: kept column-major)
        return robust_average(values, *args)

    monkeypatch.setattr(rest_poses, "robust_average", recorded)
    monkeypatch.setattr(stream_average, "robust_average", recorded)
    extractor = rest_poses.RestPoseExtractor(cal.config.rest, cal.sensors)
    for batch in read_batches(ROOT / "bags" / f"{robot}_robot", router.topics()):
        for (topic, _, _), sample in zip(batch, decoder.samples(batch)):
            if topic == router.length_topic:
                extractor.add_lengths(*sample)
            else:
                for k, value in sample[1]:
                    extractor.add_sample(k, sample[0], value)
    extractor.flush()
    return calls


@pytest.mark.parametrize("robot", ["paper", "eight_cable"])
def test_the_bundled_recordings_dwells_average_as_before(robot, monkeypatch):
    calls = _dwell_inputs(robot, monkeypatch)
    assert len(calls) > 100  # every dwell's cables and streams, or this test proves little
    for values, *args in calls:
        _assert_same(values, *args)


@pytest.mark.parametrize("n", [1, 2, 3, 130, 131])
def test_edge_cases_average_as_before(n):
    rng = np.random.default_rng(n)
    noisy = 2.0 + 1e-5 * rng.normal(size=(n, 4))
    counted = np.round(noisy / 2e-5) * 2e-5  # few distinct values: the apparent count floors the scale
    with_nan = counted.copy()
    with_nan[0, 0] = np.nan
    all_nan = noisy.copy()
    all_nan[:, 1] = np.nan
    for values in (noisy, counted, with_nan, all_nan, np.zeros((n, 2))):
        assert np.array_equal(column_median(values), np.median(values, axis=0), equal_nan=True)
        for column in values.T:  # (n,): a numpy scalar, as np.median's
            alone, reference = column_median(column), np.median(column)
            assert type(alone) is type(reference) and np.array_equal(alone, reference, equal_nan=True)
        assert np.array_equal(apparent_counts(values), _former_apparent_counts(values), equal_nan=True)
        _assert_same(values, 1e-5, 5.0)
        _assert_same(values, 1e-5, 5.0, resolution=2e-5)
    assert np.any(apparent_counts(counted) > 0) or n < 8  # the counted case is one, or this test proves little


def test_float32_samples_are_judged_on_a_float64_scale_and_one_column_counts():
    # The scale was always promoted to float64 by the counted spacings' maximum (zeros when none
    # is counted): a far sample at the float32-rounded threshold is judged against the float64
    # product, as before. A lone column (n,) gives its spacing as a numpy scalar.
    met = 0
    for a in np.linspace(0.1, 1, 500).astype(np.float32):
        values = np.array([0, 0, 0, 0, a, -a, a, -a, 0, 5], np.float32)[:, None]
        scale = robust_average(values, 0.0, 3.0)[2][0]  # the mad: the scale here (no floor)
        if float(np.float32(3.0) * scale) > 3.0 * float(scale):
            values[-1, 0] = np.float32(3.0) * scale  # beyond the float64 threshold, at the float32 one
            _, count, _, keep = robust_average(values, 0.0, 3.0)
            assert not keep[-1, 0] and count[0] == 9
            met += 1
    assert met > 0
    assert apparent_counts(np.arange(1.0, 9.0)) == 0.0
    assert apparent_counts(np.repeat([0.0, 0.5, 1.0], 10)) == 0.5
