"""The integrator's internals against plain CasADi calls: same solution, fewer costs, same failures."""

import threading

import casadi as ca
import numpy as np
import pytest

from switch_casadi import Integrator, ParameterError, SimulationError, SwitchModel, simulate
from switch_casadi.integrate import (
    AffineEvaluator,
    PointEvaluator,
    SampleEvaluator,
    _row_scales,
    _solver_message,
    _time_reached,
    call_size,
    sample_evaluator,
)


def _moving_start(model):
    """Rest state with the motor at 120 V: a state that really moves."""
    p, u = model.parameter_vector(), model.input_vector(120.0)
    x0 = model.rest_state()
    return x0, model.consistent_algebraics(x0, u, p), u, p


def test_run_matches_a_plain_casadi_integrator(model):
    """Buffers, normalised time and row-scaled algebraic equations leave the solution unchanged."""
    x0, z0, u, p = _moving_start(model)
    X, Z = Integrator(model, rtol=1e-8, atol=1e-8).run(x0, z0, u, p, 1.0, 1.5, 50)
    x_nom, z_nom = model.nominal_magnitudes()
    plain = ca.integrator("plain", "idas", model.dae(), 0.0, np.linspace(0.01, 0.5, 50),
                          {"reltol": 1e-8, "abstolv": list(1e-8 * np.r_[x_nom, z_nom]), "calc_ic": False})
    ref = plain(x0=x0, z0=z0, u=u, p=p)
    toe = model.states.index("A.w20")
    assert X.shape == (50, len(model.states)) and Z.shape == (50, len(model.algebraics))
    assert X[-1, toe] > 1e-3   # it moved
    np.testing.assert_allclose(X[:, toe], np.asarray(ref["xf"])[toe], atol=1e-8)
    np.testing.assert_allclose(Z, np.asarray(ref["zf"]).T, rtol=1e-4, atol=1e-5)


def test_rest_is_returned_without_sundials(model, throw):
    integ = Integrator(model)
    p, u = model.parameter_vector(), model.input_vector(0.0)
    x0 = model.rest_state()
    X, _ = integ.run(x0, np.zeros(len(model.algebraics)), u, p, 0.0, 1.0, 10)
    assert np.array_equal(X, np.zeros((10, len(model.states)))) and integ.stats["steps"] == 0
    x1 = throw.X[np.searchsorted(throw.t, 2.5)]      # mid-throw, supply disconnected: it brakes
    X, _ = integ.run(x1, model.consistent_algebraics(x1, u, p), u, p, 0.0, 0.1, 10)
    omega = model.states.index("act0.omega_m")
    assert integ.stats["steps"] > 0 and abs(X[-1, omega]) < 0.5 * abs(x1[omega])


def test_ramp_inputs_are_not_a_steady_state(model):
    """With a voltage ramp the inputs change in time, so zero derivatives now are not a steady state."""
    integ = Integrator(model)
    p, u = model.parameter_vector(), model.input_vector(0.0, 100.0)
    x0 = model.rest_state()
    X, _ = integ.run(x0, model.consistent_algebraics(x0, u, p), u, p, 0.0, 0.2, 4)
    assert integ.stats["steps"] > 0 and X[-1, model.states.index("act0.current")] > 0.1


def test_chunks_cover_the_grid_like_one_run(model):
    """300 samples: one call of 384 whose last 84 samples (past the end) are dropped; same as one call."""
    x0, z0, u, p = _moving_start(model)
    integ = Integrator(model, rtol=1e-8, atol=1e-8)
    parts = list(integ.chunks(x0, z0, u, p, 0.0, 0.3, 1e-3))
    t = np.concatenate([c[0] for c in parts])
    np.testing.assert_allclose(t, np.arange(1, 301) * 1e-3, atol=1e-12)
    X, Q = np.vstack([c[1] for c in parts]), np.vstack([c[3] for c in parts])
    X1, _ = integ.run(x0, z0, u, p, 0.0, 0.3, 300, out=(np.empty((300, len(x0))), np.empty((300, len(z0))),
                                                       Q1 := np.empty((300, len(model.powers)))))
    np.testing.assert_allclose(X, X1, atol=1e-7)
    np.testing.assert_allclose(Q, Q1, rtol=1e-6, atol=1e-9)


