import casadi as ca
import numpy as np
import pytest

from switch_casadi import Actuator, ParameterError, StretcherBar, SwitchModel, SwitchParameters
from switch_casadi.model import NORMAL, REVERSE, as_direction
from switch_casadi.result import ENERGY_IN
from switch_casadi.static import pair_toe_force


def test_sizes_and_names(model):
    assert len(model.states) == 2 * 80 + 5 and len(model.algebraics) == 80
    assert model.inputs.names == ["act0.voltage", "act0.voltage_rate", "act0.on", "act0.direction"]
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
    assert "act1.current" in m.states and "act1.force" in m.outputs and len(m.inputs) == 8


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
    assert names == {"toe_a": "A.w20", "toe_b": "B.w20", "gap_b": "B.w20", "toe_a_velocity": "A.w20_dot",
                     "toe_b_velocity": "B.w20_dot", "current": "act0.current", "motor_speed": "act0.omega_m"}


def test_energy_balance_holds_at_any_state():
    """The power terms are derived right (drive_equations, model): along the DAE, the rate of change of
    every stored energy (by differentiation, at consistent accelerations) equals energy in minus lost, at
    states with the toes in both rails' contact and both obstacles, friction, a ramp and an external load."""
    params = SwitchParameters(obstruction_gap=0.03, obstruction_gap_b=0.02, R_brake=0.7)
    m = SwitchModel(params, n_elements=6, actuators=(Actuator("A"), Actuator("B", 4)), load_points=(("A", 3),))
    x, p = m.x, m.p
    stored = m.stored_energy_function(x, p)
    grad = ca.Function("grad", [x, p], [ca.jacobian(ca.sum1(stored), x)])
    rng = np.random.default_rng(5)
    pv = m.parameter_vector()
    toe_a, toe_b = m.states.index("A.w6"), m.states.index("B.w6")
    for toes, on in (((0.1 + 3e-4, 0.03), 1.0), ((0.075, 0.02 - 1e-5), 0.0), ((0.05, -1e-4), 1.0)):
        x0 = rng.normal(size=len(m.states)) * 1e-2
        x0[[toe_a, toe_b]] = toes
        u = m.input_vector(100.0, 30.0, on=on, loads={"F_A3": 250.0}, direction=-1.0 if on == 0 else 1.0)
        z0 = m.consistent_algebraics(x0, u, pv, t=0.2)
        ode, _ = m.dae_function(0.2, x0, z0, u, pv)
        rate = float(np.asarray(grad(x0, pv)).ravel() @ np.asarray(ode).ravel())
        powers = dict(zip(m.powers.names, np.asarray(m.power_function(0.2, x0, z0, u, pv)).ravel(), strict=True))
        net = sum(powers[k] for k in ENERGY_IN) - sum(v for k, v in powers.items() if k not in ENERGY_IN)
        scale = sum(abs(v) for v in powers.values())
        assert rate == pytest.approx(net, abs=1e-9 * scale)
        assert powers["obstruction_damping"] > 0 or powers["contact_damping"] > 0


def test_directions():
    assert as_direction("reverse") is REVERSE and REVERSE.opposite is NORMAL and NORMAL.gap == "gap_a"
    assert (REVERSE.closing, REVERSE.gap, REVERSE.sign) == ("B", "gap_b", -1.0)
    with pytest.raises(ParameterError, match="direction = 'sideways'"):
        as_direction("sideways")


def test_input_vector_sets_the_relay(model):
    u = model.input_vector(120.0, direction="reverse")
    assert u[model.inputs.index("act0.direction")] == -1.0 and u[model.inputs.index("act0.voltage")] == 120.0
    assert model.input_vector(1.0)[model.inputs.index("act0.direction")] == 1.0
    y = np.asarray(model.output_function(0.0, model.rest_state(), np.zeros(len(model.algebraics)), u,
                                         model.parameter_vector())).ravel()
    assert y[model.outputs.index("supply_voltage")] == -120.0     # the relay reverses the armature
    with pytest.raises(ParameterError, match=r"direction = 0\.5"):
        model.input_vector(120.0, direction=0.5)


def test_end_states(model, params):
    """The normal end: blade A just on its rail, B following it through the bars (links over a throw),
    the linkage carrying the pair's bending force (static FE of the pair, an independent solve)."""
    x = model.end_state("normal")
    p, u = model.parameter_vector(), model.input_vector(0.0)
    y = dict(zip(model.outputs.names, np.asarray(model.output_function(
        0.0, x, model.consistent_algebraics(x, u, p), u, p)).ravel(), strict=True))
    assert y["gap_a"] == pytest.approx(0.0, abs=1e-15) and y["toe_b"] == pytest.approx(params.stroke, rel=1e-12)
    assert y["contact_force_a"] == 0.0 and y["gap_b"] == pytest.approx(params.stroke)
    assert y["actuator_force"] == pytest.approx(pair_toe_force(params, params.stroke), rel=1e-9)
    assert np.array_equal(model.end_state("reverse"), model.rest_state())
    pressed = model.end_state("normal", preload=2000.0)
    y = np.asarray(model.output_function(0.0, pressed, np.zeros(len(model.algebraics)), u, p)).ravel()
    assert y[model.outputs.index("contact_force_a")] == pytest.approx(2000.0, rel=1e-9)
    reverse = model.end_state("reverse", preload=500.0)
    y = np.asarray(model.output_function(0.0, reverse, np.zeros(len(model.algebraics)), u, p)).ravel()
    assert y[model.outputs.index("contact_force_b")] == pytest.approx(500.0, rel=1e-9)


@pytest.mark.parametrize("kwargs,match", [(dict(preload=-1.0), "preload"), (dict(direction="up"), "direction"),
                                          (dict(params=SwitchParameters(obstruction_gap=0.01)), "obstruction_gap")])
def test_bad_end_states(model, kwargs, match):
    with pytest.raises(ParameterError, match=match):
        model.end_state(**{"direction": "normal", **kwargs})


def test_event_function_rates_are_states_and_accelerations(model, throw):
    """A gap's rate is minus the toe's velocity and its curvature minus the toe's acceleration (an
    algebraic variable); the current's rate is eq 1."""
    k = 2500
    x, z, u, p = throw.X[k], throw.Z[k], throw.U[k], model.parameter_vector()
    y, rate, curvature = (np.asarray(v).ravel() for v in model.event_function(throw.t[k] - 1.0, x, z, u, p))
    g = model.event_signals.index("gap_a")
    assert y[g] == pytest.approx(throw["gap_a"][k], abs=1e-15)
    assert rate[g] == pytest.approx(-x[model.states.index("A.w20_dot")], rel=1e-12)
    assert curvature[g] == pytest.approx(-z[model.algebraics.index("A.w20_ddot")], rel=1e-12)
    ode, _ = model.dae_function(throw.t[k] - 1.0, x, z, u, p)
    c = model.event_signals.index("current")
    assert rate[c] == pytest.approx(float(ode[model.states.index("act0.current")]), rel=1e-12)
