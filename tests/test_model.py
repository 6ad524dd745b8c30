import casadi as ca
import numpy as np
import pytest

from switch_casadi import Actuator, ParameterError, StretcherBar, SwitchModel


def test_sizes_and_names(model):
    assert len(model.states) == 2 * 80 + 5 and len(model.algebraics) == 80
    assert model.inputs.names == ["act0.voltage", "act0.voltage_rate", "act0.on"]
    assert "toe_a" in model.outputs and model.outputs.units["current"] == "A"
    assert model.states.index("act0.x_nut") == len(model.states) - 1 or "act0.x_nut" in model.states


def test_rest_is_an_exact_equilibrium(model):
    x, p = model.rest_state(), model.parameter_vector()
    u = model.input_vector(0.0)
    ode, alg = model.dae_function(0.0, x, np.zeros(len(model.algebraics)), u, p)
    assert np.abs(np.asarray(ode)).max() == 0 and np.abs(np.asarray(alg)).max() == 0


def test_ode_form_solves_the_dae_residual(model):
    rng = np.random.default_rng(1)
    x = 1e-3 * rng.standard_normal(len(model.states))
    u, p = model.input_vector(120.0), model.parameter_vector()
    a = model.consistent_algebraics(x, u, p)
    _, alg = model.dae_function(0.0, x, a, u, p)
    assert np.abs(np.asarray(alg)).max() < 1e-6 * np.abs(np.asarray(model.dae_function(0.0, x, 0 * a, u, p)[1])).max()
    xdot = np.asarray(model.ode_function(0.0, x, u, p)).ravel()
    ode, _ = model.dae_function(0.0, x, a, u, p)
    assert xdot == pytest.approx(np.asarray(ode).ravel(), rel=1e-9, abs=1e-9)


def test_dae_jacobian_is_sparse_and_linear_in_the_mesh(params):
    """Mass matrix kept in the residual: the Jacobian's non-zeros grow like N, not N^2."""
    nnz = []
    for n in (10, 20, 40):
        m = SwitchModel(params, n)
        nnz.append(ca.jacobian(m.dae()["alg"], ca.vertcat(m.x, m.z)).nnz())
    assert nnz[2] / nnz[1] == pytest.approx(2.0, rel=0.05) and nnz[1] / nnz[0] == pytest.approx(2.0, rel=0.1)


def test_load_point_static_equilibrium_matches_static_fe(params):
    """A constant force at blade A's toe: the DAE's static stiffness is the static FE one plus the linkage."""
    from switch_casadi.static import blade_static
    m = SwitchModel(params.replace(mu=0.0), n_elements=8, bars=(), load_points=(("A", 8),))
    n = m.mesh.n_dofs
    K = ca.Function("K", [m.x, m.p], [ca.jacobian(m.dae()["alg"], m.x)[:, :n]])
    x = m.rest_state()
    u = m.input_vector(0.0, loads={"F_A8": 100.0})
    alg0 = np.asarray(m.dae_function(0.0, x, np.zeros(n), u, m.parameter_vector())[1]).ravel()
    Kq = np.asarray(K(x, m.parameter_vector()))
    q = np.linalg.solve(Kq, -alg0)
    w = [q[m.dof_index("A", k)] for k in range(1, 9)]
    compliance = blade_static(params, [(params.length, 1.0)], 8, tapered=True)[-1]
    # with the nut held, the linkage K_b is a grounded spring at the loaded DOF: P / (k_toe + K_b)
    assert w[-1] == pytest.approx(100.0 / (1 / compliance + params.K_b), rel=1e-9)


def test_rigid_bars_merge_dofs(params):
    m = SwitchModel(params, 10, bars=(StretcherBar(10, rigid=True), StretcherBar(7, rigid=True)))
    assert len(m.algebraics) == 40 - 2 and "AB.w10_ddot" in m.algebraics


def test_distributed_actuators(params):
    m = SwitchModel(params, 10, actuators=(Actuator("A", 10), Actuator("B", 5)))
    assert "act1.current" in m.states and "act1.force" in m.outputs and len(m.inputs) == 6


@pytest.mark.parametrize("kwargs,match", [
    (dict(actuators=(Actuator("A", 21),)), "outside the mesh"),
    (dict(actuators=(Actuator("C", 5),)), "blade = 'C'"),
    (dict(actuators=()), "at least one actuator"),
    (dict(load_points=(("A", 0),)), "outside the mesh"),
    (dict(params="defaults"), "SwitchParameters"),
])
def test_bad_structure(params, kwargs, match):
    with pytest.raises(ParameterError, match=match):
        SwitchModel(**{"params": params, "n_elements": 20, **kwargs})


def test_unknown_signal_name(model):
    with pytest.raises(ParameterError, match="unknown signal 'toe_c'"):
        model.outputs.index("toe_c")


def test_outputs_that_are_states_are_named(model):
    """Outputs equal to a state as it is are read from X, never evaluated."""
    names = {out: model.states.names[i] for out, i in model.output_states.items()}
    assert names == {"toe_a": "A.w20", "toe_b": "B.w20", "toe_a_velocity": "A.w20_dot",
                     "toe_b_velocity": "B.w20_dot", "current": "act0.current", "motor_speed": "act0.omega_m"}
