"""The change test's statistics of every group in one pass (the groups' bases side by side,
one solve per group size) are the former pass per group's: the same largest ratio, statistic
and group at every rest pose, with and without a change, on the paper robot's groups."""

import numpy as np
import pytest

from cable_calibration.model.geometry import FrameConvention
from cable_calibration.model.paper_robot import true_geometry
from cable_calibration.online.change_detection import ChangeDetector, ChangeSettings

CONVENTION = FrameConvention()


def _former_test(detector: ChangeDetector) -> tuple[float, float, int]:
    """The former algorithm: each group's statistics in turn, the best ratio kept."""
    _, _, z, f = detector._arrays(clip=True)
    s, info, cross = detector._suffix(f, z)
    valid = (len(z) - np.arange(len(z))) >= detector.settings.min_poses
    best = (0.0, 0.0, 0)
    for gi, group in enumerate(detector.groups):
        t = detector._statistics(s[valid], info[valid], cross[valid], group.basis)
        k = int(np.argmax(t))
        if t[k] / detector.thresholds[gi] > best[0]:
            best = (float(t[k] / detector.thresholds[gi]), float(t[k]), gi)
    return best


@pytest.mark.parametrize("changed", [None, 3, -1])
def test_every_group_at_once_is_each_group_in_turn(changed):
    rng = np.random.default_rng(7)
    geometry = true_geometry()
    detector = ChangeDetector(ChangeSettings(), CONVENTION, geometry.layout)
    p = detector.n_free
    root = 1e-4 * rng.normal(size=(p, p))
    detector.arm(geometry, root @ root.T)
    theta = geometry.to_vector()[CONVENTION.free(geometry.layout)]
    compared = 0
    for k in range(70):
        f = rng.normal(size=(2, p))
        z = rng.normal(size=2)
        if changed is not None and k >= 40:  # a change of one group from pose 40 on
            z = z + f @ (detector.groups[changed].basis @ np.full(detector.groups[changed].size, 2.0))
        detector._memory.append((float(k), float(k) + 0.5, z, f, theta))
        if len(detector) < detector.settings.min_poses:
            continue
        ratio, statistic, group = detector._test()
        want = _former_test(detector)
        assert group == want[2]
        assert ratio == pytest.approx(want[0], rel=1e-9) and statistic == pytest.approx(want[1], rel=1e-9)
        compared += 1
    assert compared > 60
    if changed is not None:  # the change shows, or this test proves little
        assert detector._test()[0] > 1.0
