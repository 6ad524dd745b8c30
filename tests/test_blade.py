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


def test_dofs_interleave_node_by_node():
    mesh = BladeMesh(4, bars=(StretcherBar(4, rigid=True),))
    assert mesh.dof_names[:4] == ["A.w1", "A.phi1", "B.w1", "B.phi1"]
    assert "AB.w4" in mesh.dof_names and mesh.dof("A", 4) == mesh.dof("B", 4)
    assert mesh.n_dofs == 4 * 4 - 1


def test_spring_bar_couples_lateral_dofs(params):
    """A spring-damper bar between the two lateral DOFs of a node (eqs 27-28): its force k (w_A - w_B) +
    b (v_A - v_B) on A and the opposite on B, so the bar adds k [[1, -1], [-1, 1]] (and b likewise)."""
    mesh, bare = BladeMesh(4, bars=(StretcherBar(2),)), BladeMesh(4)
    (_, K, C), (_, K0, C0) = numeric_matrices(mesh, params), numeric_matrices(bare, params)
    a, b = mesh.dof("A", 2), mesh.dof("B", 2)
    coupling = np.array([[1.0, -1.0], [-1.0, 1.0]])
    dK, dC = K - K0, C - C0
    assert dK[np.ix_([a, b], [a, b])] == pytest.approx(params.k_bar * coupling)
    assert dC[np.ix_([a, b], [a, b])] == pytest.approx(params.b_bar * coupling)
    dK[np.ix_([a, b], [a, b])] = 0
    dC[np.ix_([a, b], [a, b])] = 0
    assert not dK.any() and not dC.any()


@pytest.mark.parametrize("kwargs,match", [
    (dict(n_elements=1), "n_elements"), (dict(n_elements=2.5), "n_elements"),
    (dict(n_elements=4, bars=(StretcherBar(5),)), "stretcher-bar node = 5 is outside the mesh"),
    (dict(n_elements=4, bars=(StretcherBar(0),)), "outside the mesh"),
    (dict(n_elements=4, bars=(StretcherBar(2), StretcherBar(2))), "same node"),
])
def test_bad_meshes(kwargs, match):
    with pytest.raises(ParameterError, match=match):
        BladeMesh(**kwargs)


# --- independent references: polynomials, quadrature and textbook cantilevers ------------------------------


def _cubic_dofs(coeffs, z):
    """(w, w') of the cubic c0 + c1 z + c2 z^2 + c3 z^3 at z."""
    c0, c1, c2, c3 = coeffs
    return c0 + c1 * z + c2 * z**2 + c3 * z**3, c1 + 2 * c2 * z + 3 * c3 * z**2


@pytest.mark.parametrize("xi", [0.0, 0.13, 0.5, 0.77, 1.0])
def test_hermite_shape_interpolates_any_cubic_exactly(xi):
    """N(xi) . (w1, w1', w2, w2') is the cubic itself: the defining property of Hermite shape functions."""
    le, coeffs = 0.7, (0.3, -1.2, 2.5, -0.8)
    dofs = [*_cubic_dofs(coeffs, 0.0), *_cubic_dofs(coeffs, le)]
    assert hermite_shape(xi, le) @ dofs == pytest.approx(_cubic_dofs(coeffs, xi * le)[0], rel=1e-13)


def test_hermite_shape_nodal_values_and_slopes():
    le, h = 0.7, 1e-6
    assert hermite_shape(0.0, le) == pytest.approx([1, 0, 0, 0])
    assert hermite_shape(1.0, le) == pytest.approx([0, 0, 1, 0])
    slope0 = (hermite_shape(h, le) - hermite_shape(0.0, le)) / (h * le)    # d/dz = d/(le dxi)
    slope1 = (hermite_shape(1.0, le) - hermite_shape(1.0 - h, le)) / (h * le)
    assert slope0 == pytest.approx([0, 1, 0, 0], abs=1e-5)
    assert slope1 == pytest.approx([0, 0, 0, 1], abs=1e-5)


def _gauss_matrices(le, rhoA, EI):
    """rhoA int N_i N_j dz and EI int N_i'' N_j'' dz by 5-point Gauss quadrature (exact for these degrees).

    N'' comes from the exact cubic fit of hermite_shape (checked above), so eqs 18-19 are checked
    against the shape functions they come from, not against their own printed numbers.
    """
    xg, wg = np.polynomial.legendre.leggauss(5)
    xi, weights = (xg + 1) / 2, wg / 2
    samples = np.linspace(0, 1, 7)
    fits = [np.polyfit(samples * le, [hermite_shape(s, le)[k] for s in samples], 3) for k in range(4)]
    n = np.array([[np.polyval(f, x * le) for f in fits] for x in xi])
    n2 = np.array([[np.polyval(np.polyder(f, 2), x * le) for f in fits] for x in xi])
    mass = rhoA * le * np.einsum("q,qi,qj->ij", weights, n, n)
    stiffness = EI * le * np.einsum("q,qi,qj->ij", weights, n2, n2)
    return mass, stiffness


