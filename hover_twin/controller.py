"""Attitude controllers. They see the measured quaternion and the reference only, never MjData.

Interface (see :class:`Controller`): ``reset()``, then ``step(q_meas_wxyz, q_des_wxyz)`` once per
control period, returning a tuple whose first three entries are the virtual input u (eq. 5) and
whose remaining entries are the controller's internal signals named by ``signal_names[3:]``.
"""

from __future__ import annotations

from typing import Protocol

import math

import numpy as np

from .params import EstimateParams, Gains


class Controller(Protocol):
    signal_names: tuple[str, ...]

    def reset(self) -> None: ...

    def step(self, q_meas_wxyz, q_des_wxyz) -> tuple[float, ...]: ...


def filter_matrices(k: float, alpha: float) -> tuple[np.ndarray, np.ndarray]:
    """Continuous filter (17)-(18) for one axis: d/dt [p, eta] = A [p, eta] + b e_v."""
    a = np.array([[-(k + 2 * alpha), -1.0], [1.0, -alpha]])
    b = np.array([2 * (k + alpha) ** 2 + 1.0, -2 * (k + alpha)])
    return a, b


def _expm3(m: list[list[float]]) -> list[list[float]]:
    """exp of a 3x3 matrix in plain Python: scaling and squaring around a 20-term Taylor series.

    Not scipy.linalg.expm: that goes through OpenBLAS, whose worker threads then spin on the other
    core for about 0.2 s, as long as a whole default run.
    """
    norm = max(sum(abs(v) for v in row) for row in m)
    squarings = max(0, math.ceil(math.log2(norm / 0.25))) if norm > 0.25 else 0
    scaled = [[v / 2**squarings for v in row] for row in m]

    def mul(x, y):
        return [[sum(x[i][j] * y[j][c] for j in range(3)) for c in range(3)] for i in range(3)]

    result = [[1.0 if i == j else 0.0 for j in range(3)] for i in range(3)]
    term = [row[:] for row in result]
    for n in range(1, 21):
        term = [[v / n for v in row] for row in mul(term, scaled)]
        result = [[r + t for r, t in zip(rr, tt)] for rr, tt in zip(result, term)]
    for _ in range(squarings):
        result = mul(result, result)
    return result


def zoh_filter(k: float, alpha: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation: x+ = Ad x + Bd e_v with e_v held over dt."""
    a, b = filter_matrices(k, alpha)
    aug = [[a[0, 0] * dt, a[0, 1] * dt, b[0] * dt], [a[1, 0] * dt, a[1, 1] * dt, b[1] * dt], [0.0, 0.0, 0.0]]
    phi = np.array(_expm3(aug))
    return phi[:2, :2], phi[:2, 2]


class QuaternionFilterController:
    """The paper's output feedback law: filters (17)-(19), u = B_hat^-1 k e_f (30)-(31).

    The filters run in discrete time by exact ZOH over the control period, driven by e_v of the
    current measurement; e_f is formed from the state before the update, so u at t_k uses
    measurements up to t_k only.
    """

    signal_names = (
        "u1", "u2", "u3",
        "ev_meas1", "ev_meas2", "ev_meas3", "es_meas",
        "p1", "p2", "p3",
        "eta1", "eta2", "eta3",
        "ef1", "ef2", "ef3",
    )  # fmt: skip

    def __init__(self, gains: Gains, estimates: EstimateParams, control_dt: float):
        self.gains = gains
        self.estimates = estimates
        self.control_dt = control_dt
        b_hat = estimates.input_gain
        # the coefficients, also read by the fused and the batched kernels
        self.law_gain = tuple(k / bh for k, bh in zip(gains.k, b_hat))  # B_hat^-1 k (diagonal): u = law_gain e_f
        self.error_gain = tuple(2.0 * (k + a) for k, a in zip(gains.k, gains.alpha))  # e_f = p - error_gain e_v
        mats = [zoh_filter(k, a, control_dt) for k, a in zip(gains.k, gains.alpha)]
        # per axis: (a11, a12, a21, a22, b1, b2) as plain floats for the per-period loop
        self.zoh = tuple(
            (float(ad[0, 0]), float(ad[0, 1]), float(ad[1, 0]), float(ad[1, 1]), float(bd[0]), float(bd[1]))
            for ad, bd in mats
        )
        self.bumpless = gains.filter_init == "bumpless"
        self.reset()

    def reset(self) -> None:
        self.p = [0.0, 0.0, 0.0]
        self.eta = [0.0, 0.0, 0.0]
        self._started = False

    def step(self, q_meas_wxyz, q_des_wxyz) -> tuple[float, ...]:
        qs, qx, qy, qz = q_meas_wxyz
        ds, dx, dy, dz = q_des_wxyz
        # e = q_d^-1 (x) q
        es = qs * ds + qx * dx + qy * dy + qz * dz
        e1 = ds * qx - qs * dx + (qy * dz - qz * dy)
        e2 = ds * qy - qs * dy + (qz * dx - qx * dz)
        e3 = ds * qz - qs * dz + (qx * dy - qy * dx)
        c1, c2, c3 = self.error_gain
        p, eta = self.p, self.eta
        if not self._started:
            self._started = True
            if self.bumpless:
                p[0], p[1], p[2] = c1 * e1, c2 * e2, c3 * e3
        p1, p2, p3 = p
        h1, h2, h3 = eta
        f1 = p1 - c1 * e1
        f2 = p2 - c2 * e2
        f3 = p3 - c3 * e3
        g1, g2, g3 = self.law_gain
        (a11, a12, a21, a22, b1, b2), (c11, c12, c21, c22, d1, d2), (s11, s12, s21, s22, t1, t2) = self.zoh
        p[0] = a11 * p1 + a12 * h1 + b1 * e1
        eta[0] = a21 * p1 + a22 * h1 + b2 * e1
        p[1] = c11 * p2 + c12 * h2 + d1 * e2
        eta[1] = c21 * p2 + c22 * h2 + d2 * e2
        p[2] = s11 * p3 + s12 * h3 + t1 * e3
        eta[2] = s21 * p3 + s22 * h3 + t2 * e3
        return (g1 * f1, g2 * f2, g3 * f3, e1, e2, e3, es, p1, p2, p3, h1, h2, h3, f1, f2, f3)


def make_controller(gains: Gains, estimates: EstimateParams, control_dt: float) -> QuaternionFilterController:
    return QuaternionFilterController(gains, estimates, control_dt)
