import casadi as ca
import numpy as np
import pytest

from switch_casadi import Actuator, ParameterError, StretcherBar, SwitchModel, SwitchParameters
from switch_casadi.model import (
    NORMAL,
    REVERSE,
    Names,
    as_direction,
    check_mesh_for_tolerances,
    default_bars,
    max_elements,
)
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


def test_an_event_signal_whose_rate_needs_accelerations_is_refused(params, monkeypatch):
    """The event locator needs each signal's rate from the states alone; a velocity's rate is an
    acceleration (an algebraic variable), which the model refuses to build."""
    import switch_casadi.model as model_module
    monkeypatch.setattr(model_module, "EVENT_SIGNALS", ("gap_a", "toe_a_velocity"))
    with pytest.raises(ValueError) as err:
        SwitchModel(params, 2)
    assert str(err.value) == "an event signal's rate depends on the accelerations"


def test_directions():
    assert as_direction("reverse") is REVERSE and REVERSE.opposite is NORMAL and NORMAL.gap == "gap_a"
    assert (REVERSE.closing, REVERSE.gap, REVERSE.sign) == ("B", "gap_b", -1.0)
    with pytest.raises(ParameterError) as err:
        as_direction("sideways")
    assert str(err.value) == "direction = 'sideways' is not allowed; use one of: normal, reverse"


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


# ------------------------------------------------------------------ named interface
def test_functions_have_the_documented_signatures(model):
    """The CasADi Functions are called by name too (``model.dae_function(t=..., x=...)``, generated code's
    symbols): their names and argument names are the documented (t, x, z, u, p) interface."""
    txzup = ["t", "x", "z", "u", "p"]
    signatures = {
        "dae_function": ("switch_dae", txzup, ["ode", "alg"]),
        "output_function": ("switch_outputs", txzup, ["y"]),
        "power_function": ("switch_powers", txzup, ["powers"]),
        "stored_energy_function": ("switch_stored", ["x", "p"], ["stored"]),
        "event_function": ("switch_events", txzup, ["y", "rate", "curvature"]),
        "deflection_function": ("deflection", ["x"], ["A", "B"]),
        "acceleration_function": ("accelerations", ["t", "x", "u", "p"], ["a"]),
        "ode_function": ("switch_ode", ["t", "x", "u", "p"], ["ode"]),
    }
    for attribute, (name, inputs, outputs) in signatures.items():
        f = getattr(model, attribute)
        assert (f.name(), f.name_in(), f.name_out()) == (name, inputs, outputs), attribute
    x, p = model.end_state("normal"), model.parameter_vector()
    u = model.input_vector(0.0)
    by_name = model.dae_function(t=0.0, x=x, z=np.zeros(len(model.algebraics)), u=u, p=p)
    assert np.array_equal(np.asarray(by_name["alg"]), np.asarray(model.dae_function(0.0, x, 0.0, u, p)[1]))
    dae, ode = model.dae(), model.ode(quadratures=True)
    assert set(dae) == {"t", "x", "z", "u", "p", "ode", "alg"} and set(ode) == {"t", "x", "u", "p", "ode", "quad"}
    assert "quad" in model.dae(quadratures=True) and "quad" not in model.ode()
    assert dae["x"].numel() == len(model.states) and dae["z"].numel() == len(model.algebraics)
    assert dae["u"].numel() == len(model.inputs) and dae["p"].numel() == len(model.parameters)


