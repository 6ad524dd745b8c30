"""Operating points: they satisfy the model's equations and independent statics/electrics."""

import numpy as np
import pytest

from switch_casadi import ParameterError
from switch_casadi.analysis import operating_point, operating_point_closed, operating_point_held, operating_point_moving
from switch_casadi.static import numeric_matrices


@pytest.fixture(scope="module")
def held(model):
    return operating_point_held(model, toe=0.05)


def test_held_is_an_equilibrium_with_the_static_fe_force(model, params, held):
    ode, alg = (np.asarray(v).ravel() for v in model.dae_function(0.0, held.x, held.z, held.u, held.p))
    assert np.max(np.abs(ode)) < 1e-9 and np.max(np.abs(alg)) < 1e-6
    y = held.outputs(model)
    assert y["toe_a"] == pytest.approx(0.05, abs=1e-12)
    # independent: the pair's static FE compliance at the toe, force from the motor by eqs 1-7
    _, K, _ = numeric_matrices(model.mesh, params)
    toe = model.dof_index("A", model.n_elements)
    compliance = np.linalg.solve(K, np.eye(len(K))[toe])[toe]
    assert y["actuator_force"] == pytest.approx(0.05 / compliance, rel=1e-6)
    assert y["current"] == pytest.approx(y["supply_voltage"] / params.R_m, rel=1e-9)         # stalled: Ohm
    assert y["actuator_force"] * params.screw_ratio == pytest.approx(params.K_t * y["current"], rel=1e-6)


def test_closed_presses_with_the_requested_force(model, params):
    op = operating_point_closed(model, contact_force=1500.0)
    y = op.outputs(model)
    assert y["contact_force_a"] == pytest.approx(1500.0, rel=1e-9)
    assert y["penetration_a"] == pytest.approx(1500.0 / params.K_r + params.contact_smoothing / 2, rel=1e-6)


def test_moving_point_passes_mid_stroke_at_the_speed(model, params):
    op = operating_point_moving(model, speed=0.03)
    y = op.outputs(model)
    assert y["toe_a"] == pytest.approx(0.05, abs=1e-8)
    assert y["toe_a_velocity"] == pytest.approx(0.03, rel=1e-6)
    # eq 1: the supply balances R*I + back-emf (+ a tiny L di/dt along the throw)
    i, w = y["current"], y["motor_speed"]
    di = op.xdot[model.states.index("act0.current")]
    assert y["supply_voltage"] == pytest.approx(params.R_m * i + params.K_e * w + params.L_m * di, rel=1e-9)
    assert w == pytest.approx(0.03 / params.screw_ratio, rel=0.01)      # nut and toe move together
    assert op.friction == "sliding"


def test_custom_point_has_consistent_accelerations(model):
    x = model.rest_state()
    op = operating_point(model, x, model.input_vector(10.0))
    assert np.max(np.abs(np.asarray(model.dae_function(0.0, op.x, op.z, op.u, op.p)[1]))) < 1e-8
    assert op.xdot[model.states.index("act0.current")] == pytest.approx(10.0 / 0.0108)


@pytest.mark.parametrize("call", [
    lambda m: operating_point_held(m, toe=-0.01), lambda m: operating_point_held(m, toe=0.2),
    lambda m: operating_point_moving(m, speed=0.0), lambda m: operating_point_moving(m, speed=-0.01),
    lambda m: operating_point_moving(m, toe=0.1), lambda m: operating_point_closed(m, contact_force=-5.0),
    lambda m: operating_point(m, [0.0, 1.0], m.input_vector(0.0)),
])
def test_bad_operating_points_raise(model, call):
    with pytest.raises(ParameterError, match=r"allowed|must be"):
        call(model)


def test_parameters_change_without_a_rebuild(model, params, held):
    stronger = params.replace(K_t=2 * params.K_t)
    op = operating_point_held(model, toe=0.05, params=stronger)
    assert op.u[model.inputs.index("act0.voltage")] == pytest.approx(held.u[model.inputs.index("act0.voltage")] / 2,
                                                                      rel=1e-9)
    slow = operating_point_moving(model, speed=0.035, params=params.replace(mu=0.1))
    assert slow.outputs(model)["actuator_force"] < operating_point_moving(model).outputs(model)["actuator_force"]
