import numpy as np
import pytest

from cable_calibration.model import paper_robot
from cable_calibration.errors import GeometryError
from cable_calibration.model.geometry import (
    BIAS_SLICE,
    GAMMA_INDEX,
    N_PARAMS,
    SCALE_SLICE,
    PARAM_NAMES,
    FrameConvention,
    Geometry,
    layout_of,
    to_convention,
)
from cable_calibration.model.kinematics import cable_lengths
from cable_calibration.model.sensors.inclinometers import errors_of, with_errors
from cable_calibration.model.sensors.tilt_model import tilts
from cable_calibration.model.rotations import rot_z


def _in_convention(geometry, convention=FrameConvention(), tol=1e-12):
    """The 7 fixed parameters are zero and the x point lies on the +x axis."""
    vec = geometry.to_vector()
    return bool(np.all(np.abs(vec[convention.fixed_indices]) <= tol) and geometry.base[convention.base_x_axis, 0] > 0)


def _poses_in_convention(raw, convention, position, rotation):
    """Poses (p, R) of ``raw``'s frames expressed as :func:`to_convention` moves the frames:
    p' = yaw^T (p + R b_o - a_o), R' = yaw^T R."""
    shift = raw.base[convention.base_origin]
    toward = raw.base[convention.base_x_axis] - shift
    yaw = rot_z(np.arctan2(toward[1], toward[0]))
    moved = position + rotation @ raw.platform[convention.platform_origin] - shift
    return moved @ yaw, np.einsum("ji,njk->nik", yaw, rotation)


def test_pack_unpack_round_trip(truth):
    vec = truth.to_vector()
    assert vec.shape == (N_PARAMS,)
    again = Geometry.from_vector(vec)
    assert np.array_equal(again.to_vector(), vec)
    assert vec[PARAM_NAMES.index("b2.y")] == truth.platform[1, 1]
    assert vec[GAMMA_INDEX] == errors_of(truth).gamma and PARAM_NAMES[GAMMA_INDEX] == "gamma"
    assert N_PARAMS == 47 and PARAM_NAMES[GAMMA_INDEX + 1 :] == ("bias1", "bias2", "scale1", "scale2")
    # Existing constructors give no inclinometer error: bias 0, scale 1.
    assert np.array_equal(vec[BIAS_SLICE], [0.0, 0.0]) and np.array_equal(vec[SCALE_SLICE], [1.0, 1.0])
    errs = with_errors(truth, bias=[1e-3, -2e-3], scale=[1.001, 0.999])
    again = Geometry.from_vector(errs.to_vector())
    assert np.array_equal(errors_of(again).bias, [1e-3, -2e-3]) and np.array_equal(
        errors_of(again).scale, [1.001, 0.999]
    )
    assert errors_of(to_convention(errs)).scale[0] == 1.001  # the convention moves frames, not sensors


def test_default_convention_fixes_seven():
    conv = FrameConvention()
    assert conv.fixed_names == ["a1.x", "a1.y", "a1.z", "a3.y", "b1.x", "b1.y", "b1.z"]
    # Every other parameter is free: 36 geometric ones and the inclinometers' biases and scales.
    assert len(conv.free_indices) == 40
    assert [PARAM_NAMES[i] for i in conv.free_indices[-5:]] == ["gamma", "bias1", "bias2", "scale1", "scale2"]


def test_transform_keeps_lengths_and_tilts(poses):
    raw = with_errors(
        Geometry(
            paper_robot.REAL_BASE + [0.3, -0.2, 0.1],
            paper_robot.REAL_PLATFORM + [0.01, 0.02, -0.03],
            paper_robot.REAL_OFFSETS,
        ),
        gamma=0.01,
    )
    new = to_convention(raw, FrameConvention())
    assert _in_convention(new) and not _in_convention(raw)
    position, rotation = poses
    p2, r2 = _poses_in_convention(raw, FrameConvention(), position, rotation)
    assert np.allclose(cable_lengths(raw, position, rotation), cable_lengths(new, p2, r2), atol=1e-12)
    assert np.allclose(tilts(rotation, errors_of(raw).gamma), tilts(r2, errors_of(new).gamma), atol=1e-12)


def test_other_convention(truth):
    conv = FrameConvention(base_origin=4, base_x_axis=0, platform_origin=3)
    new = to_convention(truth, conv)
    assert _in_convention(new, conv)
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
        ({"inclinometer_bias": [0.0]}, "shape"),
        ({"inclinometer_bias": [1.6, 0.0]}, "inclinometer_bias"),
        ({"inclinometer_scale": [1.0, float("nan")]}, "NaN"),
        ({"inclinometer_scale": [0.0, 1.0]}, "inclinometer_scale"),
    ],
)
def test_bad_geometry(truth, kwargs, match):
    errors = {"gamma": "gamma", "inclinometer_bias": "bias", "inclinometer_scale": "scale"}  # the inclinometers' own
    with pytest.raises(GeometryError, match=match):
        if set(kwargs) <= set(errors):
            with_errors(truth, **{errors[k]: v for k, v in kwargs.items()})
        else:
            truth.replace(**kwargs)


def test_bad_convention_and_names():
    with pytest.raises(GeometryError):
        FrameConvention(base_origin=0, base_x_axis=0)
    with pytest.raises(GeometryError):
        FrameConvention(platform_origin=-1)
    with pytest.raises(GeometryError, match="0..5"):
        FrameConvention(platform_origin=6).fixed()  # no cable 7 on a 6-cable robot
    assert FrameConvention(platform_origin=6).fixed(layout_of(8))[-1] == 24 + 20  # b7.z of an 8-cable robot
    with pytest.raises(GeometryError, match="47"):
        Geometry.from_vector(np.zeros(43))