def test_units_of_every_signal(model, params):
    units = model.outputs.units
    assert units == {"toe_a": "m", "toe_b": "m", "toe_a_velocity": "m/s", "toe_b_velocity": "m/s", "gap_a": "m",
                     "gap_b": "m", "current": "A", "supply_voltage": "V", "motor_speed": "rad/s",
                     "actuator_force": "N", "power": "W", "contact_force_a": "N", "contact_force_b": "N",
                     "obstruction_force": "N", "penetration_a": "m", "penetration_b": "m"}
    s, z = model.states.units, model.algebraics.units
    assert (s["A.w20"], s["A.phi20"], s["B.w3_dot"], s["B.phi3_dot"]) == ("m", "rad", "m/s", "rad/s")
    assert (z["A.w20_ddot"], z["B.phi1_ddot"]) == ("m/s^2", "rad/s^2")
    assert [s[f"act0.{n}"] for n in ("current", "omega_m", "omega_g", "shaft_twist", "x_nut")] == \
        ["A", "rad/s", "rad/s", "rad", "m"]
    assert [model.inputs.units[n] for n in model.inputs] == ["V", "V/s", "-", "-"]
    assert (model.parameters.units["R_m"], model.parameters.units["K_r"], model.parameters.units["stroke"]) == \
        ("ohm", "N/m", "m")
    assert model.powers.units == dict.fromkeys(model.powers.names, "W")
    assert model.stored.units == dict.fromkeys(model.stored.names, "J")
    assert model.event_signals.names == ["gap_a", "gap_b", "current"]
    assert model.event_signals.units == {"gap_a": "m", "gap_b": "m", "current": "A"}
    assert model.parameter_vector()[model.parameters.index("K_r")] == params.K_r
    assert model.parameter_vector(params.replace(K_r=3e6))[model.parameters.index("K_r")] == 3e6


def test_names():
    names = Names([f"s{k}" for k in range(14)], ["m"] * 14)
    assert len(names) == 14 and list(names) == names.names and "s3" in names and "s14" not in names
    with pytest.raises(ParameterError) as err:
        names.index("s14")
    assert str(err.value) == ("unknown signal 's14'; known: s0, s1, s2, s3, s4, s5, s6, s7, s8, s9, s10, s11, ...")
    thirteen = Names([f"s{k}" for k in range(13)], ["m"] * 13)
    with pytest.raises(ParameterError, match=r"known: s0, s1, s2, s3, s4, s5, s6, s7, s8, s9, s10, s11, \.\.\.$"):
        thirteen.index("s13")
    twelve = Names([f"s{k}" for k in range(12)], ["m"] * 12)
    with pytest.raises(ParameterError, match=r"known: s0, s1, s2, s3, s4, s5, s6, s7, s8, s9, s10, s11$"):
        twelve.index("s12")
    short = Names(["a", "b"], ["m", "s"])
    with pytest.raises(ParameterError) as err:
        short.index("c")
    assert str(err.value) == "unknown signal 'c'; known: a, b"
    assert short.vector({"b": 2.0}).tolist() == [0.0, 2.0]
    assert short.vector({"b": 2.0}, default=[5.0, 1.0]).tolist() == [5.0, 2.0]
    assert short.vector({"b": 2.5}, default=[5, 1]).tolist() == [5.0, 2.5]      # integer defaults: still floats
    with pytest.raises(ValueError) as dup:
        Names(["a", "a"], ["m", "m"])
    assert str(dup.value) == "duplicate signal names"
    with pytest.raises(ValueError):
        Names(["a", "b"], ["m"])


def test_outputs_of_a_single_and_of_two_drives(params):
    """One drive: no per-drive forces; two: act0.force and act1.force, summed into actuator_force, the
    current the sum of the two armature currents, the supply voltage that of drive 0, the power both supplies'."""
    one = SwitchModel(params, 4)
    assert one.outputs.names == ["toe_a", "toe_b", "toe_a_velocity", "toe_b_velocity", "gap_a", "gap_b", "current",
                                 "supply_voltage", "motor_speed", "actuator_force", "power", "contact_force_a",
                                 "contact_force_b", "obstruction_force", "penetration_a", "penetration_b"]
    two = SwitchModel(params, 4, actuators=(Actuator("A"), Actuator("B", 2)))
    assert two.outputs.names[-2:] == ["act0.force", "act1.force"]
    assert two.outputs.units["act0.force"] == two.outputs.units["act1.force"] == "N"
    x = two.rest_state()
    x[two.states.index("act0.current")], x[two.states.index("act1.current")] = 3.0, 4.0
    x[two.states.index("act0.x_nut")], x[two.states.index("act1.x_nut")] = 1e-3, -2e-3
    x[two.states.index("act0.omega_m")] = 50.0
    u = two.input_vector(60.0)
    u[two.inputs.index("act1.voltage")] = 30.0
    y = dict(zip(two.outputs.names, np.asarray(two.output_function(0.0, x, np.zeros(len(two.algebraics)), u,
                                                                      two.parameter_vector())).ravel(), strict=True))
    assert y["current"] == 7.0 and y["supply_voltage"] == 60.0 and y["motor_speed"] == 50.0
    k_b = params.K_b
    assert y["act0.force"] == pytest.approx(k_b * 1e-3) and y["act1.force"] == pytest.approx(-2 * k_b * 1e-3)
    assert y["actuator_force"] == pytest.approx(-k_b * 1e-3) and y["power"] == pytest.approx(60.0 * 3.0 + 30.0 * 4.0)