def test_call_sizes():
    """Powers of two up to 128, then multiples of 128 up to 4096: few integrators, little overshoot."""
    assert [call_size(n) for n in (1, 3, 100, 128, 129, 300, 4000, 9999)] == [1, 4, 128, 128, 256, 384, 4096, 4096]
    assert [call_size(n, below=True) for n in (1, 3, 100, 300, 9999)] == [1, 2, 64, 256, 4096]


def test_chunks_end_where_the_horizon_asks(model):
    """A consumer expecting a decision 50 ms ahead gets a 64-sample chunk, and the samples are unchanged."""
    x0, z0, u, p = _moving_start(model)
    integ = Integrator(model, rtol=1e-8, atol=1e-8)
    parts = integ.chunks(x0, z0, u, p, 0.0, 0.3, 1e-3, horizon=lambda: 0.05)
    t, X, _, _ = next(parts)
    assert len(t) == 64 and t[-1] == pytest.approx(0.064)
    X1, _ = integ.run(x0, z0, u, p, 0.0, 0.064, 64)
    np.testing.assert_allclose(X, X1, atol=1e-12)


def test_run_writes_into_a_given_buffer(model):
    x0, z0, u, p = _moving_start(model)
    integ = Integrator(model, rtol=1e-6, atol=1e-6)
    X, Z = np.zeros((12, len(model.states))), np.zeros((12, len(model.algebraics)))
    Xv, Zv = integ.run(x0, z0, u, p, 0.0, 0.01, 10, out=(X[1:11], Z[1:11]))
    assert np.shares_memory(Xv, X) and np.shares_memory(Zv, Z)
    ref, _ = integ.run(x0, z0, u, p, 0.0, 0.01, 10)
    np.testing.assert_array_equal(X[1:11], ref)
    assert not X[0].any() and not X[11].any()   # nothing written outside the rows given
    with pytest.raises(ValueError, match="C-contiguous"):
        integ.run(x0, z0, u, p, 0.0, 0.01, 10, out=(X[1:11, ::-1], Z[1:11]))


def test_point_evaluator_matches_a_dm_call(model, throw):
    x, z = throw.X[2500], throw.Z[2500]
    u, p = model.input_vector(120.0), model.parameter_vector()
    ode, alg = PointEvaluator(model.dae_function)(0.1, x, z, u, p)
    ref = model.dae_function(0.1, x, z, u, p)
    np.testing.assert_allclose(ode, np.asarray(ref[0]).ravel(), rtol=1e-14, atol=1e-12)
    np.testing.assert_allclose(alg, np.asarray(ref[1]).ravel(), rtol=1e-14, atol=1e-9)


def test_affine_outputs_are_evaluated_in_numpy(model, throw):
    """The supervisor's gap and current are affine in x: numpy gives what CasADi gives, at any stroke."""
    rows = (model.outputs.index("gap_a"), model.outputs.index("current"))
    per_sample = (True, True, True, False, False)
    affine = sample_evaluator(model, "output_function", per_sample, rows=rows)
    assert isinstance(affine, AffineEvaluator)
    sym = model.output_function.sx_in()
    plain = SampleEvaluator(ca.Function("rows", sym, [model.output_function(*sym)[list(rows)]]), per_sample)
    u = model.input_vector(120.0)
    for stroke in (0.1, 0.12):
        p = model.parameter_vector(model.params.replace(stroke=stroke))
        np.testing.assert_allclose(affine(throw.t, throw.X, throw.Z, u, p)[0],
                                   plain(throw.t, throw.X, throw.Z, u, p)[0], rtol=1e-15, atol=1e-15)
    # contact forces are not affine: the full output function keeps CasADi's evaluation
    assert AffineEvaluator.of(model.output_function) is None
    assert isinstance(sample_evaluator(model, "deflection_function", (True,)), AffineEvaluator)


