"""Linearisation: both forms against central differences of the nonlinear equations, eq 1 by hand, DC gains
and friction treatments against hand results, and against each other.

The checks do not depend on the mesh, so they run on a 4-element pair with a force input at blade A's toe
(its Jacobians build in milliseconds; the 20-element model is linearised in the analysis tests).
"""

import math

import numpy as np
import pytest

from switch_casadi import ParameterError
from switch_casadi.analysis import linearise, operating_point_held, operating_point_moving
from switch_casadi.blade import element_sections
from switch_casadi.static import numeric_matrices


@pytest.fixture(scope="module")
def model():
    from switch_casadi import SwitchModel
    return SwitchModel(n_elements=4, load_points=(("A", 4),))


@pytest.fixture(scope="module")
def held(model):
    return operating_point_held(model, toe=0.05)


@pytest.fixture(scope="module")
def moving(model):
    return operating_point_moving(model)


@pytest.mark.parametrize("friction", ["sliding", "viscous", "smoothed"])
def test_dae_form_equals_ode_form(model, moving, friction):
    a = linearise(model, moving, inputs=("act0.voltage",), outputs=("toe_a", "current", "A.w2"), form="ode",
                  friction=friction)
    b = linearise(model, moving, inputs=("act0.voltage",), outputs=("toe_a", "current", "A.w2"), form="dae",
                  friction=friction)
    for m1, m2 in ((a.A, b.A), (a.B, b.B), (a.C, b.C), (a.D, b.D)):
        assert np.max(np.abs(m1 - m2)) <= 1e-10 * max(np.max(np.abs(m1)), 1e-300)


def test_named_signals(model, held):
    sys = linearise(model, held, outputs=("toe_a", "act0.omega_m"))
    assert sys.input_labels == ["act0_voltage"] and sys.output_labels == ["toe_a", "act0_omega_m"]
    assert sys.state_labels == list(model.states.names) and sys.state_labels[0] == "A.w1"
    # either spelling of a dotted name is accepted, and gives the same system
    same = linearise(model, held, inputs=("act0_voltage",), outputs=("toe_a", "act0_omega_m"))
    assert np.array_equal(same.C, sys.C) and np.array_equal(same.B, sys.B)
    with pytest.raises(ParameterError, match=r"unknown signal 'act9\.voltage'"):
        linearise(model, held, inputs=("act9.voltage",))


def test_held_dc_gains_match_ohm_and_statics(model, params, held):
    sys = linearise(model, held, outputs=("toe_a", "current"))
    _, K, _ = numeric_matrices(model.mesh, params)
    toe = model.dof_index("A", model.n_elements)
    compliance = np.linalg.solve(K, np.eye(len(K))[toe])[toe]
    dc = np.real(sys.dcgain()).ravel()
    assert dc[1] == pytest.approx(1 / params.R_m, rel=1e-6)                                  # stall current
    assert dc[0] == pytest.approx(params.K_t / (params.R_m * params.screw_ratio) * compliance, rel=1e-4)


def test_viscous_friction_is_the_describing_function(model, params, held):
    amplitude = 0.02
    visc = linearise(model, held, form="dae", friction="viscous", friction_amplitude=amplitude)
    free = linearise(model, held, form="dae", friction="sliding")
    n = model.mesh.n_dofs
    M, _, _ = numeric_matrices(model.mesh, params)
    damping = -M @ (visc.A - free.A)[n:2 * n, n:2 * n]                 # friction force per unit velocity
    lateral = np.array([name.startswith("A.w") for name in model.mesh.dof_names], dtype=float)
    total = lateral @ damping @ lateral                                 # uniform lateral motion of blade A
    # every element carries c_e = 4 mu m_e g / (pi V_a); the heel element moves at half speed at its
    # midpoint and passes half its load to the clamp, so it counts a quarter
    m_heel = element_sections(params, model.n_elements)[0][2]
    expected = 4 * params.mu * params.g * (params.mass - 0.75 * m_heel) / (math.pi * amplitude)
    assert total == pytest.approx(expected, rel=1e-9)


@pytest.mark.parametrize("kwargs", [dict(inputs=("act0.volt",)), dict(outputs=("toe_c",)), dict(form="sde"),
                                    dict(friction="dry"), dict(friction_amplitude=0.0)])
def test_bad_options_raise(model, held, kwargs):
    with pytest.raises(ParameterError):
        linearise(model, held, **kwargs)


