"""``~/markers``: the geometry in use as a ``visualization_msgs/MarkerArray`` for RViz.

Everything is drawn in the base frame A (``markers.frame_id``), metres:

- ``base_anchors``: a sphere at each base attachment point a_i (m);
- ``platform_points``: a sphere at each platform point at the last rest pose, p + R b_i (m);
- ``cables``: one line list from a_i to p + R b_i (2m points);
- ``base_uncertainty`` / ``platform_uncertainty``: each point's 3-sigma ellipsoid from its
  published standard deviations (the marginal sigmas of x, y, z; correlations within a point
  are not drawn), its diameters ``2 * 3 sigma * ellipsoid_scale``, a platform point's axes
  along frame B's (oriented by R). Millimetre sigmas on a robot of metres would not show:
  the scale is said in each ellipsoid's text and in the label. A coordinate the frame
  convention fixes (sigma 0) is drawn :data:`FIXED_DIAMETER` wide; a point it fixes whole
  (a1, b1) and every point of a geometry without standard deviations (the nominal) has no
  ellipsoid;
- ``label``: the robot, the status and the ellipsoids' scale, above the base;
- ``<block>_axes`` (``tracker_frame_axes``, ``mocap_frame_axes``): each outside frame W a
  sensor is registered to (a block with ``registration``: A in W), drawn in A as its axes, a
  line list of three lines :data:`AXIS_LENGTH` long from W's origin (x red, y green, z blue),
  and ``<block>_label``: the block's name at W's origin (:func:`registration_markers`);
- ``next_poses``: the suggested next rest poses (``~/next_poses``), each as the platform's
  points at that pose joined in cable order (a line strip), fading from the first (best) to
  the last, and ``next_pose_labels``: their rank above each (:func:`suggestion_markers`).

The array starts with a DELETEALL, so that markers of a previous geometry go."""

from __future__ import annotations

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point, Quaternion
from scipy.spatial.transform import Rotation
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from ..model.sensors.registration import rotation_of

POINT_DIAMETER = 0.04  # m, the spheres of the points
CABLE_WIDTH = 0.005  # m
FIXED_DIAMETER = 0.002  # m, an ellipsoid's axis along a coordinate the convention fixes
LABEL_HEIGHT = 0.08  # m, the label's letters
SIGMAS = 3.0

_BLUE = ColorRGBA(r=0.2, g=0.4, b=1.0, a=1.0)
_ORANGE = ColorRGBA(r=1.0, g=0.55, b=0.1, a=1.0)
_GREY = ColorRGBA(r=0.7, g=0.7, b=0.7, a=1.0)
_RED = ColorRGBA(r=1.0, g=0.1, b=0.1, a=0.5)
_WHITE = ColorRGBA(r=1.0, g=1.0, b=1.0, a=1.0)
_GREEN = (0.2, 0.9, 0.3)  # the suggestions, alpha fading with rank
SUGGESTION_WIDTH = 0.004  # m, the suggested platforms' lines
AXIS_LENGTH = 0.3  # m, a registered frame's axes
AXIS_WIDTH = 0.01  # m
_AXIS_COLORS = (  # x, y, z
    ColorRGBA(r=1.0, g=0.0, b=0.0, a=1.0),
    ColorRGBA(r=0.0, g=0.8, b=0.0, a=1.0),
    ColorRGBA(r=0.0, g=0.3, b=1.0, a=1.0),
)


def _point(v) -> Point:
    return Point(x=float(v[0]), y=float(v[1]), z=float(v[2]))


def _quaternion(rotation: np.ndarray) -> Quaternion:
    x, y, z, w = Rotation.from_matrix(rotation).as_quat()
    return Quaternion(x=float(x), y=float(y), z=float(z), w=float(w))


def _marker(ns: str, mid: int, kind: int, frame_id: str, stamp: Time, color: ColorRGBA) -> Marker:
    m = Marker(ns=ns, id=mid, type=kind, action=Marker.ADD, color=color)
    m.header.frame_id = frame_id
    m.header.stamp = stamp
    m.pose.orientation.w = 1.0
    return m


def _ellipsoids(ns, centres, sigmas, rotation, frame_id, stamp, scale, text) -> list[Marker]:
    out = []
    for i, (centre, sigma) in enumerate(zip(centres, sigmas)):
        if not np.all(np.isfinite(sigma)) or not np.any(sigma > 0):
            continue  # not estimated, or fixed whole by the convention
        m = _marker(ns, i, Marker.SPHERE, frame_id, stamp, _RED)
        m.pose.position = _point(centre)
        m.pose.orientation = _quaternion(rotation)
        d = np.where(sigma > 0, 2.0 * SIGMAS * sigma * scale, FIXED_DIAMETER)
        m.scale.x, m.scale.y, m.scale.z = (float(v) for v in d)
        m.text = f"{i + 1}: {text}"
        out.append(m)
    return out


