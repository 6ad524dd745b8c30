import numpy as np
import pytest

from switch_casadi import ParameterError, StretcherBar
from switch_casadi.blade import (
    BladeMesh,
    element_sections,
    hermite_mass,
    hermite_shape,
    hermite_stiffness,
    taper_ratios,
)
from switch_casadi.static import numeric_matrices


def test_element_matrices_are_eqs_18_19():
    k = np.array(hermite_stiffness(2.0, 0.5))
    m = np.array(hermite_mass(3.0, 0.5))
    assert np.allclose(k, k.T) and np.allclose(m, m.T)
    # rigid translation and rotation carry no strain energy
    assert np.allclose(k @ [1, 0, 1, 0], 0) and np.allclose(k @ [0, 1, 0.5, 1], 0)
    # translation kinetic energy: the element's mass rhoA*le
    assert np.array([1, 0, 1, 0]) @ m @ [1, 0, 1, 0] == pytest.approx(3.0 * 0.5)
    assert k[0, 0] == pytest.approx(12 * 2.0 / 0.5**3)


def test_assembly_reproduces_eq22(params):
    mesh = BladeMesh(2, ("A",), (), tapered=False)
    _, K, _ = numeric_matrices(mesh, params)
    le = params.length / 2
    EI = params.E * params.I
    i = mesh.dof("A", 1)
    assert K[i, i] == pytest.approx(24 * EI / le**3)          # 12 + 12
    assert K[i + 1, i + 1] == pytest.approx(8 * le**2 * EI / le**3)


def test_taper_follows_eqs_20_21(params):
    assert taper_ratios(params, params.length) == pytest.approx((15 / 16, 3 / 4))
    assert taper_ratios(params, params.length - params.planed_length) == pytest.approx((1, 1))
    assert taper_ratios(params, 1.0) == pytest.approx((1, 1))


def test_element_masses_sum_to_blade_mass(params):
    for tapered in (True, False):
        sections = element_sections(params, 20, tapered)
        assert sum(float(s[2]) for s in sections) == pytest.approx(params.mass)


def test_mass_matrix_carries_the_blade_mass(params):
    mesh = BladeMesh(20, ("A",), (), tapered=True)
    M, _, _ = numeric_matrices(mesh, params)
    # a rigid unit translation of every node except the clamped heel: mass minus the heel's share
    u = np.zeros(mesh.n_dofs)
    u[[mesh.dof("A", k) for k in range(1, 21)]] = 1
    assert u @ M @ u < params.mass and u @ M @ u > 0.95 * params.mass


def test_dofs_interleave_node_by_node():
    mesh = BladeMesh(4, bars=(StretcherBar(4, rigid=True),))
    assert mesh.dof_names[:4] == ["A.w1", "A.phi1", "B.w1", "B.phi1"]
    assert "AB.w4" in mesh.dof_names and mesh.dof("A", 4) == mesh.dof("B", 4)
    assert mesh.n_dofs == 4 * 4 - 1


def test_spring_bar_couples_lateral_dofs(params):
    mesh = BladeMesh(4, bars=(StretcherBar(2),))
    _, K, C = numeric_matrices(mesh, params)
    a, b = mesh.dof("A", 2), mesh.dof("B", 2)
    assert K[a, b] == pytest.approx(-params.k_bar) and C[a, b] == pytest.approx(-params.b_bar)


@pytest.mark.parametrize("kwargs,match", [
    (dict(n_elements=1), "n_elements"), (dict(n_elements=2.5), "n_elements"),
    (dict(n_elements=4, bars=(StretcherBar(5),)), "stretcher-bar node = 5 is outside the mesh"),
    (dict(n_elements=4, bars=(StretcherBar(0),)), "outside the mesh"),
    (dict(n_elements=4, bars=(StretcherBar(2), StretcherBar(2))), "same node"),
])
def test_bad_meshes(kwargs, match):
    with pytest.raises(ParameterError, match=match):
        BladeMesh(**kwargs)


def test_hermite_shape_partition_of_unity():
    for xi in (0.0, 0.3, 1.0):
        n = hermite_shape(xi, 2.0)
        assert n[0] + n[2] == pytest.approx(1.0)
