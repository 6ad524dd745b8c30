import casadi as ca
import numpy as np
import pytest

from switch_casadi.blade import BladeMesh, element_sections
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
    """A rigidly translating blade (all v = 1 m/s >> eps) carries mu*m*g (eq 24, physics.md reading)."""
    mesh = BladeMesh(20, ("A",), ())
    v = np.zeros(mesh.n_dofs)
    w_dofs = [mesh.dof("A", k) for k in range(1, 21)]
    v[w_dofs] = 1.0
    loads = friction_loads(params, mesh, "A", ca.DM(v))
    # every element passes half its friction to each end node; the heel keeps half of element 0's
    m0 = float(element_sections(params, 20, True)[0][2])
    lateral = sum(float(loads[i]) for i in w_dofs)
    assert lateral == pytest.approx(-params.mu * params.g * (params.mass - m0 / 2), rel=1e-6)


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
