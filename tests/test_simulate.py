
import numpy as np
import pytest
from steady_state import mid_stroke

from switch_casadi import Integrator, ParameterError, SimulationError, StretcherBar, SwitchModel, simulate
from switch_casadi.cli import main
from switch_casadi.simulate import Throw, _Trace, throw_sequence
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
    ref = mid_stroke(throw, params)
    assert throw["actuator_force"][ref.sample] == pytest.approx(ref.force, rel=0.01)
    assert throw["act0.omega_g"][ref.sample] == pytest.approx(ref.omega, rel=2e-3)


def test_energy_is_the_supply_quadrature(throw):
    """energy_J is the supply's SUNDIALS quadrature; a trapezoid over the 1 ms grid misses the inrush
    (current time constant 4.2 ms) by about 1e-4."""
    s = throw.summary()
    assert s["energy_J"] == s["energy_balance"]["supply_J"] > 0
    trapezoid = np.trapezoid(throw["supply_voltage"] * throw["current"], throw.t)
    assert s["energy_J"] == pytest.approx(trapezoid, rel=3e-4) and s["energy_J"] != pytest.approx(trapezoid, rel=1e-6)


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
    trace.add(0.0, x + 1, z, np.zeros(len(model.powers)), u, 0.0)
    X, _, Q = trace.space(5)
    X[:], Q[:] = 2.0, 3.0
    trace.commit(np.arange(1, 6) * 0.1, u, 0.0)
    t, Xa, *_, Qa = trace.arrays()
    assert np.allclose(t, np.arange(6) * 0.1) and (Xa[0] == 1).all() and (Xa[1:] == 2).all() and (Qa[1:] == 3).all()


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


# ---------------------------------------------------------------- exact events
def _fine_reference(model, integ, t1, dt=1e-5, signals=("A.w20", "A.w20_dot", "act0.current"), x0=None):
    """The motor-on piece of the default throw on a 10 us grid (only a few columns kept), from the step."""
    p, u = model.parameter_vector(), model.input_vector(120.0)
    x0 = model.rest_state() if x0 is None else x0
    cols = [model.states.index(n) for n in signals]
    t, Y = [1.0], [x0[cols]]
    for tk, X, _, _ in integ.chunks(x0, integ.consistent_algebraics(x0, u, p), u, p, 1.0, t1, dt):
        t.extend(tk)
        Y.extend(X[:, cols])
    return np.asarray(t), np.asarray(Y).T


def _crossing(t, y, level):
    k = int(np.flatnonzero(y >= level)[0]) if y[-1] >= level else int(np.flatnonzero(y <= level)[0])
    return t[k - 1] + (t[k] - t[k - 1]) * (level - y[k - 1]) / (y[k] - y[k - 1])


@pytest.mark.slow
def test_events_are_exact_at_any_output_interval(model, params):
    """Detection, closure, cut-off and landing speed within 1 us and 0.1 % of a 10 us-grid reference of the
    same integration (linear interpolation on that grid errs by ~a dt^2/8v, far below), at 0.1 ms to 0.5 s
    output intervals. The old interpolated landing speed read 2.3 % low."""
    integ = Integrator(model)
    t, (toe, speed, _) = _fine_reference(model, integ, 4.02)
    closed = _crossing(t, toe, params.stroke)
    reference = {"closed": closed, "detected": _crossing(t, toe, params.stroke - params.detection_gap),
                 "landing": float(np.interp(closed, t, speed))}
    for dt in (1e-4, 1e-3, 3.7e-3, 0.02, 0.5):
        ev = simulate(model, dt=dt, t_end=4.5, integrator=integ).events
        assert ev.closed_at == pytest.approx(reference["closed"], abs=1e-6)
        assert ev.detected_at == pytest.approx(reference["detected"], abs=1e-6)
        assert ev.motor_off_at == pytest.approx(reference["closed"] + params.cutoff_delay, abs=1e-6)
        assert ev.landing_speed_m_s == pytest.approx(reference["landing"], rel=1e-3)
    assert reference["landing"] == pytest.approx(0.03484, rel=1e-3)


@pytest.mark.slow
def test_overload_trip_is_exact(model, params):
    """An obstacle 5 mm before the rail with an 8 A trip: the drive winds up its linkage against it (the
    current climbs about 4 A/s: K_b v_nut ratio / K_t) until it crosses 8 A; the trip time, at 1 ms and
    50 ms output intervals, within 1 us of a 10 us grid."""
    blocked = params.replace(obstruction_gap=0.005, trip_current=8.0)
    integ = Integrator(model)
    sims = [simulate(model, dt=dt, t_end=6.5, params=blocked, integrator=integ) for dt in (1e-3, 0.05)]
    trip = sims[0].events.motor_off_at
    assert sims[0].events.off_reason == "overload trip" and 5.0 < trip < 6.4
    p, u = model.parameter_vector(blocked), model.input_vector(120.0)
    k = int(np.searchsorted(sims[0].t, trip - 0.02))
    x0, t0 = sims[0].X[k], sims[0].t[k]
    X, _ = integ.run(x0, integ.consistent_algebraics(x0, u, p), u, p, t0, t0 + 0.03, 3000)
    t = t0 + np.arange(1, 3001) * 1e-5
    reference = _crossing(t, X[:, model.states.index("act0.current")], 8.0)
    for sim in sims:
        assert sim.events.off_reason == "overload trip"
        assert sim.events.motor_off_at == pytest.approx(reference, abs=1e-6)
        assert sim.events.obstruction_contact_at == pytest.approx(sims[0].events.obstruction_contact_at, abs=1e-6)