def test_inputs_of_two_drives_and_load_points(params):
    m = SwitchModel(params, 4, actuators=(Actuator("A"), Actuator("B", 2)), load_points=(("A", 2), ("B", 4)))
    assert m.inputs.names == ["act0.voltage", "act0.voltage_rate", "act0.on", "act0.direction", "act1.voltage",
                              "act1.voltage_rate", "act1.on", "act1.direction", "F_A2", "F_B4"]
    assert m.input_vector().tolist() == [0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0]
    assert m.inputs.units["F_A2"] == m.inputs.units["F_B4"] == "N"
    u = m.input_vector(100.0, 20.0, on=0.0, loads={"F_B4": -5.0}, direction=REVERSE)
    assert u.tolist() == [100.0, 20.0, 0.0, -1.0, 100.0, 20.0, 0.0, -1.0, 0.0, -5.0]
    assert m.input_vector(1.0, direction="normal")[3] == 1.0 and m.input_vector(1.0, direction=-1)[7] == -1.0
    assert m.shift_inputs([100, 20, 1, 1, 0, 0, 1, 1, 0, 0], 0.525)[0] == 110.5   # integers in: floats out
    shifted = m.shift_inputs(u, 0.5)
    assert shifted.tolist() == [110.0, 20.0, 0.0, -1.0, 110.0, 20.0, 0.0, -1.0, 0.0, -5.0] and u[0] == 100.0
    assert not m.is_time_invariant(u) and m.is_time_invariant(m.input_vector(100.0, loads={"F_A2": 3.0}))
    assert m.dof_index("B", 4) == m.mesh.dof("B", 4) and m.dof_index("A", 2, "phi") == m.mesh.dof("A", 2, "phi")
    assert m.actuators == (Actuator("A", 4), Actuator("B", 2)) and m.load_points == (("A", 2), ("B", 4))


def test_load_points_and_drives_act_where_they_are_put(params):
    """Each force enters the residual M a + C v + K q - F at its own DOF, with its sign: at rest, a load F at
    a node is -F in that DOF's residual and nowhere else, a drive's linkage K_b x_nut at its node; the
    external power is F v at the loaded node."""
    m = SwitchModel(params.replace(mu=0.0), 4, actuators=(Actuator("A"), Actuator("B", 2)),
                    load_points=(("A", 2), ("B", 3)))
    x, p, z = m.rest_state(), m.parameter_vector(), np.zeros(len(m.algebraics))
    x[m.states.index("act1.x_nut")] = 1e-3
    u = m.input_vector(0.0, loads={"F_A2": 40.0, "F_B3": -70.0})
    expected = np.zeros(m.mesh.n_dofs)
    expected[m.dof_index("A", 2)] = -40.0
    expected[m.dof_index("B", 3)] = 70.0
    expected[m.dof_index("B", 2)] = -params.K_b * 1e-3
    assert np.asarray(m.dae_function(0.0, x, z, u, p)[1]).ravel() == pytest.approx(expected, rel=1e-12, abs=1e-9)
    x[m.states.index("B.w3_dot")], x[m.states.index("A.w2_dot")] = 0.02, -0.01
    powers = dict(zip(m.powers.names, np.asarray(m.power_function(0.0, x, z, u, p)).ravel(), strict=True))
    assert powers["external_work"] == pytest.approx(-70.0 * 0.02 + 40.0 * -0.01)
    shared = SwitchModel(params.replace(mu=0.0), 4, actuators=(Actuator("A"), Actuator("A")),
                         load_points=(("A", 4), ("B", 4)))
    x = shared.rest_state()     # two drives and a load on blade A's toe, a load on B's: with the rails' forces
    x[shared.states.index("act0.x_nut")], x[shared.states.index("act1.x_nut")] = 1e-3, 2e-3
    x[shared.dof_index("B", 4)] = -1e-3                                     # B 1 mm into its rail
    alg = np.asarray(shared.dae_function(0.0, x, z, shared.input_vector(0.0, loads={"F_A4": 25.0, "F_B4": 40.0}),
                                         shared.parameter_vector())[1]).ravel()
    stiffness = np.asarray(shared._stiffness(shared.parameter_vector())) @ x[:shared.mesh.n_dofs]
    rail = params.K_r * (1e-3 - params.contact_smoothing / 2)
    toe_a, toe_b = shared.dof_index("A", 4), shared.dof_index("B", 4)
    assert alg[toe_a] - stiffness[toe_a] == pytest.approx(-params.K_b * 3e-3 - 25.0, rel=1e-12)
    assert alg[toe_b] - stiffness[toe_b] == pytest.approx(-40.0 - rail, rel=1e-12)


