import numpy as np
import pytest

from cable_calibration.model import paper_robot
from cable_calibration.errors import GeometryError
from cable_calibration.model.geometry import (
    N_PARAMS,
    PARAM_NAMES,
    FrameConvention,
    Geometry,
    is_in_convention,
    param_index,
    to_convention,
)
from cable_calibration.model.kinematics import cable_lengths
from cable_calibration.model.measurement import tilts


def test_pack_unpack_round_trip(truth):
    vec = truth.to_vector()
    assert vec.shape == (N_PARAMS,)
    again = Geometry.from_vector(vec)
    assert np.array_equal(again.to_vector(), vec)
    assert PARAM_NAMES[param_index("b2.y")] == "b2.y"
    assert vec[param_index("gamma")] == truth.gamma


def test_default_convention_fixes_seven():
    conv = FrameConvention()
    assert conv.fixed_names == ["a1.x", "a1.y", "a1.z", "a3.y", "b1.x", "b1.y", "b1.z"]
    assert len(conv.free_indices) == 36


def test_transform_keeps_lengths_and_tilts(poses):
    raw = Geometry(paper_robot.REAL_BASE + [0.3, -0.2, 0.1], paper_robot.REAL_PLATFORM + [0.01, 0.02, -0.03], paper_robot.REAL_OFFSETS, 0.01)
    new, transform = to_convention(raw, FrameConvention())
    assert is_in_convention(new)
    position, rotation = poses
    p2, r2 = transform.apply_to_poses(position, rotation)
    assert np.allclose(cable_lengths(raw, position, rotation), cable_lengths(new, p2, r2), atol=1e-12)
    assert np.allclose(tilts(rotation, raw.gamma), tilts(r2, new.gamma), atol=1e-12)


def test_other_convention(truth):
    conv = FrameConvention(base_origin=4, base_x_axis=0, platform_origin=3)
    new, _ = to_convention(truth, conv)
    assert is_in_convention(new, conv)
    assert np.allclose(new.base[4], 0) and abs(new.base[0, 1]) < 1e-15 and new.base[0, 0] > 0


def test_coincident_axis_points_are_refused(nominal):
    # In the paper's nominal design a2 sits on a1: it cannot define the x axis.
    with pytest.raises(GeometryError, match="cannot define the x axis"):
        to_convention(nominal, FrameConvention(base_origin=0, base_x_axis=1))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"base": np.zeros((5, 3))}, "shape"),
        ({"platform": np.full((6, 3), np.nan)}, "NaN"),
        ({"offsets": np.zeros(7)}, "shape"),
        ({"gamma": 1.0}, "gamma"),
        ({"gamma": float("nan")}, "gamma"),
    ],
)
def test_bad_geometry(truth, kwargs, match):
    with pytest.raises(GeometryError, match=match):
        truth.replace(**kwargs)


def test_bad_convention_and_names():
    with pytest.raises(GeometryError):
        FrameConvention(base_origin=0, base_x_axis=0)
    with pytest.raises(GeometryError):
        FrameConvention(platform_origin=6)
    with pytest.raises(GeometryError, match="unknown parameter"):
        param_index("c1.x")
    with pytest.raises(GeometryError, match="43"):
        Geometry.from_vector(np.zeros(42))