def test_row_scales_balance_the_algebraic_rows(model):
    s = _row_scales(model)
    _, alg = model.dae_function(model.t, model.x, model.z, model.u, model.p)
    J = ca.Function("j", [model.x, model.p], [ca.jacobian(alg, model.x)])(model.rest_state(), model.parameter_vector())
    np.testing.assert_allclose(np.abs(np.array(J) * s[:, None]).max(axis=1), 1.0)


def test_sample_evaluator_matches_direct_evaluation(model):
    rng = np.random.default_rng(1)
    n = 300                      # four full blocks of 64 and a padded one
    t = np.linspace(0, 1, n)
    X, Z = rng.normal(size=(n, len(model.states))) * 1e-2, rng.normal(size=(n, len(model.algebraics)))
    u, p = model.input_vector(120.0), model.parameter_vector()
    Y = sample_evaluator(model, "output_function", (True, True, True, False, False))(t, X, Z, u, p)[0]
    ref = np.asarray(model.output_function(t[None, :], X.T, Z.T, u, p))
    np.testing.assert_allclose(Y, ref, rtol=1e-12, atol=1e-9)
    with pytest.raises(ValueError, match="per_sample needs 5"):
        SampleEvaluator(model.output_function, (True,))


def test_stats_split_the_solver_time(model):
    integ = Integrator(model, rtol=1e-3, atol=1e-3)
    simulate(model, integrator=integ)
    st = integ.stats
    assert st["residual_evals"] >= st["steps"] > 0 and st["jacobian_evals"] > 0
    assert 0 < st["residual_s"] + st["jacobian_s"] < st["solver_s"]


def test_tight_tolerances_complete(model):
    """rtol = atol = 1e-10 at 20 elements: IDA_TOO_MUCH_WORK at 1.512 s while the accelerations' absolute
    tolerances lay below the rounding error of their own equations (the Newton iteration cannot converge
    there); with the floor it completes, and closes within 1 us of a 1e-8 run."""
    res = simulate(model, rtol=1e-10, atol=1e-10)
    looser = simulate(model, rtol=1e-8, atol=1e-8)
    assert res.summary()["closed_at_s"] == pytest.approx(looser.summary()["closed_at_s"], abs=1e-6)
    assert res.summary()["closed_at_s"] == pytest.approx(4.0092457, abs=1e-6)   # this run, pinned


@pytest.mark.slow
@pytest.mark.parametrize("n", [80, 160])
def test_tight_tolerances_complete_on_fine_meshes(n):
    """1e-8 at 80 and 160 elements: IDA_CONV_FAIL at the voltage step without the floor; the closure is
    the 20-element one at 1e-10 (4.0092457 s, mesh-converged) within 2 us."""
    model = SwitchModel(n_elements=n)
    res = simulate(model, rtol=1e-8, atol=1e-8, t_end=4.5)
    assert res.summary()["closed_at_s"] == pytest.approx(4.0092457, abs=2e-6)


def test_a_call_whose_first_step_fails_is_retried_with_a_smaller_one(model):
    """A motor with R_m x1.2, K_e x0.85, L_m x1.4, K_t x1.15 at 1e-8: the one-sample call that starts at the
    sample before the cut-off (3.160 s, the blade pressed on its rail with 2.1 kN) failed the corrector down
    to hmin (IDA_CONV_FAIL at t = 3.16 s) from IDAS's own first step. Retried from a first step of 1e-6 of
    the call, the throw closes where a 1e-9 run closes (which integrates without a retry)."""
    scale = {"R_m": 1.2, "K_e": 0.85, "L_m": 1.4, "K_t": 1.15}
    params = model.params.replace(**{name: getattr(model.params, name) * f for name, f in scale.items()})
    throw = {"voltage": 120.0, "t_step": 0.5, "t_end": 3.5, "params": params}
    retried = simulate(model, rtol=1e-8, atol=1e-8, **throw)
    tighter = simulate(model, rtol=1e-9, atol=1e-9, **throw)
    assert retried.events.motor_off_at == pytest.approx(3.1609184, abs=1e-6)
    assert retried.events.closed_at == pytest.approx(tighter.events.closed_at, abs=1e-7)