def test_closed_dc_gain_is_the_rail_and_blades_in_parallel(model, params):
    from switch_casadi.analysis import operating_point_closed
    sys = linearise(model, operating_point_closed(model), outputs=("toe_a",))
    _, K, _ = numeric_matrices(model.mesh, params)
    toe = model.dof_index("A", model.n_elements)
    blade_stiffness = 1 / np.linalg.solve(K, np.eye(len(K))[toe])[toe]
    force_per_volt = params.K_t / (params.R_m * params.screw_ratio)                      # eqs 1-7 at stall
    assert np.real(sys.dcgain()) == pytest.approx(force_per_volt / (params.K_r + blade_stiffness), rel=1e-6)


# --- an independent partner for both forms: central differences of the nonlinear equations -----------------


def _scales(model):
    """A perturbation size per state: mm and mm/s for the blades and the nut, mrad for the twist, else 1."""
    return np.array([1.0 if name.endswith(("current", "omega_m", "omega_g")) else 1e-3 for name in model.states])


def _central_differences(model, op, p, outputs):
    """(A, B, C, D) of x' = f(x, u), y = h(x, a(x, u), u) by central differences of the model's own
    nonlinear functions, evaluated numerically: no CasADi derivative and no elimination involved."""
    out_index = [model.outputs.index(name) for name in outputs]

    def rates(x, u):
        return np.asarray(model.ode_function(0.0, x, u, p)).ravel()

    def ys(x, u):
        a = model.acceleration_function(0.0, x, u, p)
        return np.asarray(model.output_function(0.0, x, a, u, p)).ravel()[out_index]

    x0, u0 = np.asarray(op.x, dtype=float), np.asarray(op.u, dtype=float)
    columns = []
    for vector, scales, other in ((x0, _scales(model) * 1e-6, "x"), (u0, np.full(len(u0), 1e-6), "u")):
        cols_f, cols_h = [], []
        for k, h in enumerate(scales):
            step = np.zeros_like(vector)
            step[k] = h
            args_plus = (x0 + step, u0) if other == "x" else (x0, u0 + step)
            args_minus = (x0 - step, u0) if other == "x" else (x0, u0 - step)
            cols_f.append((rates(*args_plus) - rates(*args_minus)) / (2 * h))
            cols_h.append((ys(*args_plus) - ys(*args_minus)) / (2 * h))
        columns.append((np.array(cols_f).T, np.array(cols_h).T))
    (A, C), (B, D) = columns
    return A, B, C, D


def _assert_close_by_column(exact, reference, rel):
    """Each column within rel of that column's largest entry (the equations span 12 decades)."""
    for j in range(exact.shape[1]):
        scale = max(np.max(np.abs(reference[:, j])), 1e-300)
        assert np.max(np.abs(exact[:, j] - reference[:, j])) <= rel * scale, j


@pytest.mark.parametrize("form", ["ode", "dae"])
@pytest.mark.parametrize("where", ["held", "closed"])
def test_both_forms_match_central_differences(model, form, where):
    """The model's own friction slope ("smoothed") at a held and a closed point (contact on K_r)."""
    from switch_casadi.analysis import operating_point_closed
    op = operating_point_held(model, toe=0.05) if where == "held" else operating_point_closed(model)
    outputs = ("toe_a", "current", "actuator_force", "contact_force_a")
    sys = linearise(model, op, inputs=tuple(model.inputs.names), outputs=outputs, form=form, friction="smoothed")
    A, B, C, D = _central_differences(model, op, np.asarray(op.p, dtype=float), outputs)
    for exact, reference in ((sys.A, A), (sys.B, B), (sys.C, C), (sys.D, D)):
        _assert_close_by_column(np.asarray(exact), reference, 1e-6)


def test_sliding_is_the_jacobian_without_friction_at_a_moving_point(model, moving):
    """friction="sliding": the slopes of the model with mu = 0, at a point of a real throw."""
    sys = linearise(model, moving, outputs=("toe_a",), form="dae", friction="sliding")
    p = np.array(moving.p, dtype=float)
    p[model.parameters.index("mu")] = 0.0
    A, B, C, _ = _central_differences(model, moving, p, ("toe_a",))
    _assert_close_by_column(np.asarray(sys.A), A, 1e-6)
    _assert_close_by_column(np.asarray(sys.B), B[:, :1], 1e-6)
    assert np.asarray(sys.C) == pytest.approx(C, abs=1e-9)