def test_element_matrices_are_the_shape_function_integrals():
    le, rhoA, EI = 0.46, 30.0, 1.12e6
    mass, stiffness = _gauss_matrices(le, rhoA, EI)
    assert np.array(hermite_mass(rhoA, le)) == pytest.approx(mass, rel=1e-9, abs=1e-9 * np.abs(mass).max())
    assert np.array(hermite_stiffness(EI, le)) == pytest.approx(stiffness, rel=1e-7,
                                                                abs=1e-9 * np.abs(stiffness).max())


def test_element_rotary_inertia_about_either_end():
    """A rigid rotation about one end, w = z (or z - le): kinetic energy term rhoA le^3 / 3."""
    le, rhoA = 0.46, 30.0
    m = np.array(hermite_mass(rhoA, le))
    about_left, about_right = np.array([0, 1, le, 1]), np.array([-le, 1, 0, 1])
    assert about_left @ m @ about_left == pytest.approx(rhoA * le**3 / 3, rel=1e-12)
    assert about_right @ m @ about_right == pytest.approx(rhoA * le**3 / 3, rel=1e-12)


def test_mass_matrix_translation_exactly(params):
    """Unit translation of nodes 1..N (heel clamped): elements 1..N-1 move rigidly, element 0 carries
    the field N3 (0 -> 1, zero end slopes), whose kinetic-energy integral is (156/420) m_0 = (13/35) m_0."""
    mesh = BladeMesh(20, ("A",), (), tapered=True)
    M, _, _ = numeric_matrices(mesh, params)
    u = np.zeros(mesh.n_dofs)
    u[[mesh.dof("A", k) for k in range(1, 21)]] = 1
    m0 = params.mass / 20 / _area_mean(params, 20)       # element 0 lies in the untapered part
    assert u @ M @ u == pytest.approx(params.mass - m0 + 13 / 35 * m0, rel=1e-12)


def _area_mean(params, n):
    """Mean of A/A_full over element midpoints, eq 21 written out: 1 - s/4 on the planed part."""
    le, z0 = params.length / n, params.length - params.planed_length
    mids = (np.arange(n) + 0.5) * le
    return np.mean(1 - np.clip((mids - z0) / params.planed_length, 0, None) / 4)


def test_element_sections_follow_the_taper_at_midpoints(params):
    """Element e's EI and mass from eqs 20-21 at z = (e + 1/2) le, written out by hand."""
    n = 20
    le, z0 = params.length / n, params.length - params.planed_length
    sections = element_sections(params, n, tapered=True)
    mean_area = _area_mean(params, n)
    for e in (0, 9, 10, 19):
        s = max((e + 0.5) * le - z0, 0) / params.planed_length
        bending, line_density, m_e = (float(v) for v in sections[e])
        assert bending == pytest.approx(params.E * params.I * (1 - s / 16), rel=1e-12)
        assert m_e == pytest.approx(params.mass / n * (1 - s / 4) / mean_area, rel=1e-12)
        assert line_density == pytest.approx(m_e / le, rel=1e-12)
    # the toe element: midpoint a quarter element from the toe, so s = 1 - le/(2 * planed length)
    s_toe = 1 - le / 2 / params.planed_length
    assert float(sections[-1][0]) == pytest.approx(params.E * params.I * (1 - s_toe / 16), rel=1e-12)


def test_uniform_sections_are_table_1(params):
    for bending, line_density, m_e in element_sections(params, 8, tapered=False):
        assert float(bending) == pytest.approx(params.E * params.I)
        assert float(m_e) == pytest.approx(params.mass / 8)
        assert float(line_density) == pytest.approx(params.mass / params.length)


def test_short_planed_length_still_tapers_to_the_toe(params):
    """A planed length under 1 m (the division guard must not bite): the toe still ends at 15/16, 3/4."""
    p = params.replace(planed_length=0.4)
    assert taper_ratios(p, p.length) == pytest.approx((15 / 16, 3 / 4))
    assert taper_ratios(p, p.length - 0.2) == pytest.approx((1 - 0.5 / 16, 1 - 0.5 / 4))
    assert taper_ratios(params.replace(planed_length=0.0), params.length) == pytest.approx((1, 1))