def test_a_reverse_throw_from_the_normal_end_integrates_at_tight_tolerances(model):
    """From end_state("normal") the blades accelerate at once (the bars' dampers carry no force at rest):
    IDAS's own first step, and a first step of 1e-6 of the call, failed the error test down to hmin at t = 0
    at 1e-7 and tighter (IDA_ERR_FAIL). From 1e-12 of the call the throw integrates, and its closure converges
    with the tolerance: 1e-8 within 1 ns of 1e-10."""
    tight = simulate(model, direction="reverse", rtol=1e-8, atol=1e-8, t_end=4.5)
    tighter = simulate(model, direction="reverse", rtol=1e-10, atol=1e-10, t_end=4.5)
    assert tight.events.closed_at == pytest.approx(tighter.events.closed_at, abs=1e-9)
    assert tighter.events.closed_at == pytest.approx(4.0024228, abs=1e-6)     # the 1e-6 default run: 4.0024229


def test_simulate_without_an_integrator_shares_one_per_model_and_settings():
    """simulate(model) built a new Integrator, and its CasADi integrators, on every call (0.25 s of a 0.3 s
    throw at 20 elements); now one per model and settings serves every call, with the same result as a
    fresh one."""
    model = SwitchModel(n_elements=4)
    shared = Integrator.shared(model)
    assert Integrator.shared(model) is shared and Integrator.shared(model, rtol=1e-8) is not shared
    assert Integrator.shared(SwitchModel(n_elements=4)) is not shared        # kept with its model
    in_thread = []
    other = threading.Thread(target=lambda: in_thread.extend([Integrator.shared(model), Integrator.shared(model)]))
    other.start()
    other.join()
    assert in_thread[0] is in_thread[1] and in_thread[0] is not shared       # one per thread: no turns to take
    first = simulate(model, t_end=5.0)
    calls = shared.stats["calls"]
    again = simulate(model, t_end=5.0, params=model.params.replace(mu=0.3))
    assert shared.stats["calls"] > calls                                     # the same integrator ran it
    fresh = simulate(model, t_end=5.0, params=model.params.replace(mu=0.3), integrator=Integrator(model))
    assert np.array_equal(again.X, fresh.X) and again.events == fresh.events
    assert first.events.closed_at != again.events.closed_at


def test_absolute_tolerances_have_a_rounding_floor(model):
    """Differential states get atol x their nominal size; an acceleration never less than ten times the
    rounding error of its equation, eps * sum_j |d alg_i / d x_j| x_nom_j / |d alg_i / d a_i| (computed here
    from the dense Jacobian, an independent evaluation)."""
    x_nom, z_nom = model.nominal_magnitudes()
    atol = Integrator(model, rtol=1e-10, atol=1e-10).absolute_tolerances()
    nx = len(model.states)
    np.testing.assert_allclose(atol[:nx], 1e-10 * x_nom)
    _, alg = model.dae_function(model.t, model.x, model.z, model.u, model.p)
    jx, jz = (np.abs(np.array(ca.Function("j", [model.x, model.z, model.p], [ca.jacobian(alg, v)])(
        model.rest_state(), np.zeros(len(model.algebraics)), model.parameter_vector()))) for v in (model.x, model.z))
    rounding = np.finfo(float).eps * (jx @ x_nom) / np.diag(jz)
    np.testing.assert_allclose(atol[nx:], np.maximum(1e-10 * z_nom, 10 * rounding), rtol=1e-12)
    assert np.all(atol[nx:] > 1e-10 * z_nom)      # at 1e-10 every acceleration is on the floor
    default = Integrator(model).absolute_tolerances()   # at 1e-6 (20 elements) only some rotations are
    on_floor = [model.algebraics.names[i] for i in np.flatnonzero(default[nx:] > 1e-6 * z_nom)]
    assert 0 < len(on_floor) < len(z_nom) / 2 and all(".phi" in name for name in on_floor)


