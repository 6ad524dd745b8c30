import math

import casadi as ca
import numpy as np
import pytest

from switch_casadi.blade import BladeMesh, element_sections, hermite_shape
from switch_casadi.contact import (
    contact_damping_power,
    contact_force,
    contact_potential,
    contact_spring,
    friction_loads,
    friction_power,
    smooth_sign,
)

K, C, W = 1e7, 1e4, 2e-5


def f(d, rate=0.0):
    return float(contact_force(ca.DM(d), ca.DM(rate), K, C, W))


def test_no_force_out_of_contact():
    assert f(-1e-3) == 0.0 and f(0.0) == 0.0 and f(-1e-3, rate=5.0) == 0.0


def test_spring_is_c1_and_linear_beyond_width():
    assert f(W) == pytest.approx(K * W / 2)
    assert f(1e-3) == pytest.approx(K * (1e-3 - W / 2))
    eps = 1e-9
    for d in (0.0, W):   # slope continuous at both joints
        left, right = (f(d) - f(d - eps)) / eps, (f(d + eps) - f(d)) / eps
        assert left == pytest.approx(right, rel=1e-3, abs=1e-3 * K)


def test_damping_acts_on_velocity_in_full_contact():
    assert f(1e-3, rate=0.1) - f(1e-3) == pytest.approx(C * 0.1)
    assert f(W / 2, rate=0.1) - f(W / 2) == pytest.approx(C * 0.1 * 0.5)   # smoothstep(1/2) = 1/2


def test_smooth_sign():
    assert float(smooth_sign(1.0, 1e-3)) == pytest.approx(1.0, rel=1e-6)
    assert float(smooth_sign(0.0, 1e-3)) == 0.0


def test_friction_totals_mu_m_g_opposing_motion(params):
    """A rigidly translating blade (all v = 1 m/s >> eps) carries mu*m*g (eq 24 as docs/model.md reads it)."""
    mesh = BladeMesh(20, ("A",), ())
    v = np.zeros(mesh.n_dofs)
    w_dofs = [mesh.dof("A", k) for k in range(1, 21)]
    v[w_dofs] = 1.0
    loads = friction_loads(params, mesh, "A", ca.DM(v))
    # every element passes half its friction to each end node; the heel keeps half of element 0's
    m0 = float(element_sections(params, 20, True)[0][2])
    lateral = sum(float(loads[i]) for i in w_dofs)
    assert lateral == pytest.approx(-params.mu * params.g * (params.mass - m0 / 2), rel=1e-6)


# --- the C1 law at interior points, the smoothstep fade, the friction's nodal loads ---------------------------


def _slopes(d, rate):
    """Exact (CasADi) partial derivatives of the contact force in the penetration and its rate."""
    ds, rs = ca.SX.sym("d"), ca.SX.sym("r")
    force = contact_force(ds, rs, K, C, W)
    slope = ca.Function("slope", [ds, rs], [ca.jacobian(force, ds), ca.jacobian(force, rs)])
    return tuple(float(v) for v in slope(d, rate))


@pytest.mark.parametrize("s", [0.1, 0.25, 0.5, 0.8, 0.999])
def test_onset_slopes_at_interior_points_are_the_closed_form(s):
    """For 0 < d < w: F = K d^2/(2w) + C r (3 s^2 - 2 s^3), s = d/w, so
    dF/dd = K s + C r 6 s (1 - s) / w and dF/dr = C (3 s^2 - 2 s^3)."""
    d, rate = s * W, 0.02
    dfd, dfr = _slopes(d, rate)
    assert dfd == pytest.approx(K * s + C * rate * 6 * s * (1 - s) / W, rel=1e-12)
    assert dfr == pytest.approx(C * (3 * s**2 - 2 * s**3), rel=1e-12)


@pytest.mark.parametrize("d", [1.0001 * W, 3 * W, 1e-3])
def test_full_contact_slopes_are_the_rail_stiffness_and_damper(d):
    assert _slopes(d, 0.02) == pytest.approx((K, C), rel=1e-12)


@pytest.mark.parametrize("joint", [0.0, W])
def test_slopes_are_continuous_across_both_joints(joint):
    """C1: the exact one-sided slopes meet at d = 0 and d = w (where the pieces are switched)."""
    for rate in (0.0, 0.02, -0.05):
        below, above = _slopes(joint - 1e-13, rate), _slopes(joint + 1e-13, rate)
        assert below[0] == pytest.approx(above[0], abs=1e-6 * K)
        assert below[1] == pytest.approx(above[1], abs=1e-6 * C)


def test_damper_fade_is_the_smoothstep_not_a_ramp():
    """At a quarter of the onset width the damper carries 3/16 - 2/64 = 5/32 of C r (a ramp would give 1/4)."""
    assert f(W / 4, rate=0.1) - f(W / 4) == pytest.approx(C * 0.1 * 5 / 32, rel=1e-12)
    assert f(W / 4) == pytest.approx(K * (W / 4) ** 2 / (2 * W), rel=1e-12)


