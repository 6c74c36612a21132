"""Rigid frames for the sensors that measure the platform from outside (a laser tracker, motion
capture): a frame's 6 free parameters, the 7 numbers it is published as, their Jacobians,
how a frame moves along a gauge direction and when the convention re-expresses A or B.

A frame F in a frame G is ``(t, r)``: F's origin in G (metres) and the rotation vector r
(radians) of F's axes in G, ``R = exp([r]_x)`` (a point of F at x is at ``t + R x`` in G). In
the packed vector a frame is these 6 numbers; it is published as 7: ``x y z`` of ``t``, then
the quaternion ``x y z w`` of R (read back normalised, either sign), and its standard
deviations too (the quaternion's propagated to first order from the rotation vector's,
:func:`published_frame_std`). The rotation vector is a
chart of every rotation (|r| <= pi as read; the solver may step past pi, the map stays
smooth below 2 pi, :data:`MAX_ANGLE`).

Jacobians use the left Jacobian ``J_l(r)`` of SO(3): ``exp(r + dr) = exp([J_l(r) dr]_x)
exp(r)`` to first order, and its inverse for the logarithm: a rotation M turned to
``exp([d]_x) M`` has ``log`` changed by ``J_l(log M)^-1 d``.

An orientation reading (a rotation vector of a body's axes in W) is compared on the rotations,
never channel by channel (the vector jumps from +pi to -pi times its axis where the body is a
half turn from W's axes): the residual is the rotation from the reading to the model,
``log(R_model R_reading^T)`` (rad about W's axes, :func:`rotation_difference`), and the
model's Jacobian of such rows is that of the turn ``d`` of its rotation, ``R_model ->
exp([d]_x) R_model`` (the residual's Jacobian where it is small: ``J_l(e)^-1 = I + O(|e|)``,
``|e|`` a dwell's noise, about 1e-4 rad). A dwell's samples are averaged around the first
(:func:`around_first_rotation`).
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from ...errors import ConfigError, GeometryError
from .contract import GAUGE_DIRECTIONS, ChangeGroup, Sensor

MAX_ANGLE = 1.9 * np.pi  # rad: the model's domain of a frame's rotation vector (exp is smooth below 2 pi)
IDENTITY = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)  # a frame at the origin with the axes of its parent
FRAME_UNITS = ("m",) * 3 + ("rad",) * 3
_E = np.eye(3)


def frame_labels(prefix: str) -> tuple[str, ...]:
    """The packed-vector labels of a frame: ``<prefix>.x .y .z .rx .ry .rz``."""
    return tuple(f"{prefix}.{c}" for c in ("x", "y", "z", "rx", "ry", "rz"))


def cross_matrix(v: np.ndarray) -> np.ndarray:
    """``[v]_x`` (..., 3, 3): ``[v]_x u = v x u``."""
    v = np.asarray(v, dtype=float)
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2], out[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    out[..., 1, 0], out[..., 2, 0], out[..., 2, 1] = v[..., 2], -v[..., 1], v[..., 0]
    return out


def rotation_of(r: np.ndarray) -> np.ndarray:
    """``exp([r]_x)`` (..., 3, 3) of rotation vectors r (..., 3), radians. One vector (a
    frame's, a body's, a pose's reading: the same few at every step of a pose solve) is
    computed once per value and shared, read-only."""
    r = np.array(r, dtype=float)
    if r.size == 3:
        return _one_rotation(r.shape, r.tobytes())
    return _rotations(r)


def _rotations(r: np.ndarray) -> np.ndarray:
    return Rotation.from_rotvec(r.reshape(-1, 3)).as_matrix().reshape(r.shape[:-1] + (3, 3))


@functools.lru_cache(maxsize=256)
def _one_rotation(shape: tuple[int, ...], data: bytes) -> np.ndarray:
    rotation = _rotations(np.frombuffer(data).reshape(shape).copy())
    rotation.setflags(write=False)
    return rotation


def log_of(rotation: np.ndarray) -> np.ndarray:
    """The rotation vectors (..., 3), |r| <= pi, of rotations (..., 3, 3)."""
    rotation = np.asarray(rotation, dtype=float)
    return Rotation.from_matrix(np.array(rotation).reshape(-1, 3, 3)).as_rotvec().reshape(rotation.shape[:-2] + (3,))


def _coefficients(r: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """theta, (1 - cos theta) / theta^2 and (theta - sin theta) / theta^3 (series near 0)."""
    theta = np.linalg.norm(r, axis=-1)
    small = theta < 1e-4
    t = np.where(small, 1.0, theta)
    a = np.where(small, 0.5 - theta**2 / 24, (1 - np.cos(t)) / t**2)
    b = np.where(small, 1 / 6 - theta**2 / 120, (t - np.sin(t)) / t**3)
    return theta, a, b


def left_jacobian(r: np.ndarray) -> np.ndarray:
    """``J_l(r)`` (..., 3, 3) = I + a [r]_x + b [r]_x^2 (see :func:`_coefficients`)."""
    _, a, b = _coefficients(np.asarray(r, dtype=float))
    k = cross_matrix(r)
    return _E + a[..., None, None] * k + b[..., None, None] * (k @ k)


def left_jacobian_inverse(r: np.ndarray) -> np.ndarray:
    """``J_l(r)^-1`` (..., 3, 3) = I - [r]_x / 2 + c [r]_x^2, c = 1/theta^2 - (1 + cos theta) /
    (2 theta sin theta) (1/12 near 0), for |r| < 2 pi."""
    r = np.asarray(r, dtype=float)
    theta = np.linalg.norm(r, axis=-1)
    small = theta < 1e-4
    t = np.where(small, 1.0, theta)
    c = np.where(small, 1 / 12 + theta**2 / 720, 1 / t**2 - (1 + np.cos(t)) / (2 * t * np.sin(t)))
    k = cross_matrix(r)
    return _E - 0.5 * k + c[..., None, None] * (k @ k)


def rotation_difference(model: np.ndarray, measured: np.ndarray) -> np.ndarray:
    """The rotation (..., 3; rotation vector, rad about W's axes) that turns the reading
    ``measured`` into the ``model`` (both rotation vectors (..., 3) of axes in W): ``log(R_model
    R_measured^T)``, the same for either representation of a half turn."""
    model, measured = np.asarray(model, dtype=float), np.asarray(measured, dtype=float)
    return log_of(rotation_of(model) @ np.swapaxes(rotation_of(measured), -1, -2))


def around_first_rotation(values: np.ndarray):
    """A dwell's rotation-vector samples (N, 3; axes in W) as small rotations from the first,
    ``d_k = log(R_k R_0^T)`` (N, 3; rad about W's axes: their mean, spread and noise are those
    of the body's turns, wherever its vector wraps), and the map taking a mean ``d`` of them back
    to a reading, ``log(exp(d) R_0)``."""
    first = rotation_of(values[0])
    local = log_of(rotation_of(values) @ first.T)
    return local, lambda mean: log_of(rotation_of(mean) @ first)


# --- the published form -----------------------------------------------------------------
def published_frame(values: np.ndarray) -> list[float]:
    """A frame's 6 packed values as its 7 published numbers (x y z, quaternion x y z w, w >= 0)."""
    quaternion = Rotation.from_rotvec(np.array(values[3:6], dtype=float)).as_quat(canonical=True)
    return [float(v) for v in values[:3]] + [float(q) for q in quaternion]


def quaternion_jacobian(r: np.ndarray) -> np.ndarray:
    """``dq/dr`` (4, 3) of the quaternion ``q = (sin(theta/2) r/theta, cos(theta/2))``, x y z
    w, theta = |r|, in the sign :func:`published_frame` publishes it with (w >= 0: the
    Jacobian turns with q when the rotation vector is past a half turn). With s = sin(theta/2)
    / theta: ``dq_xyz/dr = s I + (cos(theta/2)/2 - s) / theta^2 r r^T``, ``dq_w/dr = -s/2
    r^T`` (near 0, s = 1/2 - theta^2/48 and the second coefficient -1/24 + theta^2/960)."""
    r = np.array(r, dtype=float)  # (a copy: scipy takes no read-only view)
    theta = np.linalg.norm(r)
    if theta < 1e-4:
        s, k = 0.5 - theta**2 / 48, -1 / 24 + theta**2 / 960
    else:
        s = np.sin(theta / 2) / theta
        k = (np.cos(theta / 2) / 2 - s) / theta**2
    jacobian = np.vstack([s * _E + k * np.outer(r, r), -0.5 * s * r])
    quaternion = Rotation.from_rotvec(r).as_quat()
    published = Rotation.from_rotvec(r).as_quat(canonical=True)
    return jacobian if np.dot(quaternion, published) >= 0 else -jacobian


def published_frame_std(values: np.ndarray, std: np.ndarray, covariance: np.ndarray | None = None) -> list[float]:
    """A frame's standard deviations in its published layout (7: x y z, quaternion x y z w)
    from its packed ones (6: x y z, rotation vector; metres, radians) at its estimate
    ``values`` (6): the position's as they are; the quaternion's ``sqrt(diag(J C J^T))``,
    ``J`` = :func:`quaternion_jacobian` at the estimate and ``C`` the rotation vector's
    ``covariance`` (3, 3; by default ``diag(std[3:]^2)``, no correlation known). This is a
    first-order propagation: good while the rotation sd are small against a radian (a 0.1 rad
    sd is off by about 1 %). NaN (not available) stays NaN."""
    std = np.asarray(std, dtype=float)
    covariance = np.diag(std[3:6] ** 2) if covariance is None else np.asarray(covariance, dtype=float)
    jacobian = quaternion_jacobian(values[3:6])
    quaternion = np.sqrt(np.einsum("ij,jk,ik->i", jacobian, covariance, jacobian))
    return [float(v) for v in std[:3]] + [float(q) for q in quaternion]


def frame_std_from_published(given, values: np.ndarray) -> np.ndarray:
    """A frame's 6 packed standard deviations back from its 7 published ones at its estimate
    ``values`` (6): the inverse of :func:`published_frame_std` with no correlation (the
    rotation vector's variances are the least-squares solution of ``(J * J) v = sd_q^2``;
    exact for what it publishes, the Jacobian having rank 3 below 2 pi). A rotation sd not
    available (NaN, -1) reads back as NaN."""
    given = np.ravel(np.asarray(given, dtype=float))
    if given.shape != (7,):
        raise GeometryError(f"a frame's sd must be 7 numbers (x y z, then a quaternion x y z w), got {given.tolist()}")
    squared = quaternion_jacobian(values[3:6]) ** 2
    if not np.all(given[3:] >= 0):  # NaN or -1: not available
        return np.concatenate([given[:3], np.full(3, np.nan)])
    variances = np.linalg.lstsq(squared, given[3:] ** 2, rcond=None)[0]
    return np.concatenate([given[:3], np.sqrt(np.clip(variances, 0.0, None))])


def frame_from_published(given, name: str) -> np.ndarray:
    """A frame's 6 packed values from its 7 published numbers (the quaternion normalised, its
    sign immaterial); :class:`GeometryError` for a wrong length, NaN or a zero quaternion."""
    given = np.ravel(np.asarray(given, dtype=float))
    if given.shape != (7,) or not np.all(np.isfinite(given)):
        raise GeometryError(f"{name} must be 7 finite numbers (x y z, then a quaternion x y z w), got {given.tolist()}")
    norm = np.linalg.norm(given[3:])
    if norm < 1e-9:
        raise GeometryError(f"{name}'s quaternion is zero: it names no rotation")
    return np.concatenate([given[:3], Rotation.from_quat(given[3:] / norm).as_rotvec()])


def check_frame(values: np.ndarray, name: str) -> None:
    """:class:`GeometryError` for a rotation vector outside the model's domain."""
    if not np.linalg.norm(values[3:6]) < MAX_ANGLE:
        raise GeometryError(f"{name}'s rotation vector must be shorter than 1.9 pi rad, got {values[3:6].tolist()}")


# --- a point seen from outside ------------------------------------------------------------
def point_in_world(frame: np.ndarray, position, rotation, point: np.ndarray, by_geometry: bool = True):
    """Where a point fixed in B at ``point`` (3,) is in the outside frame W, A being at
    ``frame`` (6: A in W) and the platform at poses ``position`` (N, 3), ``rotation`` (N, 3,
    3; B to A): ``y = t + R_W (p + R c)`` (N, 3), and its Jacobians by the pose increment (N,
    3, 6), by the frame (N, 3, 6) and by the point (N, 3, 3) (the last two None without
    ``by_geometry``)."""
    r_w = rotation_of(frame[3:6])
    turned = rotation @ point  # R c, in A
    in_a = position + turned
    y = frame[:3] + in_a @ r_w.T
    n = len(position)
    pose = np.empty((n, 3, 6))
    pose[:, :, :3] = r_w
    pose[:, :, 3:] = -r_w @ cross_matrix(turned)  # R_W [dw]_x R c = -R_W [R c]_x dw
    if not by_geometry:
        return y, pose, None, None
    by_frame = np.empty((n, 3, 6))
    by_frame[:, :, :3] = _E
    by_frame[:, :, 3:] = -cross_matrix(in_a @ r_w.T) @ left_jacobian(frame[3:6])
    return y, pose, by_frame, r_w @ rotation


def orientation_in_world(frame: np.ndarray, rotation, body: np.ndarray, by_geometry: bool = True):
    """The rotation vector (N, 3) of a body frame fixed in B (``body``: its 6, in B) as seen
    in W: ``log(R_W R R_b)``, and the Jacobians of its turn in W (the module docstring: the
    residual's) by the pose increment's rotation (N, 3, 3), by the frame's rotation vector
    (N, 3, 3) and by the body's (N, 3, 3) (the last two None without ``by_geometry``)."""
    r_w, r_b = rotation_of(frame[3:6]), rotation_of(body[3:6])
    y = log_of(r_w @ rotation @ r_b)
    n = len(rotation)
    by_dw = np.broadcast_to(r_w, (n, 3, 3))  # R_W exp(dw) R R_b = exp(R_W dw) R_W R R_b
    if not by_geometry:
        return y, by_dw, None, None
    by_frame = np.broadcast_to(left_jacobian(frame[3:6]), (n, 3, 3))
    by_body = (r_w @ rotation) @ left_jacobian(body[3:6])  # R_W R exp(J dr) R_b = exp(R_W R J dr) M
    return y, by_dw, by_frame, by_body


# --- the gauge and the convention ------------------------------------------------------------
def registration_motion(frame: np.ndarray, direction: str) -> np.ndarray:
    """How A's frame in W (6) moves along a gauge ``direction`` (unit speed, first order) so
    that every point of the robot stays where W sees it: A moved by e (the points' coordinates
    in A grow by e) moves A's origin by ``-R_W e``; A turned by w (coordinates grow by w x x)
    turns its axes by ``-R_W w`` in W. B's directions do not move it."""
    k = GAUGE_DIRECTIONS.index(direction)
    out = np.zeros(6)
    r_w = rotation_of(frame[3:6])
    if k < 3:
        out[:3] = -r_w[:, k]
    elif k == 3 or k in (7, 8):
        axis = _E[2] if k == 3 else _E[k - 7]
        out[3:] = -left_jacobian_inverse(frame[3:6]) @ (r_w @ axis)
    return out


def body_motion(point: np.ndarray, direction: str, body_rotation: np.ndarray | None = None) -> np.ndarray:
    """How a point fixed in B (3; with ``body_rotation``, a frame's 6) moves along a gauge
    ``direction``, as the platform points do: by e when B moves, ``w x c`` when B turns (a
    frame's axes turn by w). A's directions do not move it."""
    k = GAUGE_DIRECTIONS.index(direction)
    size = 3 if body_rotation is None else 6
    out = np.zeros(size)
    if 4 <= k < 7:
        out[:3] = _E[k - 4]
    elif k >= 9:
        out[:3] = np.cross(_E[k - 9], point)
        if body_rotation is not None:
            out[3:] = left_jacobian_inverse(body_rotation) @ _E[k - 9]
    return out


def reframed_registration(frame: np.ndarray, shift: np.ndarray, turn: np.ndarray) -> np.ndarray:
    """A's frame in W after A is re-expressed with its origin at ``shift`` (in old A) and
    axes ``turn`` (3, 3; the new axes in old A): ``t' = t + R_W shift``, ``R' = R_W turn``."""
    r_w = rotation_of(frame[3:6])
    return np.concatenate([frame[:3] + r_w @ shift, log_of(r_w @ turn)])


def reframed_body(body: np.ndarray, shift: np.ndarray, turn: np.ndarray | None) -> np.ndarray:
    """A frame (6) or point (3) fixed in B after B is re-expressed with its origin at
    ``shift`` and axes ``turn`` (None: unturned): ``c' = turn^T (c - shift)``, ``R' = turn^T R``."""
    turn = _E if turn is None else turn
    point = (body[:3] - shift) @ turn
    if len(body) == 3:
        return point
    return np.concatenate([point, log_of(turn.T @ rotation_of(body[3:6]))])


class Registered(Sensor):
    """The part a sensor measuring from outside shares: configured by its ``topic`` field
    alone ("": none; it has no structure); its frame blocks (6 entries, labels of :func:`frame_labels`) are
    published as 7 numbers and read back from them; its other blocks as the base class does."""

    def configured(self):
        """None without a topic; :class:`ConfigError` for a nominal frame that is no frame."""
        if not self.topic:
            return None
        try:
            self.nominal_values()
        except GeometryError as err:
            raise ConfigError(str(err)) from None
        return self

    def structure(self) -> tuple:
        return ()

    @classmethod
    def of_structure(cls, _structure):
        return cls()

    def published(self, values: np.ndarray) -> dict[str, Any]:
        out, at = {}, 0
        for b in self.blocks():
            part = values[at : at + b.size]
            out[b.name] = published_frame(part) if b.units == FRAME_UNITS else part.tolist()
            at += b.size
        return out

    def from_published(self, values: dict[str, Any], prefix: str) -> np.ndarray:
        nominal, out, at = self.nominal_values(), [], 0
        for b in self.blocks():
            given = values.get(prefix + b.name)
            if given is None:
                out.append(nominal[at : at + b.size])
            elif b.units == FRAME_UNITS:
                out.append(frame_from_published(given, prefix + b.name))
            else:
                out.append(np.ravel(np.asarray(given, dtype=float)))
            at += b.size
        return np.concatenate(out)

    def published_std(self, values: np.ndarray, std: np.ndarray) -> dict[str, Any]:
        """Its standard deviations in the published layouts: a frame block's as 7 numbers
        (:func:`published_frame_std` at the estimate ``values``), the others as they are."""
        out, at = {}, 0
        for b in self.blocks():
            part = slice(at, at + b.size)
            framed = b.units == FRAME_UNITS
            out[b.name] = published_frame_std(values[part], std[part]) if framed else std[part].tolist()
            at += b.size
        return out

    def std_from_published(self, values: dict[str, Any], prefix: str, own: np.ndarray) -> np.ndarray:
        """Its packed standard deviations back from published ``values`` (``prefix`` + block
        name; a frame's 7 at its estimate ``own``, :func:`frame_std_from_published`). A
        frame's sd given as 6 (written before the 7-number layout) is taken as it is."""
        out, at = [], 0
        for b in self.blocks():
            given = np.ravel(np.asarray(values[prefix + b.name], dtype=float))
            framed = b.units == FRAME_UNITS and given.size == 7
            out.append(frame_std_from_published(given, own[at : at + b.size]) if framed else given)
            at += b.size
        return np.concatenate(out)


def frame_change_group(name: str, layout, block: str) -> ChangeGroup:
    """The change group of a frame block: its 6 entries moved (``frame`` style: metres, then
    radians)."""
    where = layout.slice(block)
    basis = np.zeros((layout.n_params, 6))
    basis[np.arange(where.start, where.stop), np.arange(6)] = 1.0
    return ChangeGroup(name, "frame", -1, ("x", "y", "z", "rx", "ry", "rz"), basis)
