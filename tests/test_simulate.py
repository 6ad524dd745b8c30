import math

import numpy as np
import pytest

from switch_casadi import Integrator, ParameterError, SimulationError, simulate
from switch_casadi.blade import element_sections
from switch_casadi.simulate import _Trace
from switch_casadi.static import blade_static, toe_stiffness
from switch_casadi.supervisor import VoltageProfile


def test_fig7_throw_events(throw):
    s = throw.summary()
    assert 3.4 <= s["closed_at_s"] <= 4.1
    assert 0 < s["motor_off_at_s"] - s["closed_at_s"] < 0.2 and s["off_reason"] == "end of stroke"
    assert s["detected_at_s"] < s["closed_at_s"]
    after = (throw.t >= s["motor_off_at_s"]) & (throw.t <= s["motor_off_at_s"] + 2)
    assert np.ptp(throw["toe_a"][after]) < 1e-3           # the lock holds the toe
    assert throw["toe_a"][-1] == pytest.approx(0.1, abs=1e-3)
    assert throw["toe_b"][-1] == pytest.approx(0.1, abs=2e-3)   # blade B follows through the bars


def test_inrush_is_bounded_by_stall_current(throw, params):
    peak = throw["current"].max()
    assert 0.8 * 120 / params.R_m < peak < 120 / params.R_m   # 46 A stall, the rotor starts turning


def test_mid_throw_speed_matches_hand_derived_steady_state(throw, params):
    """Steady motor equations with the load found by virtual work: friction weighted by the blade's
    deflection shape (the heel clamp reacts the rest), bending k*x and the Rayleigh force a1*k*v."""
    k = int(np.argmin(np.abs(throw["toe_a"] - 0.05)))
    v_toe = throw["toe_a_velocity"][k]
    shape = blade_static(params, [(params.length, 1.0)], 20, True)
    shape = shape / shape[-1]
    mid = (shape[:-1] + shape[1:]) / 2
    m_e = np.array([float(s[2]) for s in element_sections(params, 20, True)])
    k_pair = toe_stiffness(params)
    force = (2 * params.mu * params.g * m_e @ mid + k_pair * 0.05 + params.a1 * k_pair * v_toe
             + params.a0 * 2 * (m_e @ mid**2) * v_toe)
    assert throw["actuator_force"][k] == pytest.approx(force, rel=0.01)
    ratio = params.lead / (2 * math.pi * params.n_gear)
    damping = params.D_m + params.D_g + params.D_b / params.n_gear**2
    omega = (120 - params.R_m * force * ratio / params.K_t) / (params.K_e + params.R_m * damping / params.K_t)
    assert throw["act0.omega_g"][k] * ratio == pytest.approx(omega * ratio, rel=2e-3)


def test_energy_is_supply_power_integral(throw):
    assert throw.summary()["energy_J"] == pytest.approx(np.trapezoid(throw["supply_voltage"] * throw["current"],
                                                                     throw.t))
    assert throw.summary()["energy_J"] > 0


def test_result_interfaces(throw, tmp_path):
    path = tmp_path / "throw.csv"
    throw.to_csv(path)
    header = path.read_text().splitlines()[0]
    assert header.startswith("t [s],toe_a [m]") and "current [A]" in header
    data = np.loadtxt(path, delimiter=",", skiprows=1)
    assert data.shape[0] == len(throw.t) and data[-1, 0] == pytest.approx(6.0)
    fig = throw.plot(tmp_path / "throw.png")
    assert (tmp_path / "throw.png").stat().st_size > 10_000 and len(fig.axes) == 4
    assert throw.deflection["A"].shape == (len(throw.t), 21)
    assert throw.metadata["solver"] == "idas" and throw.metadata["parameters"]["mu"] == 0.2
    with pytest.raises(KeyError, match="no signal"):
        throw["nope"]


def test_signals_are_read_from_states_or_evaluated_on_first_use(model, throw):
    """State-valued outputs are views of X; the others are the output function at the samples."""
    assert np.shares_memory(throw["toe_a"], throw.X) and np.shares_memory(throw["current"], throw.X)
    k = 2500
    y = np.asarray(model.output_function(throw.t[k] - 1.0, throw.X[k], throw.Z[k], throw.U[k],
                                         model.parameter_vector())).ravel()
    for name in ("gap_a", "power", "actuator_force", "contact_force_a"):
        assert throw[name][k] == pytest.approx(y[model.outputs.index(name)], rel=1e-12, abs=1e-12)
    assert list(throw.signals)[:len(model.outputs)] == model.outputs.names
    assert len(throw.signals) == len(model.outputs) + len(model.states)   # outputs, then every state


