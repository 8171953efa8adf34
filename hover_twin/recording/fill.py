"""Compiled loops that lay one batch's rows out as the buffers of its Arrow columns.

Only exact arithmetic happens here (copies, float64 products, float64 -> float32 casts, the same
operations in the same order as the numpy expressions they replace, so the recorded numbers are
the same to the bit); every transcendental function (sin, cos, arctan2, ...) is computed
elsewhere, once: the attitude figures by the run's :class:`~hover_twin.result.SimResult`
(:mod:`hover_twin.quat`), the rotor angles' sines by numpy. The loops release the GIL
(``nogil``): in a worker thread they do not hold up the simulating thread.
"""

from __future__ import annotations

from .. import _jit  # noqa: F401  (numba's cache folder, before any cached function)
from numba import njit


@njit(cache=True, nogil=True)
def half_angles(raw, first_col, scale, out):
    """out[i, r] = scale * raw[i, first_col + r]: the logged rotor half angles (n, 4)."""
    for i in range(raw.shape[0]):
        for r in range(out.shape[1]):
            out[i, r] = scale * raw[i, first_col + r]


@njit(cache=True, nogil=True)
def poses(raw, q_des, quat_col, volt_col, sin_half, cos_half, axes, thrust_m_per_V2, quats, spins, vectors):
    """Per row i: the frame's and the desired attitude as xyzw (``quats[0]``, ``quats[1]``), rotor
    r's hinge rotation by the display angle as xyzw (``spins[r]``: sin(half) * axis, cos(half)),
    the thrust arrows (0, 0, c V_r V_r) (``vectors``); float32 outputs."""
    for i in range(raw.shape[0]):
        quats[0, i, 0] = raw[i, quat_col + 1]
        quats[0, i, 1] = raw[i, quat_col + 2]
        quats[0, i, 2] = raw[i, quat_col + 3]
        quats[0, i, 3] = raw[i, quat_col]
        quats[1, i, 0] = q_des[i, 1]
        quats[1, i, 1] = q_des[i, 2]
        quats[1, i, 2] = q_des[i, 3]
        quats[1, i, 3] = q_des[i, 0]
        for r in range(spins.shape[0]):
            s = sin_half[i, r]
            spins[r, i, 0] = s * axes[r, 0]
            spins[r, i, 1] = s * axes[r, 1]
            spins[r, i, 2] = s * axes[r, 2]
            spins[r, i, 3] = cos_half[i, r]
            v = raw[i, volt_col + r]
            vectors[i, r, 0] = 0.0
            vectors[i, r, 1] = 0.0
            vectors[i, r, 2] = thrust_m_per_V2 * v * v


@njit(cache=True, nogil=True)
def scalars(raw, euler, euler_des, euler_meas, angle, error_wxyz, columns, widths, out):
    """The values of every Scalars entity of a batch, one entity after the other, each row-major:
    attitude roll, pitch, yaw (rows of [actual, desired, measured]), the error angle, e_v, then
    groups of raw-table columns (``widths[g]`` columns each, listed in ``columns``)."""
    n = raw.shape[0]
    at = 0
    for axis in range(3):
        for i in range(n):
            out[at] = euler[i, axis]
            out[at + 1] = euler_des[i, axis]
            out[at + 2] = euler_meas[i, axis]
            at += 3
    for i in range(n):
        out[at] = angle[i]
        at += 1
    for i in range(n):
        out[at] = error_wxyz[i, 1]
        out[at + 1] = error_wxyz[i, 2]
        out[at + 2] = error_wxyz[i, 3]
        at += 3
    c0 = 0
    for g in range(widths.shape[0]):
        k = widths[g]
        for i in range(n):
            for j in range(k):
                out[at] = raw[i, columns[c0 + j]]
                at += 1
        c0 += k

