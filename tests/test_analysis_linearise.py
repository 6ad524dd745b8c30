"""Linearisation: ODE and DAE forms agree; DC gains and friction treatment against hand results."""

import math

import numpy as np
import pytest

from switch_casadi import ParameterError
from switch_casadi.analysis import linearise, operating_point_held, operating_point_moving
from switch_casadi.blade import element_sections
from switch_casadi.static import numeric_matrices


@pytest.fixture(scope="module")
def held(model):
    return operating_point_held(model, toe=0.05)


@pytest.fixture(scope="module")
def moving(model):
    return operating_point_moving(model)


@pytest.mark.parametrize("friction", ["sliding", "viscous", "smoothed"])
def test_dae_form_equals_ode_form(model, moving, friction):
    a = linearise(model, moving, inputs=("act0.voltage",), outputs=("toe_a", "current", "A.w10"), form="ode",
                  friction=friction)
    b = linearise(model, moving, inputs=("act0.voltage",), outputs=("toe_a", "current", "A.w10"), form="dae",
                  friction=friction)
    for m1, m2 in ((a.A, b.A), (a.B, b.B), (a.C, b.C), (a.D, b.D)):
        assert np.max(np.abs(m1 - m2)) <= 1e-10 * max(np.max(np.abs(m1)), 1e-300)


def test_named_signals(model, held):
    sys = linearise(model, held, outputs=("toe_a", "act0.omega_m"))
    assert sys.input_labels == ["act0_voltage"] and sys.output_labels == ["toe_a", "act0_omega_m"]
    assert sys.state_labels[0] == "A_w1" and sys.nstates == len(model.states)


def test_held_dc_gains_match_ohm_and_statics(model, params, held):
    sys = linearise(model, held, outputs=("toe_a", "current"))
    _, K, _ = numeric_matrices(model.mesh, params)
    toe = model.dof_index("A", model.n_elements)
    compliance = np.linalg.solve(K, np.eye(len(K))[toe])[toe]
    dc = np.real(sys.dcgain()).ravel()
    assert dc[1] == pytest.approx(1 / params.R_m, rel=1e-6)                                  # stall current
    assert dc[0] == pytest.approx(params.K_t / (params.R_m * params.screw_ratio) * compliance, rel=1e-4)


def test_external_force_input(params):
    from switch_casadi import SwitchModel
    m = SwitchModel(params, n_elements=6, load_points=(("A", 6),))
    op = operating_point_held(m, toe=0.05)
    sys = linearise(m, op, inputs=("F_A6",), outputs=("toe_a",))
    # at DC a constant voltage is a constant torque (omega = 0, I = V/R): only the blades resist
    _, K, _ = numeric_matrices(m.mesh, params)
    toe = m.dof_index("A", 6)
    assert np.real(sys.dcgain()) == pytest.approx(np.linalg.solve(K, np.eye(len(K))[toe])[toe], rel=1e-6)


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