def test_toes_on_their_rails_and_obstacles(params):
    """Eq 9 corrected, at each toe: pressed 1 mm into its rail (full contact, d > w) and moving into it, the
    contact force is K_r (d - w/2) + C_r v_in, pushing the toe out (blade A's back, B's forward); an obstacle
    sits obstruction_gap before the rail and adds its own K_obstruction spring; with no obstacle (0) none."""
    w, K, C = params.contact_smoothing, params.K_r, params.C_r
    d, v = 1e-3, 0.01
    for blocked in (False, True):
        p = params.replace(obstruction_gap=0.004 if blocked else 0.0, obstruction_gap_b=0.006 if blocked else 0.0)
        m = SwitchModel(p, 2, bars=())
        x = m.rest_state()
        n = m.mesh.n_dofs
        toe_a, toe_b = m.dof_index("A", 2), m.dof_index("B", 2)
        x[toe_a], x[n + toe_a] = p.stroke + d, v            # A past its rail, moving on
        x[toe_b], x[n + toe_b] = -d, -v                     # B past its rail (at 0), moving on
        z, u, pv = np.zeros(n), m.input_vector(0.0), m.parameter_vector()
        y = dict(zip(m.outputs.names, np.asarray(m.output_function(0.0, x, z, u, pv)).ravel(), strict=True))
        assert y["penetration_a"] == pytest.approx(d) and y["penetration_b"] == pytest.approx(d)
        assert y["contact_force_a"] == pytest.approx(K * (d - w / 2) + C * v, rel=1e-12)
        assert y["contact_force_b"] == pytest.approx(K * (d - w / 2) + C * v, rel=1e-12)
        obstacle_a = p.K_obstruction * (0.004 + d - w / 2) + C * v if blocked else 0.0
        obstacle_b = p.K_obstruction * (0.006 + d - w / 2) + C * v if blocked else 0.0
        assert y["obstruction_force"] == pytest.approx(obstacle_a + obstacle_b, rel=1e-12)
        # the residual M a + C v + K q - F: the rail's force is -F at A's toe (pushing back), +F at B's
        free = SwitchModel(params, 2, bars=())
        alg = np.asarray(m.dae_function(0.0, x, z, u, pv)[1]).ravel()
        alg_free = np.asarray(free.dae_function(0.0, x, z, u, free.parameter_vector())[1]).ravel()
        assert alg[toe_a] - alg_free[toe_a] == pytest.approx(0.0 if not blocked else obstacle_a, rel=1e-9)
        assert alg[toe_b] - alg_free[toe_b] == pytest.approx(0.0 if not blocked else -obstacle_b, rel=1e-9)
        powers = dict(zip(m.powers.names, np.asarray(m.power_function(0.0, x, z, u, pv)).ravel(), strict=True))
        assert powers["contact_damping"] == pytest.approx(2 * C * v**2, rel=1e-12)
        assert powers["obstruction_damping"] == pytest.approx(2 * C * v**2 if blocked else 0.0, rel=1e-12)
        stored = dict(zip(m.stored.names, np.asarray(m.stored_energy_function(x, pv)).ravel(), strict=True))
        spring = K * (d**2 / 2 - w * d / 2 + w**2 / 6)
        obstacles = (p.K_obstruction * ((0.004 + d)**2 / 2 - w * (0.004 + d) / 2 + w**2 / 6)
                     + p.K_obstruction * ((0.006 + d)**2 / 2 - w * (0.006 + d) / 2 + w**2 / 6)) if blocked else 0.0
        assert stored["contact_springs"] == pytest.approx(2 * spring + obstacles, rel=1e-9)


