"""The paper's filters (17)-(19) and law (30)-(31), discretised by exact ZOH."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from hover_twin import quat
from hover_twin.controllers.paper import PaperController, filter_matrices, zoh_filter
from hover_twin.controllers.paper_params import EstimateParams, Gains

DT = 0.002


def test_zoh_matches_continuous_filter_with_held_input():
    k, alpha, e = 4.2, 2.7, 0.3
    a, b = filter_matrices(k, alpha)
    ad, bd = zoh_filter(k, alpha, DT)
    x0 = np.array([0.5, -0.2])
    sol = solve_ivp(lambda t, x: a @ x + b * e, (0, DT), x0, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(ad @ x0 + bd * e, sol.y[:, -1], rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("k,alpha,dt", [(4.2, 2.7, 0.002), (0.7, 3.0, 0.002), (0.7, 3.0, 0.1), (40.0, 30.0, 1.0), (1.0, 1.0, 1e-6)])
def test_zoh_equals_scipy_expm_of_the_augmented_matrix(k, alpha, dt):
    import scipy.linalg

    a, b = filter_matrices(k, alpha)
    aug = np.zeros((3, 3))
    aug[:2, :2], aug[:2, 2] = a, b
    phi = scipy.linalg.expm(aug * dt)
    ad, bd = zoh_filter(k, alpha, dt)
    np.testing.assert_allclose(ad, phi[:2, :2], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(bd, phi[:2, 2], rtol=1e-12, atol=1e-15)


def test_filter_matrices_are_eq_17_18():
    k, alpha = 0.7, 3.0
    a, b = filter_matrices(k, alpha)
    p, eta, ev = 0.4, -0.1, 0.05
    p_dot = -(k + 2 * alpha) * p - eta + 2 * (k + alpha) ** 2 * ev + ev
    eta_dot = p - alpha * eta - 2 * (k + alpha) * ev
    np.testing.assert_allclose(a @ [p, eta] + b * ev, [p_dot, eta_dot], rtol=1e-14)


def _controller(filter_init="zero"):
    return PaperController(Gains(filter_init=filter_init), EstimateParams(), DT)


def test_first_command_is_law_30_with_zero_filter_state():
    ctl = _controller()
    q = quat.from_euler(0.1, 0.2, 0.3)
    out = ctl.control(q, (1.0, 0.0, 0.0, 0.0))
    gains, b_hat = Gains(), EstimateParams().input_gain
    e_v = np.array(q[1:])  # q_d = identity: e = q
    e_f = -2 * (np.array(gains.k) + np.array(gains.alpha)) * e_v  # p(0) = 0, eq. (19)
    np.testing.assert_allclose(out[:3], np.array(gains.k) * e_f / np.array(b_hat), rtol=1e-13)
    assert out[3:6] == pytest.approx(tuple(e_v), rel=1e-15)


def test_bumpless_start_has_zero_e_f():
    ctl = _controller("bumpless")
    out = ctl.control(quat.from_euler(0.1, 0.2, 0.3), (1.0, 0.0, 0.0, 0.0))
    ef = out[13:16]
    assert ef == pytest.approx((0.0, 0.0, 0.0), abs=1e-15)
    assert out[:3] == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)


def test_error_quaternion_matches_rotation_matrix_eq_9():
    """R(q) R(q_d)^T (paper's R maps W to B, the transpose of MuJoCo's) equals eq. (9) in e."""
    rng = np.random.default_rng(0)

    def r_paper(q):  # W -> B
        w, x, y, z = q
        r_wb = np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
            ]
        )
        return r_wb.T

    for _ in range(100):
        q = quat.from_euler(*rng.uniform(-1, 1, 3))
        qd = quat.from_euler(*rng.uniform(-1, 1, 3))
        es, *ev = quat.error(q, qd)
        ev = np.array(ev)
        skew = np.array([[0, -ev[2], ev[1]], [ev[2], 0, -ev[0]], [-ev[1], ev[0], 0]])
        eq9 = (es**2 - ev @ ev) * np.eye(3) + 2 * np.outer(ev, ev) - 2 * es * skew
        np.testing.assert_allclose(r_paper(q) @ r_paper(qd).T, eq9, atol=1e-12)


def test_reset_restores_the_initial_state():
    ctl = _controller()
    q = quat.from_euler(0.1, 0.2, 0.3)
    first = ctl.control(q, (1.0, 0.0, 0.0, 0.0))
    for _ in range(10):
        ctl.control(q, (1.0, 0.0, 0.0, 0.0))
    ctl.reset()
    assert ctl.control(q, (1.0, 0.0, 0.0, 0.0)) == first


def test_constant_error_drives_filter_to_its_steady_state():
    """With e_v held, [p, eta] converges to -A^-1 b e_v (the filters are stable)."""
    ctl = _controller()
    q = quat.from_euler(0.05, 0.0, 0.0)
    for _ in range(int(20 / DT)):
        out = ctl.control(q, (1.0, 0.0, 0.0, 0.0))
    gains = Gains()
    a, b = filter_matrices(gains.k[0], gains.alpha[0])
    steady = -np.linalg.solve(a, b * q[1])
    assert (out[7], out[10]) == pytest.approx(tuple(steady), rel=1e-6)
    assert math.isfinite(out[0])
