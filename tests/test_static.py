import numpy as np
import pytest

from switch_casadi import ParameterError
from switch_casadi.blade import element_sections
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
    """Unit-load method: tip deflection = sum_e integral_e (L - z)^2 / (E I_e) dz, exact for nodal loads."""
    n, L = 20, params.length
    le = L / n
    sections = element_sections(params, n, True)
    expected = sum(((L - e * le) ** 3 - (L - (e + 1) * le) ** 3) / 3 / float(s[0]) for e, s in enumerate(sections))
    assert blade_static(params, [(L, 1.0)], n, tapered=True)[-1] == pytest.approx(expected, rel=1e-9)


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