def test_motor_row_is_eq_1(model, params):
    """L di/dt = V - R i - K_e omega_m (eq 1): the current's row and the voltage's column, by hand."""
    sys = linearise(model, operating_point_held(model, toe=0.05), outputs=("current",), form="dae")
    i, w = model.states.index("act0.current"), model.states.index("act0.omega_m")
    assert sys.A[i, i] == pytest.approx(-params.R_m / params.L_m, rel=1e-12)
    assert sys.A[i, w] == pytest.approx(-params.K_e / params.L_m, rel=1e-12)
    assert np.asarray(sys.B).ravel() == pytest.approx(np.eye(len(model.states))[i] / params.L_m, abs=1e-12)


def test_smoothed_friction_at_rest_is_the_viscous_slope_mu_m_g_over_eps(model, params):
    """At rest the smoothed law mu m_e g v/sqrt(v^2 + eps^2) has slope mu m_e g / eps per element;
    counted for a uniform lateral motion of blade A as in the describing-function test above."""
    op = operating_point_held(model, toe=0.05)
    smoothed = linearise(model, op, form="dae", friction="smoothed")
    free = linearise(model, op, form="dae", friction="sliding")
    n = model.mesh.n_dofs
    M, _, _ = numeric_matrices(model.mesh, params)
    damping = -M @ (smoothed.A - free.A)[n:2 * n, n:2 * n]
    lateral = np.array([name.startswith("A.w") for name in model.mesh.dof_names], dtype=float)
    m_heel = element_sections(params, model.n_elements)[0][2]
    expected = params.mu * params.g * (params.mass - 0.75 * m_heel) / params.friction_smoothing
    assert lateral @ damping @ lateral == pytest.approx(expected, rel=1e-9)


@pytest.mark.parametrize("form", ["ode", "dae"])
def test_force_input_dc_gain_in_both_forms(model, params, form):
    """A force on the toe at DC is resisted by the blade alone (the stalled motor gives constant torque)."""
    sys = linearise(model, operating_point_held(model, toe=0.05), inputs=("F_A4",), outputs=("toe_a",), form=form)
    _, K, _ = numeric_matrices(model.mesh, params)
    toe = model.dof_index("A", 4)
    assert np.real(sys.dcgain()) == pytest.approx(np.linalg.solve(K, np.eye(len(K))[toe])[toe], rel=1e-6)


def test_bad_option_messages_name_the_option(model, held):
    with pytest.raises(ParameterError, match=r"^unknown signal 'act0\.volt'; known: act0\.voltage, "):
        linearise(model, held, inputs=("act0.volt",))
    with pytest.raises(ParameterError, match=r"^form = 'sde' is not allowed; use one of ode, dae$"):
        linearise(model, held, form="sde")
    with pytest.raises(ParameterError, match=r"^friction = 'dry' is not allowed; use one of sliding, viscous, "
                                             r"smoothed$"):
        linearise(model, held, friction="dry")
    with pytest.raises(ParameterError, match=r"^friction_amplitude = 0\.0 m/s must lie in \[1e-6, 1\]$"):
        linearise(model, held, friction_amplitude=0.0)
    with pytest.raises(ParameterError, match=r"^unknown output 'toe_c'; use a model output \(toe_a, toe_b, "):
        linearise(model, held, outputs=("toe_c",))


def test_feedthrough_of_the_supply_and_the_power(model, held):
    """D by hand: supply = on * V, so d(supply)/dV = 1; power = supply * I, so d(power)/dV = I at the point."""
    sys = linearise(model, held, outputs=("supply_voltage", "power", "toe_a"))
    current = held.outputs(model)["current"]
    assert current > 0.01                                 # the stalled motor holds the bent blades
    assert np.asarray(sys.D).ravel() == pytest.approx([1.0, current, 0.0], rel=1e-12, abs=1e-15)
    assert sys.name == "switch_held"


@pytest.mark.parametrize("amplitude", [1e-6, 1.0])
def test_friction_amplitude_range_is_closed(model, held, amplitude):
    sys = linearise(model, held, friction="viscous", friction_amplitude=amplitude)
    assert np.all(np.isfinite(sys.A))
    with pytest.raises(ParameterError, match="friction_amplitude"):
        linearise(model, held, friction="viscous", friction_amplitude=amplitude * (1.5 if amplitude == 1.0 else 0.5))