def test_defaults_of_a_model(params):
    m = SwitchModel()
    assert m.params == params and m.n_elements == 20 and m.mesh.tapered is True
    assert m.actuators == (Actuator("A", 20),) and m.mesh.bars == (StretcherBar(20), StretcherBar(15))
    assert SwitchModel(params, 6, bars=(StretcherBar(4, rigid=True),)).mesh.bars == (StretcherBar(4, rigid=True),)
    assert SwitchModel(params, 4, load_points=(("B", np.int64(3)),)).load_points == (("B", 3),)
    assert SwitchModel(params, 4, bars=[StretcherBar(4)]).mesh.bars == (StretcherBar(4),)
    with pytest.raises(ParameterError, match="n_elements = 1 is not allowed"):
        SwitchModel(params, 1)
    with pytest.raises(ParameterError) as err:
        SwitchModel(params, 4, actuators=())
    assert str(err.value) == "actuators: at least one actuator is needed"
    with pytest.raises(ParameterError) as err:
        SwitchModel({"R_m": 2.6})
    assert str(err.value) == "params must be a SwitchParameters, got dict"
    with pytest.raises(ParameterError, match="outside the mesh"):
        SwitchModel(params, 4, load_points=(("B", 5),))


def test_uniform_model_toe_stiffness_is_the_cantilever(params):
    """tapered=False reaches the blades: with no bars and the nut held, the static toe stiffness of a uniform
    blade on cubic elements is exactly 3 EI / L^3 (Euler-Bernoulli), plus the linkage K_b at blade A's toe."""
    m = SwitchModel(params, 4, bars=(), tapered=False)
    K = np.asarray(m._stiffness(m.parameter_vector()))
    compliance = np.linalg.inv(K)
    toe_a, toe_b = m.dof_index("A", 4), m.dof_index("B", 4)
    cantilever = 3 * params.E * params.I / params.length**3
    assert 1 / compliance[toe_b, toe_b] == pytest.approx(cantilever, rel=1e-12)
    assert 1 / compliance[toe_a, toe_a] == pytest.approx(cantilever, rel=1e-12)   # K holds the blades only
    assert SwitchModel(params, 4, bars=()).mesh.tapered and not m.mesh.tapered


@pytest.mark.parametrize("n,second", [(20, 15), (40, 30), (4, 3), (3, 2), (2, 1)])
def test_default_bars_at_the_toe_and_three_quarters(n, second):
    assert default_bars(n) == (StretcherBar(n), StretcherBar(second))


def test_mesh_limits_by_tolerance():
    """MESH_LIMITS by the tighter tolerance, bounds included; beyond every bound the 20-element floor."""
    assert max_elements(1e-2, 1.0) == 2000 and max_elements(1.0, 1e-3) == 1500 and max_elements(5e-3, 1e-2) == 1500
    assert max_elements(1e-6, 1e-6) == 1000 and max_elements(9e-7, 1e-3) == 400 and max_elements(1e-10, 1) == 80
    assert max_elements(1e-12, 1e-12) == 20 and max_elements(0.0, 0.0) == 20 and max_elements(-1.0, 1.0) == 20
    check_mesh_for_tolerances(800, 1e-4, 1e-4)    # at the limit
    with pytest.raises(ParameterError) as err:
        check_mesh_for_tolerances(801, 1e-4, 1e-3)
    assert str(err.value) == ("n_elements = 801 is finer than a throw integrates at rtol = 0.0001, atol = 0.001: at "
                              "most 800 elements per blade there; up to 1000 at rtol = atol = 1e-06. 20-40 elements "
                              "converge the throw (README: mesh range)")
    with pytest.raises(ParameterError) as err:
        check_mesh_for_tolerances(2001, 1e-2, 1e-2)
    assert str(err.value) == ("n_elements = 2001 is finer than a throw integrates at rtol = 0.01, atol = 0.01: at "
                              "most 2000 elements per blade there. 20-40 elements converge the throw (README: mesh "
                              "range)")
    with pytest.raises(ParameterError, match=r"; up to 1500 at rtol = atol = 0\.001\."):
        check_mesh_for_tolerances(1500, 1e-4, 1e-4)