def geometry_markers(
    geometry,
    std: np.ndarray,
    position: np.ndarray,
    rotation: np.ndarray,
    *,
    frame_id: str,
    scale: float,
    stamp: Time,
    label: str,
) -> MarkerArray:
    """The markers of ``geometry`` (frames A and B, metres) with its (P,) standard
    deviations ``std`` (NaN: none), the platform at ``position`` (3,) in A and ``rotation``
    (3, 3) B to A; ``scale``: the ellipsoids' drawing scale; ``label``: the text's head."""
    base, platform = geometry.base, geometry.platform
    attached = position + platform @ rotation.T  # p + R b_i, frame A
    text = f"{SIGMAS:g}-sigma ellipsoids x{scale:g}"
    array = MarkerArray()
    clear = Marker(action=Marker.DELETEALL)
    clear.header.frame_id = frame_id
    array.markers.append(clear)
    for ns, points, color in (("base_anchors", base, _BLUE), ("platform_points", attached, _ORANGE)):
        for i, p in enumerate(points):
            m = _marker(ns, i, Marker.SPHERE, frame_id, stamp, color)
            m.pose.position = _point(p)
            m.scale.x = m.scale.y = m.scale.z = POINT_DIAMETER
            array.markers.append(m)
    cables = _marker("cables", 0, Marker.LINE_LIST, frame_id, stamp, _GREY)
    cables.scale.x = CABLE_WIDTH
    cables.points = [_point(v) for i in range(len(base)) for v in (base[i], attached[i])]
    array.markers.append(cables)
    std = np.asarray(std, dtype=float)
    layout = geometry.layout
    array.markers += _ellipsoids(
        "base_uncertainty", base, std[layout.base].reshape(-1, 3), np.eye(3), frame_id, stamp, scale, text
    )
    array.markers += _ellipsoids(
        "platform_uncertainty", attached, std[layout.platform].reshape(-1, 3), rotation, frame_id, stamp, scale, text
    )
    title = _marker("label", 0, Marker.TEXT_VIEW_FACING, frame_id, stamp, _WHITE)
    top = base.mean(axis=0) + np.array([0.0, 0.0, 2 * LABEL_HEIGHT + max(0.0, float(np.ptp(base[:, 2])))])
    title.pose.position = _point(top)
    title.scale.z = LABEL_HEIGHT
    title.text = f"{label}; {text}"
    array.markers.append(title)
    array.markers += registration_markers(geometry, frame_id=frame_id, stamp=stamp)
    return array


def registration_markers(geometry, *, frame_id: str, stamp: Time) -> list[Marker]:
    """Each outside frame W the geometry's sensors are registered to, as axes in frame A.

    A registration block holds A in W, ``(t, r)``: a point at x in A is at ``t + R x`` in W,
    ``R = exp([r]_x)`` (metres, radians). Inverted, W's origin is at ``-R^T t`` in A and its
    axes are R^T's columns (R's rows), which the lines follow."""
    vector, layout, out = geometry.to_vector(), geometry.layout, []
    for block in (b for b in layout.blocks if b.registration):
        frame = vector[layout.slice(block.name)]
        turn = rotation_of(frame[3:6])
        origin = -turn.T @ frame[:3]
        axes = _marker(f"{block.name}_axes", 0, Marker.LINE_LIST, frame_id, stamp, _WHITE)
        axes.scale.x = AXIS_WIDTH
        axes.points = [_point(v) for axis in turn for v in (origin, origin + AXIS_LENGTH * axis)]
        axes.colors = [c for c in _AXIS_COLORS for _ in range(2)]
        name = _marker(f"{block.name}_label", 0, Marker.TEXT_VIEW_FACING, frame_id, stamp, _WHITE)
        name.pose.position = _point(origin + [0.0, 0.0, LABEL_HEIGHT])
        name.scale.z = LABEL_HEIGHT
        name.text = block.name
        out += [axes, name]
    return out


def suggestion_markers(
    platform: np.ndarray, position: np.ndarray, rotation: np.ndarray, *, frame_id: str, stamp: Time
) -> list[Marker]:
    """Markers of the suggested poses (``position`` (K, 3) in A, ``rotation`` (K, 3, 3) B to
    A; best first) of a platform whose points are ``platform`` (m, 3) in B: its outline at
    each pose and the pose's rank."""
    out = []
    for k, (p, r) in enumerate(zip(position, rotation)):
        color = ColorRGBA(r=_GREEN[0], g=_GREEN[1], b=_GREEN[2], a=float(1.0 - 0.7 * k / max(len(position), 1)))
        outline = _marker("next_poses", k, Marker.LINE_STRIP, frame_id, stamp, color)
        outline.scale.x = SUGGESTION_WIDTH
        points = p + platform @ r.T
        outline.points = [_point(v) for v in np.vstack([points, points[:1]])]
        label = _marker("next_pose_labels", k, Marker.TEXT_VIEW_FACING, frame_id, stamp, _WHITE)
        label.pose.position = _point(points.mean(axis=0) + [0.0, 0.0, LABEL_HEIGHT])
        label.scale.z = LABEL_HEIGHT
        label.text = f"next {k + 1}"
        out += [outline, label]
    return out
