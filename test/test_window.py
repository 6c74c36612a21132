import numpy as np
import pytest

from cable_calibration.online.rest_poses import RestPose
from cable_calibration.online.window import PoseWindow, WindowEntry


def _entry(rng, end, factor=None, readings=None):
    pose = RestPose(
        start=end - 0.5,
        end=end,
        readings=rng.normal(size=6) if readings is None else readings,
        tilts=rng.normal(size=2),
        sigma_readings=np.full(6, 1e-6),
        sigma_tilts=np.full(2, 1e-6),
        n_lengths=100,
        n_tilts=(100, 100),
    )
    return WindowEntry(pose, np.zeros(3), np.eye(3), rng.normal(size=(2, 4)) if factor is None else factor)


def _logdet(window):
    f = np.array([e.factor for e in window.entries])
    return np.linalg.slogdet(np.einsum("nki,nkj->ij", f, f))[1]


def test_fills_then_exchanges_only_for_a_gain(rng):
    window = PoseWindow(size=6, max_age=1e9)
    for i in range(6):
        assert window.offer(_entry(rng, float(i))) == (True, "added")
    before = _logdet(window)
    weak = _entry(rng, 10.0, factor=1e-6 * rng.normal(size=(2, 4)))
    assert window.offer(weak) == (False, "no_gain")
    strong = _entry(rng, 11.0, factor=10.0 * rng.normal(size=(2, 4)))
    assert window.offer(strong) == (True, "exchanged")
    assert len(window) == 6 and _logdet(window) > before
    assert any(e is strong for e in window.entries)


def test_duplicates_are_refused(rng):
    window = PoseWindow(size=6, max_age=1e9)
    first = _entry(rng, 1.0)
    window.offer(first)
    again = WindowEntry(first.pose, first.position, first.rotation, first.factor)
    assert window.offer(again) == (False, "duplicate")
    # The same span of stamps played again, read slightly differently (a lost sample): still a repeat.
    overlapping = _entry(rng, first.pose.end + 0.2)
    assert window.offer(overlapping) == (False, "duplicate")
    assert window.offer(_entry(rng, first.pose.end + 2.5)) == (True, "added")


def test_old_poses_age_out(rng):
    window = PoseWindow(size=10, max_age=100.0)
    for t in (0.0, 50.0, 120.0):
        window.offer(_entry(rng, t))
    assert window.age_out(140.0) == 1
    assert sorted(e.pose.end for e in window.entries) == [50.0, 120.0]
    assert window.indices() is not None


def test_bad_size():
    with pytest.raises(ValueError):
        PoseWindow(size=0, max_age=1.0)