def test_end_states_with_rigid_bars_and_two_drives(params):
    """The normal end on other structures: rigid bars (merged DOFs, no link rows) and a drive at each toe
    (every nut at the same travel, so by symmetry each carries half; two drives on one toe share it alike);
    blade A on its rail, B following, the
    drives together carrying the pair's force (static FE, an independent solve); a small preload on the
    quadratic onset (d < w) pressed as asked."""
    bars = (StretcherBar(10, rigid=True), StretcherBar(8, rigid=True))
    for m in (SwitchModel(params, 10, bars=bars), SwitchModel(params, 10, actuators=(Actuator("A"), Actuator("B"))),
              SwitchModel(params, 10, actuators=(Actuator("A"), Actuator("A")))):   # two drives on one toe
        x = m.end_state()
        p, u = m.parameter_vector(), m.input_vector(0.0)
        y = dict(zip(m.outputs.names, np.asarray(m.output_function(0.0, x, m.consistent_algebraics(x, u, p), u, p))
                     .ravel(), strict=True))
        assert y["gap_a"] == pytest.approx(0.0, abs=1e-15) and y["toe_b"] == pytest.approx(params.stroke, rel=1e-12)
        force = pair_toe_force(params, params.stroke, 10, bars=m.mesh.bars)
        assert y["actuator_force"] == pytest.approx(force, rel=1e-9)
        nuts = [x[m.states.index(f"act{j}.x_nut")] for j in range(len(m.actuators))]
        assert nuts == pytest.approx([nuts[0]] * len(nuts), rel=1e-15)
        if len(nuts) == 2:
            assert (y["act0.force"], y["act1.force"]) == pytest.approx((force / 2, force / 2), rel=1e-9)
        a_def, b_def = (np.asarray(d).ravel() for d in m.deflection_function(x))
        assert len(a_def) == 11 and a_def[0] == 0.0 and a_def[-1] == pytest.approx(params.stroke, rel=1e-12)
        assert a_def[8] == pytest.approx(b_def[8], rel=1e-12) and a_def[5] == x[m.dof_index("A", 5)]
    soft = SwitchModel(params, 4)
    x = soft.end_state("normal", preload=0.05)   # 0.05 N: d = sqrt(2 w F / K) = 0.45 um < w = 20 um
    y = np.asarray(soft.output_function(0.0, x, np.zeros(len(soft.algebraics)), soft.input_vector(0.0),
                                        soft.parameter_vector())).ravel()
    assert y[soft.outputs.index("contact_force_a")] == pytest.approx(0.05, rel=1e-9)
    assert y[soft.outputs.index("penetration_a")] == pytest.approx(np.sqrt(2 * 2e-5 * 0.05 / params.K_r), rel=1e-9)
    joint = soft.end_state("normal", preload=params.K_r * params.contact_smoothing / 2)   # d = w exactly
    assert joint[soft.dof_index("A", 4)] == pytest.approx(params.stroke + params.contact_smoothing, rel=1e-12)
    for changed in (params.replace(K_b=2 * params.K_b), params.replace(E=1.5 * params.E)):   # params reach the solve
        x = soft.end_state("normal", params=changed)
        u, pv = soft.input_vector(0.0), soft.parameter_vector(changed)
        y = np.asarray(soft.output_function(0.0, x, np.zeros(len(soft.algebraics)), u, pv)).ravel()
        assert y[soft.outputs.index("actuator_force")] == pytest.approx(pair_toe_force(changed, changed.stroke, 4),
                                                                        rel=1e-9)
    stiff = soft.end_state("normal", params=params.replace(K_b=2 * params.K_b))
    assert stiff[soft.states.index("act0.x_nut")] < soft.end_state("normal")[soft.states.index("act0.x_nut")]


@pytest.mark.parametrize("preload", [float("nan"), float("inf"), "1 kN", None])
def test_end_state_refuses_a_bad_preload(model, preload):
    with pytest.raises(ParameterError) as err:
        model.end_state(preload=preload)
    assert str(err.value) == f"preload = {preload!r} N must be a number >= 0"


