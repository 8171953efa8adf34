"""Unit quaternions, scalar first: ``quat_wxyz`` = [w, x, y, z], Hamilton product, rotating B into W.

Euler angles are the test bed's gimbal angles, intrinsic Z-Y-X:
q = q_z(yaw) (x) q_y(pitch) (x) q_x(roll). The scalar functions are compiled (numba): the
per-period core calls them, and so can Python (tuples or arrays of 4 in, tuples out); the
``*_array`` variants work on (N, 4) / (N, 3) arrays of recorded results.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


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
def multiply(a, b) -> tuple[float, float, float, float]:
    """Hamilton product a (x) b of two (w, x, y, z) quaternions."""
    aw, ax, ay, az = a[0], a[1], a[2], a[3]
    bw, bx, by, bz = b[0], b[1], b[2], b[3]
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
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


def from_euler_array(euler_rad: np.ndarray) -> np.ndarray:
    """(N, 3) Z-Y-X Euler angles [roll, pitch, yaw] in radians -> (N, 4) quat_wxyz."""
    e = np.asarray(euler_rad, dtype=float)
    cr, sr = np.cos(0.5 * e[..., 0]), np.sin(0.5 * e[..., 0])
    cp, sp = np.cos(0.5 * e[..., 1]), np.sin(0.5 * e[..., 1])
    cy, sy = np.cos(0.5 * e[..., 2]), np.sin(0.5 * e[..., 2])
    return np.stack(
        [
            cy * cp * cr + sy * sp * sr,
            cy * cp * sr - sy * sp * cr,
            cy * sp * cr + sy * cp * sr,
            sy * cp * cr - cy * sp * sr,
        ],
        axis=-1,
    )


def to_euler_array(quat_wxyz: np.ndarray) -> np.ndarray:
    """(N, 4) quat_wxyz -> (N, 3) Z-Y-X Euler angles [roll, pitch, yaw] in radians."""
    q = np.asarray(quat_wxyz, dtype=float)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack(
        [
            np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y)),
            np.arcsin(np.clip(2.0 * (w * y - z * x), -1.0, 1.0)),
            np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)),
        ],
        axis=-1,
    )


def error_array(quat_wxyz: np.ndarray, quat_des_wxyz: np.ndarray) -> np.ndarray:
    """Row-wise error quaternion q_des^-1 (x) q as (N, 4) [e_s, e_v]."""
    q = np.asarray(quat_wxyz, dtype=float)
    d = np.asarray(quat_des_wxyz, dtype=float)
    qs, qv = q[..., :1], q[..., 1:]
    ds, dv = d[..., :1], d[..., 1:]
    e_s = np.sum(q * d, axis=-1, keepdims=True)
    e_v = ds * qv - qs * dv + np.cross(qv, dv)
    return np.concatenate([e_s, e_v], axis=-1)


def angle_deg_array(error_wxyz: np.ndarray) -> np.ndarray:
    """Rotation angle 2 acos(|e_s|) in degrees of (N, 4) error quaternions."""
    return np.degrees(2.0 * np.arccos(np.clip(np.abs(error_wxyz[..., 0]), 0.0, 1.0)))


def wrap_angle(angle_rad):
    """Wrap to [-pi, pi)."""
    return (np.asarray(angle_rad) + np.pi) % (2.0 * np.pi) - np.pi


def to_xyzw(quat_wxyz: np.ndarray) -> np.ndarray:
    """Reorder for Rerun and other scalar-last consumers; only at that edge."""
    return np.asarray(quat_wxyz)[..., [1, 2, 3, 0]]
