"""The monitor's EKF step against a Kalman filter computed independently, on a linear system, and its
step's order and stability on a scalar one."""

import casadi as ca
import numpy as np
import pytest

from switch_casadi.errors import ParameterError
from switch_casadi.monitor.filter import TRACKED, NoiseSettings, Prior, ekf_functions

# a damped oscillator driven by u, with one random-walk parameter b scaling the input
A = np.array([[0.0, 1.0], [-40.0, -3.0]])
B = np.array([0.0, 2.0])
C = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
Q = np.array([1e-4, 1e-2, 1e-6])
R = np.array([1e-3, 4e-2])


def _linear_step():
    z, u = ca.SX.sym("z", 3), ca.SX.sym("u")
    f = ca.mtimes(A, z[:2]) + B * 0.5 * u       # b does not enter: the filter is exactly linear
    outputs = ca.mtimes(C, z)
    predict, update = ekf_functions(z, u, 2, f, outputs, z[0], Q, R)

    def step(z, P, u, h, y, mask):
        z_pred, P_pred, y_hat, H, r = predict(z, P, u, h)
        return update(z_pred, P_pred, y_hat, H, r, u, y, mask)
    return step


def _transition(h):
    """(Phi, G) of x+ = Phi x + G c for x' = A x + c with c held: the (1, 2) Pade approximant of
    the exact step (e^{hA}, A^-1 (e^{hA} - I)), written out, not the module's phi(hJ) form."""
    z = h * A
    I = np.eye(2)
    D_inv = np.linalg.inv(I - 2 * z / 3 + z @ z / 6)
    return (I + z / 3) @ D_inv, h * (I - z / 6) @ D_inv


def _kalman(z, P, u, h, y, mask):
    """The textbook filter for the step of _transition, one joint update."""
    Phi = np.eye(3)
    Phi[:2, :2], G = _transition(h)
    z_pred = Phi @ z + np.r_[G @ (0.5 * B * u), 0.0]
    P_pred = Phi @ P @ Phi.T + h * np.diag(Q)
    rows = np.flatnonzero(mask)
    H, Rm = C[rows], np.diag(R[rows])
    S = H @ P_pred @ H.T + Rm
    K = P_pred @ H.T @ np.linalg.inv(S)
    nu = y[rows] - H @ z_pred
    nis = nu @ np.linalg.solve(S, nu)
    loglik = -0.5 * (nis + np.log(np.linalg.det(2 * np.pi * S)))
    return z_pred + K @ nu, (np.eye(3) - K @ H) @ P_pred, loglik, nis