def test_end_state_refuses_an_obstacle_where_the_blade_is_held(model):
    with pytest.raises(ParameterError) as err:
        model.end_state("reverse", params=SwitchParameters(obstruction_gap_b=0.01))
    assert str(err.value) == ("obstruction_gap_b = 0.01 m puts an obstacle where blade B is held at the reverse end; "
                              "an obstruction sits in the open blade's gap")
    assert model.end_state("reverse", params=SwitchParameters(obstruction_gap=0.01))[0] == 0.0   # A's gap: fine


def test_event_rates_of_a_ramp_and_of_blade_b(model):
    """Along the DAE: gap_b's rate is B's toe velocity and its curvature B's toe acceleration; the current's
    curvature is eq 1 differentiated by hand, (V' - R_m i' - K_e omega_m') / L_m with V' the ramp's slope."""
    p = model.parameter_vector()
    rng = np.random.default_rng(7)
    x = 1e-3 * rng.standard_normal(len(model.states))
    x[model.states.index("act0.current")], x[model.states.index("act0.omega_m")] = 20.0, 200.0
    u = model.input_vector(80.0, 40.0)
    z = model.consistent_algebraics(x, u, p, t=0.3)
    y, rate, curvature = (np.asarray(v).ravel() for v in model.event_function(0.3, x, z, u, p))
    ode = np.asarray(model.dae_function(0.3, x, z, u, p)[0]).ravel()
    g, c = model.event_signals.index("gap_b"), model.event_signals.index("current")
    assert y[g] == x[model.states.index("B.w20")] and rate[g] == x[model.states.index("B.w20_dot")]
    assert curvature[g] == pytest.approx(z[model.algebraics.index("B.w20_ddot")], rel=1e-12)
    prm = model.params
    di, dw = ode[model.states.index("act0.current")], ode[model.states.index("act0.omega_m")]
    assert y[c] == 20.0 and rate[c] == pytest.approx((80.0 + 40.0 * 0.3 - prm.R_m * 20.0 - prm.K_e * 200.0) / prm.L_m)
    assert curvature[c] == pytest.approx((40.0 - prm.R_m * di - prm.K_e * dw) / prm.L_m, rel=1e-9)


def test_quadratures_need_no_accelerations(model):
    """The ODE form integrates the powers with the accelerations set to 0: they must not depend on them (the
    DAE form's quad, at the consistent accelerations, is the same)."""
    rng = np.random.default_rng(11)
    x = 1e-2 * rng.standard_normal(len(model.states))
    u, p = model.input_vector(100.0, 5.0), model.parameter_vector()
    z = model.consistent_algebraics(x, u, p, t=0.1)
    ode = model.ode(quadratures=True)
    quad_ode = ca.Function("q", [ode["t"], ode["x"], ode["u"], ode["p"]], [ode["quad"], ode["ode"]])
    dae = model.dae(quadratures=True)
    quad_dae = ca.Function("q", [dae["t"], dae["x"], dae["z"], dae["u"], dae["p"]], [dae["quad"], dae["ode"]])
    q1, f1 = (np.asarray(v).ravel() for v in quad_ode(0.1, x, u, p))
    q2, f2 = (np.asarray(v).ravel() for v in quad_dae(0.1, x, z, u, p))
    assert q1 == pytest.approx(q2, rel=1e-12, abs=1e-12) and f1 == pytest.approx(f2, rel=1e-9, abs=1e-9)
    assert q1[model.powers.index("supply")] == pytest.approx(100.5 * x[model.states.index("act0.current")])


def test_nominal_magnitudes_are_the_size_of_a_throw(model, throw):
    """The error weights of the integrators: within a factor 3 of each kind of variable's peak in the Fig 7
    throw (the toe and nut travel, speeds, the current); the values themselves are a regression pin (a change
    re-weights every integration, so it must be deliberate)."""
    x_nom, z_nom = model.nominal_magnitudes()
    assert len(x_nom) == len(model.states) and len(z_nom) == len(model.algebraics)
    peaks = {name: np.abs(throw.X[:, model.states.index(name)]).max()
             for name in ("A.w20", "A.w20_dot", "act0.current", "act0.omega_m", "act0.omega_g", "act0.x_nut")}
    for name, peak in peaks.items():
        assert 1 / 3 < x_nom[model.states.index(name)] / peak < 3, name
    pinned = {"A.w20": 0.1, "B.phi7": 0.02, "A.w3_dot": 0.05, "B.phi20_dot": 0.01, "act0.current": 40.0,
              "act0.omega_m": 400.0, "act0.omega_g": 400.0, "act0.shaft_twist": 1e-3, "act0.x_nut": 0.1}
    assert {n: x_nom[model.states.index(n)] for n in pinned} == pinned
    assert (z_nom[model.algebraics.index("A.w5_ddot")], z_nom[model.algebraics.index("B.phi5_ddot")]) == (1.0, 0.2)


