"""Per-period work between reading the physics and writing ctrl, as one function of plain floats.

``period(w, x, y, z, noise_row, q_des_row) -> tail`` takes the true quat_wxyz, writes MuJoCo's ctrl
(V1^2..V4^2, then V1..V4 for the spin servos when the plant has them) through
``write_ctrl(buffer, 0, *values)`` (a ``struct.Struct.pack_into`` over MjData.ctrl), and returns
the row tail (measured quat, V1..V4, saturation mask, controller signals). It raises
:class:`NonFiniteCommand` instead of writing a NaN or out-of-range command.

Two builders give this function:
- :func:`modular_period` composes the sensor, any :class:`Controller` and the voltage map;
- :func:`fused_period` is the paper's controller with the sensor and eq. (6) inlined, with its state
  in closure cells. It performs the same floating-point operations in the same order as the
  modular composition, so both give bit-identical runs (a test holds them to that); it exists
  because a Python call costs about as much as the arithmetic it wraps.
"""

from __future__ import annotations

import math
from typing import Callable

from .actuator import VoltageMap
from .controller import Controller, QuaternionFilterController
from .params import ActuatorParams, SensorParams
from .sensor import GimbalSensor, encoder_resolution

PeriodFn = Callable[[float, float, float, float, list, list], tuple]
CtrlWriter = Callable[..., None]


MAX_TABLE_COUNTS = 1 << 16  # encoders up to this resolution get lookup tables (2 x 0.5 MB at most)


def _half_angle_tables(counts_per_rev: int) -> tuple[list[float], list[float]]:
    """cos and sin of half the angle of n counts, indexable by any n in [-counts/2, counts/2].

    A Z-Y-X angle lies in [-pi, pi], i.e. n in [-counts/2, counts/2]; negative n index from the
    end of the list, so entry L + n holds n for n < 0.
    """
    res = encoder_resolution(counts_per_rev)
    half = counts_per_rev // 2 + 2  # floor(x + 1/2) can reach counts // 2 + 1 for odd counts
    length = 2 * half
    ns = [i if i < half else i - length for i in range(length)]
    return [math.cos(0.5 * (res * n)) for n in ns], [math.sin(0.5 * (res * n)) for n in ns]


# MuJoCo treats |ctrl| > 1e10 (ctrl = V^2, i.e. V > 1e5 V) like NaN: it zeroes every actuator force
MAX_SANE_VOLTAGE_SUM = 1e5


class NonFiniteCommand(ArithmeticError):
    """The controller produced a NaN, infinite or, for MuJoCo, out-of-range input."""


def modular_period(
    sensor: GimbalSensor, controller: Controller, vmap: VoltageMap, with_spin: bool, write_ctrl: CtrlWriter, ctrl_buffer
) -> PeriodFn:
    measure, step = sensor.measure, controller.step

    def period(w, x, y, z, noise, q_des):
        meas = measure(w, x, y, z, noise)
        out = step(meas, q_des)
        v1, v2, v3, v4, mask = vmap(out[0], out[1], out[2])
        if not v1 + v2 + v3 + v4 < MAX_SANE_VOLTAGE_SUM:  # also False for NaN
            raise NonFiniteCommand(f"non-finite or out-of-range command u = ({out[0]!r}, {out[1]!r}, {out[2]!r})")
        if with_spin:
            write_ctrl(ctrl_buffer, 0, v1 * v1, v2 * v2, v3 * v3, v4 * v4, v1, v2, v3, v4)
        else:
            write_ctrl(ctrl_buffer, 0, v1 * v1, v2 * v2, v3 * v3, v4 * v4)
        return meas + (v1, v2, v3, v4, mask) + out

    return period