def test_locate_steps_to_the_crossing(model):
    """The current of the motor switched on at 120 V crosses 30 A on its rise: locate() from the start
    against a 1 us grid of the same integrator (linear interpolation there is accurate to ~1e-12 s)."""
    x0, z0, u, p = _moving_start(model)
    integ = Integrator(model, rtol=1e-9, atol=1e-9)
    t, rate = integ.locate(x0, z0, u, p, 0.0, 0.02, "current", 30.0)
    X, _ = integ.run(x0, z0, u, p, 0.0, 0.01, 10000)
    i = X[:, model.states.index("act0.current")]
    k = int(np.flatnonzero(i >= 30.0)[0])
    tk = np.arange(1, 10001) * 1e-6
    reference = tk[k - 1] + (30.0 - i[k - 1]) / (i[k] - i[k - 1]) * 1e-6
    assert t == pytest.approx(reference, abs=1e-9) and rate == pytest.approx((i[k] - i[k - 1]) / 1e-6, rel=1e-4)
    early, _ = integ.locate(x0, z0, u, p, 0.0, 0.02, "current", 30.0, estimate=1e-5)   # a poor first guess
    assert early == pytest.approx(t, abs=1e-9)


def test_energy_terms_against_an_independent_quadrature(model):
    """The SUNDIALS quadratures of the inrush against Simpson's rule on a 10 us grid of a tighter run's
    powers (model.power_function on its samples): supply, copper loss and conversion mismatch."""
    x0, z0, u, p = _moving_start(model)
    nq = len(model.powers)
    Q = np.empty((1, nq))
    Integrator(model).run(x0, z0, u, p, 0.0, 0.05, 1, out=(np.empty((1, len(x0))), np.empty((1, len(z0))), Q))
    X, Z = Integrator(model, rtol=1e-10, atol=1e-10, energy="off").run(x0, z0, u, p, 0.0, 0.05, 5000)
    t = np.arange(0, 5001) * 1e-5
    P = sample_evaluator(model, "power_function", (True, True, True, False, False))(
        t, np.vstack([x0, X]), np.vstack([z0, Z]), u, p)[0]
    simpson = (P[:, 0] + P[:, -1] + 4 * P[:, 1:-1:2].sum(axis=1) + 2 * P[:, 2:-1:2].sum(axis=1)) * 1e-5 / 3
    for name in ("supply", "copper_R_m", "conversion_mismatch"):
        k = model.powers.index(name)
        assert Q[0, k] == pytest.approx(simpson[k], rel=1e-5)


def test_energy_modes(model):
    x0, z0, u, p = _moving_start(model)
    Q = np.empty((4, len(model.powers)))
    Integrator(model, energy="off").run(x0, z0, u, p, 0.0, 0.01, 4, q0=np.ones(len(model.powers)),
                                        out=(np.empty((4, len(x0))), np.empty((4, len(z0))), Q))
    assert np.all(np.isnan(Q))   # no energy terms integrated
    Integrator(model, energy="uncontrolled").run(x0, z0, u, p, 0.0, 0.01, 4, q0=np.ones(len(model.powers)),
                                                 out=(np.empty((4, len(x0))), np.empty((4, len(z0))), Q))
    assert Q[0, model.powers.index("supply")] > 1.0 and Q[-1, model.powers.index("external_work")] == 1.0
    with pytest.raises(ParameterError, match="energy = 'some'"):
        Integrator(model, energy="some")


def test_failure_in_a_call_names_time_and_solver(model):
    integ = Integrator(model, options={"max_num_steps": 5})
    x0, z0, u, p = _moving_start(model)
    with pytest.raises(SimulationError) as err:
        integ.run(x0, z0, u, p, 1.0, 2.0, 8)
    assert err.value.solver == "idas" and 1.0 <= err.value.t_reached < 2.0


