"""Unit quaternions, scalar first: ``quat_wxyz`` = [w, x, y, z], Hamilton product, rotating B into W.

Euler angles are the test bed's gimbal angles, intrinsic Z-Y-X:
q = q_z(yaw) (x) q_y(pitch) (x) q_x(roll). The scalar functions are compiled (numba): the
per-period core calls them, and so can Python (tuples or arrays of 4 in, tuples out); the
``*_array`` variants apply them row by row to (N, 4) / (N, 3) arrays of recorded results.
"""

from __future__ import annotations

import math

import numpy as np
from . import _jit  # noqa: F401  (numba's cache folder, before any cached function)
from numba import njit, vectorize


@njit(cache=True)
def from_euler(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """Quaternion (w, x, y, z) of Z-Y-X Euler angles in radians."""
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    return (
        cy * cp * cr + sy * sp * sr,
        cy * cp * sr - sy * sp * cr,
        cy * sp * cr + sy * cp * sr,
        sy * cp * cr - cy * sp * sr,
    )


@njit(cache=True)
def to_euler(w: float, x: float, y: float, z: float) -> tuple[float, float, float]:
    """Z-Y-X Euler angles (roll, pitch, yaw) in radians of a unit quaternion; yaw in (-pi, pi]."""
    s = 2.0 * (w * y - z * x)
    s = 1.0 if s > 1.0 else (-1.0 if s < -1.0 else s)
    return (
        math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y)),
        math.asin(s),
        math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)),
    )


@njit(cache=True)
def error(q, q_des) -> tuple[float, float, float, float]:
    """Error quaternion e = q_des^-1 (x) q (eq. 9-16) as (e_s, e_v1, e_v2, e_v3)."""
    qs, qx, qy, qz = q[0], q[1], q[2], q[3]
    ds, dx, dy, dz = q_des[0], q_des[1], q_des[2], q_des[3]
    return (
        qs * ds + qx * dx + qy * dy + qz * dz,
        ds * qx - qs * dx + (qy * dz - qz * dy),
        ds * qy - qs * dy + (qz * dx - qx * dz),
        ds * qz - qs * dz + (qx * dy - qy * dx),
    )


@vectorize(cache=True)
def wrap_angle(angle_rad):
    """Wrap to [-pi, pi) (a ufunc: scalars and arrays of any shape, and compiled callers)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


@njit(cache=True)
def angle(e) -> float:
    """Rotation angle (rad) of a unit (error) quaternion e: 2 acos|e_s|, computed as
    2 atan2(|e_v|, |e_s|), which stays accurate near 0 where acos loses half the digits."""
    return 2.0 * math.atan2(math.sqrt(e[1] * e[1] + e[2] * e[2] + e[3] * e[3]), abs(e[0]))


@njit(cache=True)
def error_angle(q, q_des) -> float:
    """Rotation angle (rad) of the error quaternion q_des^-1 (x) q."""
    return angle(error(q, q_des))


@njit(cache=True)
def euler_error(q, q_des) -> tuple[float, float, float]:
    """Per-axis Z-Y-X Euler error of q against q_des, actual minus desired, wrapped to [-pi, pi)."""
    r, p, y = to_euler(q[0], q[1], q[2], q[3])
    rd, pd, yd = to_euler(q_des[0], q_des[1], q_des[2], q_des[3])
    return wrap_angle(r - rd), wrap_angle(p - pd), wrap_angle(y - yd)


# The array forms below apply the scalar functions above row by row (compiled loops), so a
# recorded result and the per-period core compute every quantity the same way. The loops release
# the GIL: a sweep's rows or a recording's columns are made beside a simulating thread.


@njit(cache=True, nogil=True)
def _from_euler_rows(e, out):
    for i in range(e.shape[0]):
        out[i, 0], out[i, 1], out[i, 2], out[i, 3] = from_euler(e[i, 0], e[i, 1], e[i, 2])


@njit(cache=True, nogil=True)
def _to_euler_rows(q, out):
    for i in range(q.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = to_euler(q[i, 0], q[i, 1], q[i, 2], q[i, 3])


@njit(cache=True, nogil=True)
def _error_rows(q, d, out):
    for i in range(q.shape[0]):
        out[i, 0], out[i, 1], out[i, 2], out[i, 3] = error(q[i], d[i])


@njit(cache=True, nogil=True)
def _euler_error_rows(q, d, out):
    for i in range(q.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = euler_error(q[i], d[i])


@njit(cache=True, nogil=True)
def _angle_deg_rows(e, out):
    for i in range(e.shape[0]):
        out[i] = math.degrees(angle(e[i]))


def _row_map(kernel, width: int, width_in: int, *arrays: np.ndarray) -> np.ndarray:
    """``kernel`` over the last-axis rows (``width_in`` values each) of the (broadcast) ``arrays``;
    ``width`` values per row out (0: one scalar)."""
    parts = [np.asarray(a, dtype=np.float64) for a in arrays]
    for p in parts:  # the compiled loops read width_in values of a row unchecked
        if p.ndim == 0 or p.shape[-1] != width_in:
            raise ValueError(f"expected arrays of rows of {width_in} values (shape (..., {width_in})), got shape {p.shape}")
    if len({p.shape for p in parts}) > 1:
        shape = np.broadcast_shapes(*(p.shape for p in parts))
        parts = [np.ascontiguousarray(np.broadcast_to(p, shape)) for p in parts]
    lead = parts[0].shape[:-1]
    rows = [np.ascontiguousarray(p).reshape(-1, p.shape[-1]) if p.ndim != 2 else p for p in parts]
    out = np.empty((rows[0].shape[0], width) if width else rows[0].shape[0])
    kernel(*rows, out)
    return out.reshape(lead + ((width,) if width else ()))


def from_euler_array(euler_rad: np.ndarray) -> np.ndarray:
    """(N, 3) Z-Y-X Euler angles [roll, pitch, yaw] in radians -> (N, 4) quat_wxyz."""
    return _row_map(_from_euler_rows, 4, 3, euler_rad)


def to_euler_array(quat_wxyz: np.ndarray) -> np.ndarray:
    """(N, 4) quat_wxyz -> (N, 3) Z-Y-X Euler angles [roll, pitch, yaw] in radians."""
    return _row_map(_to_euler_rows, 3, 4, quat_wxyz)


def error_array(quat_wxyz: np.ndarray, quat_des_wxyz: np.ndarray) -> np.ndarray:
    """Row-wise error quaternion q_des^-1 (x) q as (N, 4) [e_s, e_v]."""
    return _row_map(_error_rows, 4, 4, quat_wxyz, quat_des_wxyz)


def euler_error_array(quat_wxyz: np.ndarray, quat_des_wxyz: np.ndarray) -> np.ndarray:
    """Row-wise :func:`euler_error` as (N, 3) radians."""
    return _row_map(_euler_error_rows, 3, 4, quat_wxyz, quat_des_wxyz)


def angle_deg_array(error_wxyz: np.ndarray) -> np.ndarray:
    """Rotation angle (:func:`angle`) in degrees of (N, 4) error quaternions."""
    return _row_map(_angle_deg_rows, 0, 4, error_wxyz)


def multiply_array(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise Hamilton product a (x) b of (N, 4) quat_wxyz arrays, as (N, 4)."""
    aw, ax, ay, az = a.T
    bw, bx, by, bz = b.T
    return np.column_stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ]
    )


def to_xyzw(quat_wxyz: np.ndarray) -> np.ndarray:
    """Reorder for Rerun and other scalar-last consumers; only at that edge."""
    return np.asarray(quat_wxyz)[..., [1, 2, 3, 0]]