def fused_period(
    sensor_params: SensorParams,
    controller: QuaternionFilterController,
    actuator: ActuatorParams,
    with_spin: bool,
    write_ctrl: CtrlWriter,
    ctrl_buffer,
) -> PeriodFn:
    """The paper's loop inlined. ``controller`` supplies gains and ZOH matrices and is reset here."""
    controller.reset()
    res = encoder_resolution(sensor_params.counts_per_rev)
    quantised = res != 0.0
    table = quantised and sensor_params.counts_per_rev <= MAX_TABLE_COUNTS
    cos_half, sin_half = _half_angle_tables(sensor_params.counts_per_rev) if table else ((), ())
    vb_sq = float(actuator.bias_voltage) ** 2
    vmax = float(actuator.max_voltage)
    g1, g2, g3 = controller.law_gain
    c1, c2, c3 = controller.error_gain
    (a11, a12, a21, a22, b1, b2), (c11, c12, c21, c22, d1, d2), (s11, s12, s21, s22, t1, t2) = controller.zoh
    bumpless = controller.bumpless
    atan2, asin, cos, sin, floor, sqrt = math.atan2, math.asin, math.cos, math.sin, math.floor, math.sqrt
    # filter state (p, eta), previous measured quat_wxyz (the identity first: the rule w >= 0), and
    # whether the controller has started: closure cells, which Python uses about as fast as locals
    p1 = p2 = p3 = h1 = h2 = h3 = 0.0
    pw, px, py, pz = 1.0, 0.0, 0.0, 0.0
    ctl_first = True

    def period(w, x, y, z, noise, q_des):
        nonlocal p1, p2, p3, h1, h2, h3, pw, px, py, pz, ctl_first
        # sensor: gimbal angles, encoder counts, quaternion (as GimbalSensor.measure)
        s_ = 2.0 * (w * y - z * x)
        s_ = 1.0 if s_ > 1.0 else (-1.0 if s_ < -1.0 else s_)
        roll = atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
        pitch = asin(s_)
        yaw = atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
        if table:
            # half-angle cosines and sines of whole encoder counts, looked up instead of computed:
            # the same numbers as cos(0.5 * (res * n)), so bit-identical to the modular sensor
            n_r = floor(roll / res + 0.5)
            n_p = floor(pitch / res + 0.5)
            n_y = floor(yaw / res + 0.5)
            cr, sr = cos_half[n_r], sin_half[n_r]
            cp, sp = cos_half[n_p], sin_half[n_p]
            cy, sy = cos_half[n_y], sin_half[n_y]
        else:
            if quantised:
                roll = res * floor(roll / res + 0.5)
                pitch = res * floor(pitch / res + 0.5)
                yaw = res * floor(yaw / res + 0.5)
            cr, sr = cos(0.5 * roll), sin(0.5 * roll)
            cp, sp = cos(0.5 * pitch), sin(0.5 * pitch)
            cy, sy = cos(0.5 * yaw), sin(0.5 * yaw)
        # as quat.from_euler: products grouped left to right, so cc * cr == cy * cp * cr bit for bit
        cc, ss, cs, sc = cy * cp, sy * sp, cy * sp, sy * cp
        mw = cc * cr + ss * sr
        mx = cc * sr - ss * cr
        my = cs * cr + sc * sr
        mz = sc * cr - cs * sr
        n0, n1, n2, n3 = noise
        mw *= n0
        mx *= n1
        my *= n2
        mz *= n3
        inv = 1.0 / sqrt(mw * mw + mx * mx + my * my + mz * mz)
        if mw * pw + mx * px + my * py + mz * pz < 0.0:
            inv = -inv
        qs = pw = mw * inv
        qx = px = mx * inv
        qy = py = my * inv
        qz = pz = mz * inv
        # controller: error quaternion, filters (17)-(19) by ZOH, law (30) (as QuaternionFilterController.step)
        ds, dx, dy, dz = q_des
        es = qs * ds + qx * dx + qy * dy + qz * dz
        e1 = ds * qx - qs * dx + (qy * dz - qz * dy)
        e2 = ds * qy - qs * dy + (qz * dx - qx * dz)
        e3 = ds * qz - qs * dz + (qx * dy - qy * dx)
        if ctl_first:
            ctl_first = False
            if bumpless:
                p1, p2, p3 = c1 * e1, c2 * e2, c3 * e3
        o1, o2, o3, k1, k2, k3 = p1, p2, p3, h1, h2, h3
        f1 = o1 - c1 * e1
        f2 = o2 - c2 * e2
        f3 = o3 - c3 * e3
        p1 = a11 * o1 + a12 * k1 + b1 * e1
        h1 = a21 * o1 + a22 * k1 + b2 * e1
        p2 = c11 * o2 + c12 * k2 + d1 * e2
        h2 = c21 * o2 + c22 * k2 + d2 * e2
        p3 = s11 * o3 + s12 * k3 + t1 * e3
        h3 = s21 * o3 + s22 * k3 + t2 * e3
        u1 = g1 * f1
        u2 = g2 * f2
        u3 = g3 * f3
        # eq. (6) and the limit (as actuator.voltages)
        u_hat = 0.5 * (u1 - u2 + u3)
        a = -u1 if u1 < 0.0 else 0.0
        b = (-u2 if u2 < 0.0 else 0.0) - u_hat
        v2_sq = (a if a > b else b) + vb_sq
        v1_sq = v2_sq + u_hat
        v3_sq = v1_sq + u2
        v4_sq = v2_sq + u1
        v1 = sqrt(0.0 if v1_sq < 0.0 else v1_sq)
        v2 = sqrt(0.0 if v2_sq < 0.0 else v2_sq)
        v3 = sqrt(0.0 if v3_sq < 0.0 else v3_sq)
        v4 = sqrt(0.0 if v4_sq < 0.0 else v4_sq)
        mask = 0
        if v1 > vmax:
            v1, mask = vmax, mask | 1
        if v2 > vmax:
            v2, mask = vmax, mask | 2
        if v3 > vmax:
            v3, mask = vmax, mask | 4
        if v4 > vmax:
            v4, mask = vmax, mask | 8
        if not v1 + v2 + v3 + v4 < MAX_SANE_VOLTAGE_SUM:  # also False for NaN
            raise NonFiniteCommand(f"non-finite or out-of-range command u = ({u1!r}, {u2!r}, {u3!r})")
        if with_spin:
            write_ctrl(ctrl_buffer, 0, v1 * v1, v2 * v2, v3 * v3, v4 * v4, v1, v2, v3, v4)
        else:
            write_ctrl(ctrl_buffer, 0, v1 * v1, v2 * v2, v3 * v3, v4 * v4)
        return (qs, qx, qy, qz, v1, v2, v3, v4, mask, u1, u2, u3, e1, e2, e3, es, o1, o2, o3, k1, k2, k3, f1, f2, f3)

    return period