def test_smooth_sign_at_its_width():
    assert float(smooth_sign(1e-3, 1e-3)) == pytest.approx(1 / math.sqrt(2), rel=1e-12)
    assert float(smooth_sign(-2e-3, 1e-3)) == pytest.approx(-2 / math.sqrt(5), rel=1e-12)


def _uniform_load_weights(le):
    """Consistent nodal loads of a unit uniform load on an element: int N_i dz by Gauss quadrature."""
    xg, wg = np.polynomial.legendre.leggauss(4)
    return le * sum(w / 2 * hermite_shape((x + 1) / 2, le) for x, w in zip(xg, wg, strict=True))


@pytest.mark.parametrize("tapered", [True, False])
def test_friction_loads_for_a_bending_velocity_field(params, tapered):
    """A slow velocity field v(z) = c (z/L)^2 (1 - z/L) (a cubic, so each element's midpoint velocity is
    v(z_mid) exactly): element e carries f_e = mu m_e g v_mid / sqrt(v_mid^2 + eps^2) against it, spread
    uniformly; its nodal loads are -f_e/le times the integrals of the shape functions, and the power it
    dissipates is f_e times the mean of v over the element (the cubic integrated exactly)."""
    n, L, c = 6, params.length, 4e-3
    mesh = BladeMesh(n, ("A",), (), tapered=tapered)
    le = L / n

    def v(z):
        return c * (z / L) ** 2 * (1 - z / L)

    def dv(z):
        return c * (2 * z / L**2 - 3 * z**2 / L**3)

    velocity = np.zeros(mesh.n_dofs)
    for k in range(1, n + 1):
        velocity[mesh.dof("A", k)], velocity[mesh.dof("A", k, "phi")] = v(k * le), dv(k * le)
    loads = friction_loads(params, mesh, "A", ca.DM(velocity))
    expected = np.zeros(mesh.n_dofs)
    masses = [params.mass / n] * n if not tapered else [float(s[2]) for s in element_sections(params, n, True)]
    eps = params.friction_smoothing
    for e in range(n):
        v_mid = v((e + 0.5) * le)
        f_e = params.mu * masses[e] * params.g * v_mid / math.sqrt(v_mid**2 + eps**2)
        for i, weight in zip(mesh.element_dofs("A", e), _uniform_load_weights(le), strict=True):
            if i is not None:
                expected[i] -= f_e / le * weight
    got = np.array([float(loads.get(i, 0.0)) for i in range(mesh.n_dofs)])
    assert got == pytest.approx(expected, rel=1e-10, abs=1e-12 * np.abs(expected).max())

    def v_integral(z):   # the antiderivative of v
        return c * (z**3 / (3 * L**2) - z**4 / (4 * L**3))

    power = 0.0
    for e in range(n):
        v_mid = v((e + 0.5) * le)
        f_e = params.mu * masses[e] * params.g * v_mid / math.sqrt(v_mid**2 + eps**2)
        power += f_e * (v_integral((e + 1) * le) - v_integral(e * le)) / le
    assert float(friction_power(params, mesh, "A", ca.DM(velocity))) == pytest.approx(power, rel=1e-10)


@pytest.mark.parametrize("d", [-1e-4, 0.0, 0.3 * W, W, 1.7 * W, 1e-3])
def test_contact_potential_is_the_integral_of_the_spring(d):
    """d/dd of the potential is the spring force (central difference), and it is continuous at d = w."""
    h = 1e-9
    slope = (float(contact_potential(d + h, K, W)) - float(contact_potential(d - h, K, W))) / (2 * h)
    assert slope == pytest.approx(K * float(contact_spring(d, W)), rel=1e-5, abs=1e-6)
    assert float(contact_potential(W * (1 - 1e-12), K, W)) == pytest.approx(float(contact_potential(W, K, W)))
    assert float(contact_potential(1e-3, K, W)) == pytest.approx(K * (1e-3**2 / 2 - W * 1e-3 / 2 + W**2 / 6))


def test_contact_damping_power_is_damper_force_times_rate():
    for d in (-1e-5, W / 2, 1e-3):
        damper = f(d, rate=0.2) - f(d)
        assert float(contact_damping_power(d, 0.2, C, W)) == pytest.approx(damper * 0.2, abs=1e-12)


def test_friction_power_is_the_loads_work(params):
    """friction_power = -sum(load * velocity) of friction_loads, for a bent, moving blade."""
    mesh = BladeMesh(12, ("A",), ())
    v = np.random.default_rng(2).normal(size=mesh.n_dofs) * 1e-3
    loads = friction_loads(params, mesh, "A", ca.DM(v))
    work = -sum(float(load) * v[i] for i, load in loads.items())
    assert float(friction_power(params, mesh, "A", ca.DM(v))) == pytest.approx(work, rel=1e-12)