def test_trace_grows_past_its_first_estimate(model):
    trace = _Trace(model, rows=2)
    x, z, u = model.rest_state(), np.zeros(len(model.algebraics)), model.input_vector(0.0)
    trace.add(0.0, x + 1, z, u, 0.0)
    X, _ = trace.space(5)
    X[:] = 2.0
    trace.commit(np.arange(1, 6) * 0.1, u, 0.0)
    t, Xa, *_ = trace.arrays()
    assert np.allclose(t, np.arange(6) * 0.1) and (Xa[0] == 1).all() and (Xa[1:] == 2).all()


def test_params_override_without_rebuild(model, params):
    slow = simulate(model, t_end=6.0, params=params.replace(mu=0.4)).summary()
    assert slow["closed_at_s"] > 4.0   # more friction, slower throw


def test_ramp_profile(model):
    prof = VoltageProfile([0.0, 0.5, 1.5], [0.0, 0.0, 120.0])
    res = simulate(model, voltage=prof, t_end=2.0)
    assert res.signal_at("supply_voltage", 1.0) == pytest.approx(60.0, rel=1e-6)
    assert res.signal_at("supply_voltage", 1.9) == pytest.approx(120.0)


def test_low_voltage_never_closes_and_times_out(model, params):
    res = simulate(model, voltage=30.0, t_end=3.0, params=params.replace(throw_timeout=1.5))
    s = res.summary()
    assert not s["closed"] and s["off_reason"] == "timeout" and s["motor_off_at_s"] == pytest.approx(2.5)


def test_obstruction_stops_the_toe_short(model, params):
    res = simulate(model, t_end=5.0, params=params.replace(obstruction_gap=0.005))
    s = res.summary()
    assert not s["closed"] and res["toe_a"].max() < 0.0955 and res["obstruction_force"].max() > 1e4


@pytest.mark.parametrize("kwargs,match", [(dict(t_end=-1.0), "t_end"), (dict(dt=0.0), "dt"),
                                          (dict(solver="rk4"), "solver = 'rk4'"), (dict(voltage="high"), "voltage"),
                                          (dict(rtol=2.0), "rtol"), (dict(params={"mu": 0.1}), "SwitchParameters")])
def test_bad_arguments(model, kwargs, match):
    with pytest.raises(ParameterError, match=match):
        simulate(model, **kwargs)


def test_solver_failure_names_time_and_message(model):
    integ = Integrator(model, "idas", options={"max_num_steps": 20})
    with pytest.raises(SimulationError) as err:
        simulate(model, integrator=integ)
    assert err.value.t_reached >= 1.0 and err.value.solver == "idas"
    assert "IDA" in err.value.solver_message and "failed after t =" in str(err.value)


@pytest.mark.slow
def test_idas_and_cvodes_agree(model, throw):
    cv = simulate(model, solver="cvodes")
    assert np.max(np.abs(cv["toe_a"] - np.interp(cv.t, throw.t, throw["toe_a"]))) < 1e-4
    assert cv.summary()["closed_at_s"] == pytest.approx(throw.summary()["closed_at_s"], abs=2e-3)


def test_closure_recorded_without_supervision_and_after_an_early_cut_off(model, params):
    free = simulate(model, t_end=4.5, supervise=False).summary()
    assert free["closed_at_s"] == pytest.approx(4.009, abs=2e-3) and free["motor_off_at_s"] is None
    # cut off 2 mm short of the rail by a short timeout: the braked rotor still carries the toe to the rail,
    # later and slower than under power (samples computed past the cut-off must not count)
    early = simulate(model, t_end=5.0, params=params.replace(throw_timeout=2.95)).summary()
    assert early["off_reason"] == "timeout" and early["motor_off_at_s"] == pytest.approx(3.95)
    assert 4.015 < early["closed_at_s"] < 4.1 and early["landing_speed_m_s"] < 0.03
    short = simulate(model, t_end=5.0, params=params.replace(throw_timeout=2.8)).summary()
    assert short["closed_at_s"] is None and short["final_toe_a_m"] < 0.099