# ---------------------------------------------------------------- both directions
@pytest.fixture(scope="module")
def reverse(model):
    return simulate(model, direction="reverse")


def test_reverse_throw_closes_blade_b(model, params, reverse, throw):
    """From the normal end (A on its rail, both blades bent) the relay reverses the motor: blade B closes on
    its rail at toe_b = 0, cut off at the end of stroke, the lock holding it; the bending helps the motor, so
    the throw is a little shorter than the normal one."""
    s = reverse.summary()
    assert s["direction"] == "reverse" and s["off_reason"] == "end of stroke"
    assert 0 < s["motor_off_at_s"] - s["closed_at_s"] < 0.2 and s["detected_at_s"] < s["closed_at_s"]
    assert 2.9 < s["throw_time_s"] < throw.summary()["throw_time_s"]
    assert reverse["current"].min() < -30 and reverse["supply_voltage"].min() == -120.0   # polarity reversed
    assert s["final_toe_b_m"] == pytest.approx(0.0, abs=1e-3) and s["final_toe_a_m"] == pytest.approx(0.0, abs=2e-3)
    assert s["landing_speed_m_s"] == pytest.approx(throw.events.landing_speed_m_s, rel=0.02)
    hold = reverse.t >= s["motor_off_at_s"]
    assert np.ptp(reverse["toe_b"][hold]) < 1e-3                             # the reversed lock holds B
    assert np.array_equal(reverse.X[0], model.end_state("normal"))          # it started from the normal end


def test_a_throw_starts_where_the_last_one_ended(model, throw):
    back = simulate(model, direction="reverse", start=throw, t_end=5.0)
    assert np.array_equal(back.X[0], throw.final_state()) and back.events.closed_at is not None
    with pytest.raises(ParameterError, match="start"):
        simulate(model, start=np.zeros(3))
    with pytest.raises(ParameterError, match="direction = 'up'"):
        simulate(model, direction="up")


@pytest.mark.slow
def test_ten_throws_hold_their_end_positions(model):
    """Normal, reverse, ... 10 throws as one result: every throw closes, the closing blade's end position
    drifts by less than 0.1 mm between throws to the same end. With the paper's stretcher bars (k = 1e4 N/m,
    b = 1e7 N s/m: a dashpot) the opening blade creeps through the bars under the reverse end's preload
    (about 1 mm per reverse throw, measured), which rigid bars remove: then both toes hold within 0.1 mm."""
    sequence = [Throw("normal", t_step=0.5, duration=4.5), Throw("reverse", t_step=0.5, duration=4.5)] * 5
    for m, both in ((model, False), (SwitchModel(bars=(StretcherBar(20, rigid=True), StretcherBar(15, rigid=True))),
                                     True)):
        res = throw_sequence(m, sequence)
        throws = res.summary()["throws"]
        assert [t["off_reason"] for t in throws] == ["end of stroke"] * 10
        for direction, toe in (("normal", "end_toe_a_m"), ("reverse", "end_toe_b_m")):
            ends = [t[toe] for t in throws if t["direction"] == direction]
            assert np.ptp(ends) < 1e-4, (direction, ends)
            if both:
                other = "end_toe_b_m" if toe == "end_toe_a_m" else "end_toe_a_m"
                assert np.ptp([t[other] for t in throws if t["direction"] == direction]) < 1e-4
        assert abs(res.energy_balance()["relative_residual"]) < 1e-4
        assert res.events is res.throws[-1] and len(res.throws) == 10


def test_sequence_arguments(model):
    with pytest.raises(ParameterError, match="at least one throw"):
        throw_sequence(model, [])
    with pytest.raises(ParameterError, match="unknown key 'speed'"):
        throw_sequence(model, [{"direction": "normal", "speed": 3}])


@pytest.mark.slow
def test_throw_back_from_an_obstacle_ends_the_contact(model, params):
    """A stone 5 mm before A's rail stops the normal throw (timeout, after the drive has wound its linkage up
    against it for 0.6 s); throwing back first unwinds the linkage, then the toe leaves the stone: the end of
    the contact found exactly (within 1 us at 1 ms and 20 ms output intervals)."""
    blocked = params.replace(obstruction_gap=0.005, throw_timeout=3.5)
    runs = [throw_sequence(model, [Throw("normal", duration=5.0), Throw("reverse", t_step=0.5, duration=2.0)],
                           dt=dt, params=blocked) for dt in (1e-3, 0.02)]
    first, back = runs[0].throws
    assert first.closed_at is None and first.off_reason == "timeout" and 3.5 < first.obstruction_contact_at < 4.0
    assert first.obstruction_released_at is None and back.obstruction_contact_at == 5.0   # still on the stone
    windup = first.motor_off_at - first.obstruction_contact_at
    assert back.obstruction_released_at - back.switched_on_at == pytest.approx(windup, rel=0.5)
    assert runs[1].throws[1].obstruction_released_at == pytest.approx(back.obstruction_released_at, abs=1e-6)
    assert runs[1].throws[0].obstruction_contact_at == pytest.approx(first.obstruction_contact_at, abs=1e-6)


def test_cli_simulates_either_direction(capsys):
    assert main(["simulate", "--direction", "reverse", "--elements", "6", "--t-end", "5", "--json"]) == 0
    import json
    out = json.loads(capsys.readouterr().out)
    assert out["direction"] == "reverse" and out["closed"] and abs(out["energy_balance"]["relative_residual"]) < 1e-4
    assert main(["simulate", "--direction", "sideways"]) == 2