def test_bad_options(model):
    with pytest.raises(ParameterError, match="atol"):
        Integrator(model, atol=0.0)


@pytest.mark.parametrize("options,match", [
    ({"bogus": 1}, r"'bogus' is not an option of idas.*casadi\.doc_integrator\('idas'\)"),
    ({"max_num_step": 10}, r"'max_num_step' is not an option of idas \(close: max_num_steps"),
    ({"max_num_steps": "many"}, r"options\['max_num_steps'\] = 'many': idas needs a whole number"),
    (["max_num_steps", 5], r"must be a dict of CasADi idas options"),
])
def test_bad_integrator_options_are_bad_input_when_the_integrator_is_made(small, options, match):
    """They surfaced at the first throw, as a solver failure."""
    with pytest.raises(ParameterError, match=match):
        Integrator(small, options=options)


def test_a_solver_failure_is_one_message_in_real_time(small, capfd):
    """SUNDIALS printed 'At t = 2.97e-06' (normalised time) beside 'failed after t = 1.512 s'."""
    integ = Integrator(small, options={"max_num_steps": 50})
    x0, z0, u, p = _moving_start(small)
    with pytest.raises(SimulationError) as err:
        integ.run(x0, z0, u, p, 1.0, 3.0, 1)
    t = err.value.t_reached
    assert 1.0 < t < 3.0                                          # where the solver got to, not the call's start
    assert str(err.value) == (f"idas failed after t = {t:.6g} s: IDASolve returned \"IDA_TOO_MUCH_WORK\": "
                              f"at t = {t:.6g} s, max_num_steps steps taken before reaching tout")
    assert capfd.readouterr().err == ""                          # and nothing else on the terminal


def test_sundials_times_are_read_in_seconds():
    """tau in [0, 1] over a call from t0 = 1.5 s of h = 4 s: t = 1.5 + 4 tau, steps times 4 (by hand)."""
    said = "At t = 2.97e-06 and h = 1.2e-12, the corrector convergence failed repeatedly or with |h| = hmin.\n"
    assert _time_reached(said, 1.5, 4.0) == pytest.approx(1.50001188, abs=1e-12)
    assert _solver_message('IDASolve returned "IDA_CONV_FAIL". Consult IDAS documentation.', said, 1.5, 4.0) == (
        'IDASolve returned "IDA_CONV_FAIL": at t = 1.50001 s and h = 4.8e-12 s, the corrector convergence '
        "failed repeatedly or with |h| = hmin")
    assert _time_reached("", 1.5, 4.0) == 1.5                     # nothing said: the call's start


@pytest.fixture()
def small():
    return SwitchModel(n_elements=4)


def test_compiled_dae_gives_the_same_throw_and_is_cached(small, tmp_path, monkeypatch):
    monkeypatch.setenv("SWITCH_CASADI_CACHE", str(tmp_path))
    first = Integrator(small, rtol=1e-4, atol=1e-4, compiled=True, driver="casadi")
    assert first.compiled and first.compile_status.startswith("compiled")
    second = Integrator(small, rtol=1e-4, atol=1e-4, compiled=True, driver="casadi")
    assert second.compiled and second.compile_status.startswith("loaded") and len(list(tmp_path.glob("*.so"))) == 1
    # IDAS calls the library's own residual and Jacobian functions, not CasADi wrappers around them
    assert {second.function(8).get_function(f).class_name() for f in ("daeF", "jacF", "quadF")} == {"External"}
    vm = simulate(small, integrator=Integrator(small, rtol=1e-4, atol=1e-4))
    fast = simulate(small, integrator=second)
    assert np.max(np.abs(fast["toe_a"] - vm["toe_a"])) < 1e-9
    assert fast.summary()["closed_at_s"] == pytest.approx(vm.summary()["closed_at_s"], abs=1e-9)


