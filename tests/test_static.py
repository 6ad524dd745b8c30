import numpy as np
import pytest

from switch_casadi import ParameterError
from switch_casadi.static import (
    blade_dynamic_steady_state,
    blade_static,
    macaulay_deflection,
    node_positions,
    pair_toe_force,
    toe_stiffness,
)


def test_macaulay_textbook_cases(params):
    EI, L = params.E * params.I, params.length
    assert macaulay_deflection([L], [(L, 1.0)], EI)[0] == pytest.approx(L**3 / (3 * EI))   # 0.2325 mm/N
    assert macaulay_deflection([L], [(L, 1.0)], EI)[0] == pytest.approx(0.2325e-3, rel=1e-3)
    a = 4.0  # load inside: tip deflection P a^2 (3L - a) / (6 EI)
    assert macaulay_deflection([L], [(a, 1.0)], EI)[0] == pytest.approx(a**2 * (3 * L - a) / (6 * EI))
    z = np.linspace(0, L, 7)
    assert macaulay_deflection(z, [], EI) == pytest.approx(np.zeros(7))
    assert macaulay_deflection([0.0], [(L, 5.0)], EI)[0] == 0.0


def test_uniform_fe_is_exact_at_nodes_for_any_point_loads(params):
    z = node_positions(params, 20)
    loads = [(6.91, 500.0), (3.3, -200.0), (params.length, 100.0)]   # 3.3 m is inside an element
    fe = blade_static(params, loads, 20, tapered=False)
    assert fe == pytest.approx(macaulay_deflection(z, loads, params.E * params.I), rel=1e-9, abs=1e-15)


def test_tapered_tip_compliance_equals_integral_of_flexibility(params):
    """Unit-load method: tip deflection = sum_e integral_e (L - z)^2 / (E I_e) dz, exact for nodal loads,
    with I_e = I (1 - s/16) at each element's midpoint (eq 20 written out here, not taken from blade.py)."""
    n, L = 20, params.length
    le, z0 = L / n, L - params.planed_length
    expected = 0.0
    for e in range(n):
        s = max((e + 0.5) * le - z0, 0) / params.planed_length
        expected += ((L - e * le) ** 3 - (L - (e + 1) * le) ** 3) / 3 / (params.E * params.I * (1 - s / 16))
    assert blade_static(params, [(L, 1.0)], n, tapered=True)[-1] == pytest.approx(expected, rel=1e-9)


def test_tapered_fe_converges_to_the_continuous_taper(params):
    """The continuous beam of eq 20, tip compliance int_0^L (L - z)^2 / (E I(z)) dz by quadrature: the
    midpoint-section elements approach it as the mesh is refined (2.2e-5 off at 20 elements, 9e-7 at 80)."""
    from scipy.integrate import quad
    L, z0 = params.length, params.length - params.planed_length

    def flexibility(z):
        return (L - z) ** 2 / (params.E * params.I * (1 - max(z - z0, 0) / params.planed_length / 16))

    continuous = quad(flexibility, 0, L, points=[z0], epsabs=0, epsrel=1e-13)[0]
    assert blade_static(params, [(L, 1.0)], 80)[-1] == pytest.approx(continuous, rel=2e-6)
    assert blade_static(params, [(L, 1.0)], 20)[-1] == pytest.approx(continuous, rel=5e-5)


def test_dynamic_steady_state_settles_to_static(params):
    loads = [(params.length, 1000.0)]
    assert blade_dynamic_steady_state(params, loads, 10, True) == pytest.approx(
        blade_static(params, loads, 10, True), rel=1e-6, abs=1e-12)


def test_pair_with_equal_toes_is_twice_one_blade(params):
    one = 1.0 / blade_static(params, [(params.length, 1.0)], 20, tapered=True)[-1]
    assert toe_stiffness(params) == pytest.approx(2 * one, rel=1e-9)
    assert pair_toe_force(params, 0.0575) == pytest.approx(2 * one * 0.0575)


def test_load_off_the_blade(params):
    with pytest.raises(ParameterError, match="off the blade"):
        blade_static(params, [(12.0, 1.0)])


def test_loads_sharing_an_element_and_near_the_heel_add_up(params):
    """Two loads inside one element, one inside the heel element and one at the clamp itself (which
    bends nothing): uniform FE is still exact at the nodes (Macaulay superposition)."""
    le = params.length / 10
    loads = [(3.1 * le, 400.0), (3.6 * le, -150.0), (0.4 * le, 900.0), (0.0, 1e4)]
    z = node_positions(params, 10)
    fe = blade_static(params, loads, 10, tapered=False)
    assert fe == pytest.approx(macaulay_deflection(z, loads[:3], params.E * params.I), rel=1e-9, abs=1e-15)


def test_defaults_are_the_tapered_20_element_blade(params):
    loads = [(params.length, 1.0)]
    assert blade_static(params, loads) == pytest.approx(blade_static(params, loads, 20, tapered=True), rel=1e-15)
    assert len(blade_static(params, loads)) == 21
    assert blade_static(params, loads)[-1] != pytest.approx(blade_static(params, loads, 20, tapered=False)[-1],
                                                            rel=1e-3)


def test_uniform_dynamic_steady_state_is_macaulay(params):
    """The dynamic path for the uniform blade against the closed form (not against the static FE)."""
    loads = [(params.length, 1000.0), (4.0, -300.0)]
    z = node_positions(params, 6)
    assert blade_dynamic_steady_state(params, loads, 6, tapered=False) == pytest.approx(
        macaulay_deflection(z, loads, params.E * params.I), rel=1e-6, abs=1e-12)


def test_uniform_pair_is_twice_the_textbook_cantilever(params):
    """Both toes held at the same displacement: the bars carry nothing, each blade is 3EI/L^3."""
    k_one = 3 * params.E * params.I / params.length**3
    assert toe_stiffness(params, tapered=False) == pytest.approx(2 * k_one, rel=1e-9)
    assert pair_toe_force(params, 0.01, 8, tapered=False) == pytest.approx(2 * k_one * 0.01, rel=1e-9)


def test_toe_stiffness_of_a_coarse_tapered_mesh(params):
    """Unit-load method on 4 elements, each of constant section at its midpoint (eq 20 written out):
    compliance = sum_e int (L - z)^2 / (E I_e) dz; the coarse mesh differs from 20 elements."""
    n, L = 4, params.length
    le, z0 = L / n, L - params.planed_length
    compliance = 0.0
    for e in range(n):
        s = max((e + 0.5) * le - z0, 0) / params.planed_length
        compliance += ((L - e * le) ** 3 - (L - (e + 1) * le) ** 3) / 3 / (params.E * params.I * (1 - s / 16))
    assert toe_stiffness(params, n_elements=n) == pytest.approx(2 / compliance, rel=1e-9)
    assert toe_stiffness(params, n_elements=n) != pytest.approx(toe_stiffness(params), rel=1e-6)


def test_dynamic_steady_state_defaults_are_the_tapered_20_element_blade(params):
    loads = [(params.length, 500.0)]
    assert blade_dynamic_steady_state(params, loads) == pytest.approx(blade_static(params, loads, 20, tapered=True),
                                                                      rel=1e-6, abs=1e-12)