@pytest.mark.parametrize("tapered", [True, False])
def test_damping_powers_are_the_assembled_quadratic_forms(params, tapered):
    """The Rayleigh power, summed element by element in closed form (_mass_form, _stiffness_form), is
    v'(a0 M + a1 K_blades) v of the assembled matrices (blade.py, eqs 18-19, 26), and the bars' v' C_bars v,
    at random velocities, with a0 and a1 each alone and together."""
    m = SwitchModel(params, 5, bars=(StretcherBar(5), StretcherBar(3)), tapered=tapered)
    M, K_blades, _, C_bars = (np.array(ca.evalf(a)) for a in m.mesh.matrices(params))
    n = m.mesh.n_dofs
    rng = np.random.default_rng(13)
    for a0, a1 in ((params.a0, params.a1), (2.5, 0.0), (0.0, 0.3)):
        p = params.replace(a0=a0, a1=a1)
        x = m.rest_state()
        v = rng.normal(size=n) * 0.05
        x[n:2 * n] = v
        powers = dict(zip(m.powers.names, np.asarray(m.power_function(
            0.0, x, np.zeros(n), m.input_vector(0.0), m.parameter_vector(p))).ravel(), strict=True))
        assert powers["rayleigh_damping"] == pytest.approx(v @ (a0 * M + a1 * K_blades) @ v, rel=1e-12)
        assert powers["bar_dampers"] == pytest.approx(v @ C_bars @ v, rel=1e-12)


@pytest.mark.parametrize("direction,preload", [("normal", 0.0), ("normal", 2000.0), ("reverse", 500.0)])
def test_end_states_with_rigid_bars_are_static_equilibria(params, direction, preload):
    """With rigid bars an end state is an exact equilibrium of the blades in the DAE itself (a separate path
    from end_state's own solve): the consistent accelerations vanish. The drive then holds the closing toe
    against the pair's bending and the rail's preload, so its force is the pair's toe force at that toe
    position (static FE) plus the preload. (Spring-damper bars at no extension are links only over a throw:
    there the DAE's blades are not at rest, end_state's docstring.)"""
    bars = (StretcherBar(10, rigid=True), StretcherBar(8, rigid=True))
    m = SwitchModel(params, 10, bars=bars)
    x = m.end_state(direction, preload=preload)
    u, p = m.input_vector(0.0, direction=direction), m.parameter_vector()
    z = m.consistent_algebraics(x, u, p)
    assert np.abs(z).max() < 1e-7     # roundoff of the stiff contact; 1 N unbalanced at the toe gives 2 m/s^2
    y = dict(zip(m.outputs.names, np.asarray(m.output_function(0.0, x, z, u, p)).ravel(), strict=True))
    toe, sign = (y["toe_a"], 1.0) if direction == "normal" else (y["toe_b"], -1.0)
    assert y["actuator_force"] == pytest.approx(pair_toe_force(params, toe, 10, bars=bars) + sign * preload,
                                                rel=1e-9, abs=1e-6)


@pytest.mark.parametrize("failed", [(0,), (1,)])
def test_the_supply_a_logger_records_is_a_supplied_drives(failed):
    """supply_voltage is the voltage at a drive that is fed: with one of two drives failed (0 V), the other's."""
    from switch_casadi.variants import FailedDriveModel
    m = FailedDriveModel(n_elements=4, actuators=(Actuator("A", 4), Actuator("B", 4)), failed=failed)
    u, p = m.input_vector(120.0), m.parameter_vector()
    y = dict(zip(m.outputs.names, np.asarray(m.output_function(
        0.0, m.rest_state(), np.zeros(len(m.algebraics)), u, p)).ravel(), strict=True))
    assert y["supply_voltage"] == 120.0
    assert u[m.inputs.index(f"act{failed[0]}.voltage")] == 0.0
