"""``~/markers`` draws each outside frame a sensor is registered to (the laser tracker's, the
motion capture's world W) as its axes in frame A: the markers' points, carried into W by the
published registration (A in W), are W's origin and its unit axes times the axis length."""

from pathlib import Path

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from scipy.spatial.transform import Rotation
from visualization_msgs.msg import Marker

from cable_calibration.io.published import geometry_values
from cable_calibration.io.settings import Settings
from cable_calibration.ros.markers import AXIS_LENGTH, geometry_markers

ROOT = Path(__file__).resolve().parents[1]
TILTED = Rotation.from_rotvec([0.3, -0.5, 2.0]).as_quat().tolist()
SETS = {
    "mocap": Settings.from_file(ROOT / "config" / "eight_cable_mocap.yaml"),
    "tracker and mocap": Settings(
        {
            "topics.tracker": "tracker/point",
            "nominal.tracker_frame": [1.5, -0.4, 2.2, *TILTED],
            "topics.mocap": "mocap/pose",
            "nominal.mocap_frame": [-0.3, 0.8, 0.1, *Rotation.from_rotvec([0.0, 0.2, -1.0]).as_quat().tolist()],
        }
    ),
}


def _markers(geometry) -> dict[str, Marker]:
    array = geometry_markers(
        geometry, np.full(geometry.to_vector().size, np.nan), np.zeros(3), np.eye(3),
        frame_id="cable_base", scale=1.0, stamp=Time(), label="test",
    )  # fmt: skip
    return {m.ns: m for m in array.markers}


@pytest.mark.parametrize("case", list(SETS))
def test_each_registered_frame_is_drawn_as_its_axes(case):
    geometry = SETS[case].nominal()
    published, drawn = geometry_values(geometry), _markers(geometry)
    names = [b.name for b in geometry.layout.blocks if b.registration]
    assert names == (["mocap_frame"] if case == "mocap" else ["tracker_frame", "mocap_frame"])
    for name in names:
        frame = published[f"geometry.{name}"]  # A in W: x y z, quaternion x y z w
        axes, label = drawn[f"{name}_axes"], drawn[f"{name}_label"]
        assert axes.type == Marker.LINE_LIST and axes.header.frame_id == "cable_base" and label.text == name
        points = np.array([[p.x, p.y, p.z] for p in axes.points])
        in_w = np.asarray(frame[:3]) + Rotation.from_quat(frame[3:]).apply(points)
        # Three lines from W's origin along W's x, y and z.
        assert np.allclose(in_w[0::2], 0.0, atol=1e-9)
        assert np.allclose(in_w[1::2], AXIS_LENGTH * np.eye(3), atol=1e-9)
        assert [(c.r, c.g, c.b) for c in axes.colors[0::2]] == [(c.r, c.g, c.b) for c in axes.colors[1::2]]
        assert axes.colors[0].r == 1.0 and axes.colors[2].g > 0.5 and axes.colors[4].b == 1.0
        assert np.allclose([label.pose.position.x, label.pose.position.y], points[0, :2])


def test_a_robot_without_outside_sensors_draws_no_axes():
    drawn = _markers(Settings().nominal())
    assert not any(ns.endswith(("_axes", "_label")) and ns != "label" for ns in drawn)