@pytest.mark.parametrize("cc,why", [("false", "compilation failed"), ("/nonexistent/cc", "could not run")])
def test_compiled_falls_back_without_a_working_compiler(small, tmp_path, monkeypatch, cc, why):
    monkeypatch.setenv("SWITCH_CASADI_CACHE", str(tmp_path))
    monkeypatch.setenv("CC", cc)
    integ = Integrator(small, rtol=1e-4, atol=1e-4, compiled=True)
    assert not integ.compiled and why in integ.compile_status
    assert simulate(small, integrator=integ, t_end=1.5).t[-1] == pytest.approx(1.5)


def test_cvodes_does_not_mistake_a_held_deflection_for_rest(model, throw):
    """A deflected blade at zero velocity is no steady state, whatever accelerations are passed."""
    x = throw.X[np.searchsorted(throw.t, 2.5)].copy()
    x[[model.states.index(f"{d}_dot") for d in model.mesh.dof_names]] = 0.0   # blades momentarily still,
    for name in ("current", "omega_m", "omega_g", "shaft_twist"):               # the drive at rest and
        x[model.states.index(f"act0.{name}")] = 0.0
    x[model.states.index("act0.x_nut")] = x[model.states.index("A.w20")]       # the linkage unstrained
    integ = Integrator(model, "cvodes")
    u, p = model.input_vector(0.0, 0.0, on=0.0), model.parameter_vector()
    X, _ = integ.run(x, np.zeros(len(model.algebraics)), u, p, 0.0, 0.05, 5)
    assert integ.stats["steps"] > 0 and not np.allclose(X[-1], x)


def test_buffered_accelerations_match_the_model(model, throw):
    x = throw.X[np.searchsorted(throw.t, 2.5)]
    u, p = model.input_vector(110.0, 5.0), model.parameter_vector()
    np.testing.assert_allclose(Integrator(model).consistent_algebraics(x, u, p, 0.3),
                               model.consistent_algebraics(x, u, p, 0.3), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("shared", [True, False], ids=["simulate-default", "one-explicit-integrator"])
def test_threads_on_one_model_give_the_serial_results(shared):
    """Two threads throwing on one model, through the integrators simulate() keeps (one per thread) or
    through one Integrator handed to both (its CasADi buffers are its own: the calls take turns), get exactly
    what the same throws give one after the other; without the turns the first such run crashed."""
    from concurrent.futures import ThreadPoolExecutor
    model = SwitchModel(n_elements=6)
    integ = None if shared else Integrator(model)
    cases = [{"voltage": v, "params": model.params.replace(mu=mu)} for v, mu in ((120.0, 0.2), (100.0, 0.3))] * 2

    def throw(case):
        return simulate(model, t_end=5.0, integrator=integ, **case)

    serial = [throw(case) for case in cases]
    with ThreadPoolExecutor(2) as pool:
        threaded = list(pool.map(throw, cases))
    for a, b in zip(serial, threaded, strict=True):
        assert np.array_equal(a.X, b.X) and np.array_equal(a.quadratures, b.quadratures)
        assert a.events == b.events and a.events.closed_at is not None
    assert serial[0].events.closed_at != serial[1].events.closed_at   # the two cases differ


def test_absolute_tolerances_are_computed_once_per_integrator(monkeypatch, tmp_path):
    """Every integrator size a throw builds needs the tolerances; the equations are differentiated for them
    once (the first throw of a warm build paid for it at every size), and callers get copies. An empty
    cache: with the DAE's entry cached they are not differentiated at all."""
    import switch_casadi.integrate as integrate
    monkeypatch.setenv("SWITCH_CASADI_CACHE", str(tmp_path))
    model = SwitchModel(n_elements=4)
    calls = []
    original = integrate._rounding_errors
    monkeypatch.setattr(integrate, "_rounding_errors", lambda m: calls.append(m) or original(m))
    integ = Integrator(model)
    simulate(model, integrator=integ, t_end=5.0)
    assert len(integ._cache) > 1 and len(calls) == 1
    atol = integ.absolute_tolerances()
    atol[:] = 0.0
    assert np.all(integ.absolute_tolerances() > 0)