def test_point_load_does_the_work_of_the_force_on_any_clamped_cubic(params):
    """Consistent nodal loads: for a virtual displacement w = a z^2 + b z^3 (clamped at the heel, a cubic
    that every element reproduces exactly) the loads do the work P w(z_P), wherever the load sits."""
    mesh = BladeMesh(5, ("A",), ())
    L = params.length
    coeffs = (0.0, 0.0, 0.37, -0.021)
    q = np.zeros(mesh.n_dofs)
    for k in range(1, 6):
        q[mesh.dof("A", k)], q[mesh.dof("A", k, "phi")] = _cubic_dofs(coeffs, k * L / 5)
    for z in (0.1 * L / 5, 0.5 * L / 5, L / 5, 0.37 * L, 0.6 * L, 0.99 * L, L):
        loads = mesh.point_load("A", z, 250.0, L)
        assert all(isinstance(i, int) for i in loads)      # the clamped heel takes no load entry
        work = sum(value * q[i] for i, value in loads.items())
        assert work == pytest.approx(250.0 * _cubic_dofs(coeffs, z)[0], rel=1e-12)


def test_point_load_defaults_are_a_unit_force_on_a_unit_blade():
    mesh = BladeMesh(4, ("A",), ())
    assert mesh.point_load("A", 0.5) == pytest.approx({mesh.dof("A", 2): 1.0})      # node 2 of 4 on 1 m


def _flexibility(a, b, EI):
    """Deflection at a of a cantilever under a unit force at b (both from the clamp): b^2 (3a - b) / 6EI, a >= b."""
    a, b = max(a, b), min(a, b)
    return b**2 * (3 * a - b) / (6 * EI)


@pytest.mark.parametrize("rigid", [True, False])
@pytest.mark.parametrize("node", [3, 5])
def test_stretcher_bar_pair_against_two_textbook_cantilevers(params, node, rigid):
    """Force P on blade A's toe only, one bar at z_j: the bar force R solves compatibility
    w_A(z_j) - w_B(z_j) = R / k (rigid: 0), with w_A = P f(z_j, L) - R f(z_j, z_j) and w_B = R f(z_j, z_j)."""
    n, P = 5, 1000.0
    L, EI = params.length, params.E * params.I
    mesh = BladeMesh(n, bars=(StretcherBar(node, rigid=rigid),), tapered=False)
    _, K, _ = numeric_matrices(mesh, params)
    f = np.zeros(mesh.n_dofs)
    for i, value in mesh.point_load("A", L, P, L).items():
        f[i] += value
    q = np.linalg.solve(K, f)
    zj = node * L / n
    compliance = 0.0 if rigid else 1 / params.k_bar
    R = P * _flexibility(zj, L, EI) / (2 * _flexibility(zj, zj, EI) + compliance)
    assert q[mesh.dof("A", n)] == pytest.approx(P * _flexibility(L, L, EI) - R * _flexibility(L, zj, EI), rel=1e-9)
    assert q[mesh.dof("B", n)] == pytest.approx(R * _flexibility(L, zj, EI), rel=1e-9)


def test_rigid_bar_before_a_spring_bar_leaves_the_spring_in(params):
    mesh = BladeMesh(4, bars=(StretcherBar(2, rigid=True), StretcherBar(4)))
    _, K, C = numeric_matrices(mesh, params)
    a, b = mesh.dof("A", 4), mesh.dof("B", 4)
    assert K[a, b] == pytest.approx(-params.k_bar) and C[a, b] == pytest.approx(-params.b_bar)


def test_rigid_bar_dof_names_in_full():
    mesh = BladeMesh(2, bars=(StretcherBar(2, rigid=True),))
    assert mesh.dof_names == ["A.w1", "A.phi1", "B.w1", "B.phi1", "AB.w2", "A.phi2", "B.phi2"]


def test_default_mesh_and_its_limits():
    assert BladeMesh().n_elements == 20 and BladeMesh().blades == ("A", "B")
    assert BladeMesh(2000, ("A",)).n_dofs == 4000
    with pytest.raises(ParameterError, match="n_elements = 2001 is not allowed; use a whole number from 2 to 2000"):
        BladeMesh(2001)
    with pytest.raises(ParameterError, match="n_elements = True"):
        BladeMesh(True)


def test_bad_dof_requests_name_what_is_allowed():
    mesh = BladeMesh(4, ("A",), ())
    with pytest.raises(ParameterError, match=r"blade = 'B' is not in this mesh; allowed: A$"):
        mesh.dof("B", 1)
    with pytest.raises(ParameterError, match=r"node = 0 is outside the mesh; allowed nodes: 1\.\.4"):
        mesh.dof("A", 0)
    with pytest.raises(ParameterError, match=r"^stretcher bars need both blades \(A and B\)$"):
        BladeMesh(4, ("A",), (StretcherBar(2),))
    with pytest.raises(ParameterError, match=r"allowed: A, B"):
        BladeMesh(4).dof("C", 1)