@pytest.mark.parametrize("mask", [(1.0, 1.0), (1.0, 0.0), (0.0, 1.0)])
def test_ekf_step_is_the_kalman_filter_on_a_linear_system(mask):
    step = _linear_step()
    rng = np.random.default_rng(3)
    z, P = np.array([0.1, -0.2, 1.0]), np.diag([0.01, 0.1, 0.04])
    zr, Pr = z.copy(), P.copy()
    mask = np.array(mask)
    for k in range(25):
        u, h, y = float(np.sin(k)), 1e-3 * (1 + k % 3), rng.normal(0, 0.3, 2)
        z_next, P_next, ll, nis, rep, sd = step(z, P, u, h, y, mask)
        zr, Pr, llr, nisr = _kalman(zr, Pr, u, h, y, mask)
        z, P = np.asarray(z_next).ravel(), np.asarray(P_next)
        np.testing.assert_allclose(z, zr, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(P, Pr, rtol=1e-9, atol=1e-14)
        assert float(ll) == pytest.approx(llr, rel=1e-9, abs=1e-9)
        assert float(nis) == pytest.approx(nisr, rel=1e-9, abs=1e-12)   # scalar updates: the joint form
        assert float(rep) == pytest.approx(zr[0], rel=1e-12)
        assert float(sd) == pytest.approx(np.sqrt(Pr[0, 0]), rel=1e-9)


def test_a_reported_signal_carries_its_relative_model_error():
    """The reported standard deviation adds (relative x value)^2 to the state's variance: the constants
    the filter does not track, which the state's covariance knows nothing of."""
    z, u = ca.SX.sym("z", 3), ca.SX.sym("u")
    predict, update = ekf_functions(z, u, 2, ca.mtimes(A, z[:2]) + B * 0.5 * u, ca.mtimes(C, z), z[0], Q, R,
                                    reported_relative=np.array([0.03]))
    z0, P0 = np.array([0.4, -0.2, 1.0]), np.diag([0.01, 0.1, 0.04])
    z_pred, P_pred, y_hat, H, r = predict(z0, P0, 1.0, 1e-3)
    z_next, P_next, _, _, rep, sd = update(z_pred, P_pred, y_hat, H, r, 1.0, np.array([0.3, 0.0]), np.array([1.0, 1.0]))
    value = float(np.asarray(z_next)[0, 0])
    assert float(rep) == pytest.approx(value, rel=1e-12)
    assert float(sd) == pytest.approx(np.sqrt(float(np.asarray(P_next)[0, 0]) + (0.03 * value) ** 2), rel=1e-12)


def test_no_measurement_is_a_pure_prediction():
    step = _linear_step()
    z, P = np.array([0.1, -0.2, 1.0]), np.diag([0.01, 0.1, 0.04])
    z_next, P_next, ll, nis, _, _ = step(z, P, 2.0, 1e-3, np.zeros(2), np.zeros(2))
    Phi = np.eye(3)
    Phi[:2, :2], G = _transition(1e-3)
    np.testing.assert_allclose(np.asarray(z_next).ravel(), Phi @ z + np.r_[G @ B, 0.0], rtol=1e-12)
    np.testing.assert_allclose(np.asarray(P_next), Phi @ P @ Phi.T + 1e-3 * np.diag(Q), rtol=1e-12)
    assert float(ll) == 0.0 and float(nis) == 0.0


def test_noise_and_prior_settings_refuse_bad_values():
    with pytest.raises(ParameterError, match="measurement"):
        NoiseSettings(measurement=(0.1, 1e-4))
    with pytest.raises(ParameterError, match="toe_start"):
        NoiseSettings(toe_start=0.0)
    prior = Prior.healthy(mu=(2.0, 0.5), J_m=(1.5, 0.3))
    table = dict(TRACKED)
    assert prior.names == tuple(table)
    assert prior.mean == tuple(2.0 if n == "mu" else 1.5 if n == "J_m" else 1.0 for n in table)
    assert prior.sd == tuple(0.5 if n == "mu" else 0.3 if n == "J_m" else table[n] for n in table)
    with pytest.raises(ParameterError, match="tracked parameter 'L_m'"):
        Prior.healthy(L_m=(1.0, 0.1))


def test_filter_holds_its_prior_as_the_log_normal_of_the_prior_moments():
    from switch_casadi import SwitchModel
    from switch_casadi.monitor.filter import HypothesisFilter
    from switch_casadi.monitor.reduced import ReducedSwitch
    model = SwitchModel(n_elements=8, bars=None)
    prior = Prior.healthy(mu=(2.0, 0.6))
    f = HypothesisFilter(ReducedSwitch(model), model.params, prior, NoiseSettings())
    z, P = f.start()
    theta = np.random.default_rng(5).multivariate_normal(z[f.nx:], P[f.nx:, f.nx:], 400_000)
    ratio = np.exp(theta)                                   # the filter's parameters are exp(theta) times its own
    np.testing.assert_allclose(ratio.mean(axis=0), prior.mean, rtol=3e-3)
    np.testing.assert_allclose(ratio.std(axis=0), prior.sd, rtol=1e-2)
    t = ca.SX.sym("t", f.nt)
    p = np.asarray(ca.Function("p", [t], [f.parameters(t)])(np.zeros(f.nt)))
    assert p.ravel()[model.parameters.index("mu")] == pytest.approx(model.params.mu)


def test_step_is_second_order_and_l_stable():
    from switch_casadi.monitor.reduced import rosenbrock_step
    x = ca.SX.sym("x")
    errors = []
    for h in (0.02, 0.01):              # x' = -x^2 from 1: x(h) = 1 / (1 + h)
        step = ca.Function("s", [x], [rosenbrock_step(-x**2, x, h)[0]])
        errors.append(abs(float(step(1.0)) - 1 / (1 + h)))
    assert errors[0] / errors[1] == pytest.approx(8.0, rel=0.1)     # local error O(h^3)
    stiff = ca.Function("s", [x], [rosenbrock_step(-1e9 * x, x, 1e-3)[0]])
    assert abs(float(stiff(1.0))) < 1e-5                           # a stiff mode is damped in one step
