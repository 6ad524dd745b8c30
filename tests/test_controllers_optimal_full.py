import json
import re
from dataclasses import replace

import numpy as np
import pytest
from switch_casadi_controllers.harness import run_closed_loop
from switch_casadi_controllers.optimal import ProfileRequest
from switch_casadi_controllers.optimal_full import (
    CollocationOptions,
    FullDesigner,
    FullProfilePlayer,
    judge,
    optimise_full,
    radau_coefficients,
    switch_on_state,
    verify,
)
from switch_casadi_controllers.reduced import ReducedModel
from switch_casadi_controllers.scenarios import SCENARIOS

from switch_casadi.cli import main
from switch_casadi.errors import ParameterError
from switch_casadi.integrate import Integrator
from switch_casadi.model import SwitchModel, as_direction
from switch_casadi.simulate import simulate

ELEMENTS, INTERVALS = 4, 16   # a coarse mesh and voltage grid: the full-model NLP in a few seconds
DESIGNS = ["energy", "time", "peak_current", "energy_reverse"]


@pytest.fixture(scope="module")
def model():
    return SwitchModel(n_elements=ELEMENTS)


@pytest.fixture(scope="module")
def solved(model):
    """One full-model design per objective on the coarse mesh, and a reverse minimum-energy one."""
    out = {}
    for objective in ("energy", "time", "peak_current"):
        rq = ProfileRequest(objective, None if objective == "time" else 3.4, intervals=INTERVALS)
        out[objective] = optimise_full(rq, model)
    out["energy_reverse"] = optimise_full(ProfileRequest("energy", 3.4, intervals=INTERVALS, direction="reverse"),
                                          model)
    return out


def test_radau_coefficients_integrate_and_differentiate_exactly():
    tau, D, B = radau_coefficients(3)
    assert tau[-1] == pytest.approx(1.0) and tau[0] == 0.0
    # Radau IIA with 3 points: exact quadrature of degree 2*3-2 = 4; derivatives of cubics exact
    assert B @ tau**4 == pytest.approx(1 / 5, rel=1e-12)
    assert D.T @ tau**3 == pytest.approx(3 * tau**2, abs=1e-12)


@pytest.mark.parametrize("objective", DESIGNS)
def test_converges_to_a_kkt_point(solved, objective):
    prof = solved[objective]
    assert prof.success and prof.status == "Solve_Succeeded", prof.message
    stats = prof.solver_stats
    assert stats["primal_infeasibility"] < 1e-8
    assert stats["dual_infeasibility"] < 1e-4
    assert prof.V[0] == 0.0 and np.all(np.abs(prof.V) <= 120.0)


@pytest.mark.parametrize("objective", DESIGNS)
def test_plan_satisfies_the_dae_independently_integrated(model, solved, objective):
    """An integrator at 1e-10 from the planned start (rest; reverse: the normal end position held
    for 1 s) with the planned voltage reproduces the planned states at every collocation point
    (scaled by each state's nominal size) and the planned closure of the closing toe."""
    prof = solved[objective]
    d = as_direction(prof.request.direction)
    res = simulate(model, list(zip(prof.t, prof.V, strict=True)), t_step=0.0, t_end=prof.throw_time, dt=1e-4,
                   supervise=False, integrator=Integrator(model, "idas", rtol=1e-10, atol=1e-10), direction=d.name,
                   start=prof.start)
    X = np.column_stack([np.interp(prof.t_points, res.t, column) for column in res.X.T])
    x_nom, _ = model.nominal_magnitudes()
    assert np.max(np.abs(X - prof.X) / x_nom) < 0.03    # worst: the shaft twist, its 109 Hz mode unresolved
    closing = f"toe_{d.closing.lower()}"
    toe, current = model.output_states[closing], model.output_states["current"]
    assert np.max(np.abs(X[:, toe] - prof.X[:, toe])) < 5e-5       # m
    assert np.max(np.abs(X[:, current] - prof.X[:, current])) < 0.2   # A
    rail = model.params.stroke if d.sign > 0 else 0.0
    assert res[closing][-1] == pytest.approx(rail, abs=5e-5)


@pytest.mark.parametrize("objective", DESIGNS)
def test_bounds_hold_on_replay(model, solved, objective):
    """The request's own bounds, with no allowance, on the supervised plant at tolerance 1e-8, in the
    request's direction from the end position it leaves, closing where the plan puts it."""
    prof = solved[objective]
    rep = verify(model, prof)
    assert all(rep["bounds"].values()), (rep["bounds"], rep["excess"])
    assert abs(rep["closure_delay_s"]) < 5e-3
    assert rep["summary"]["peak_current_A"] == pytest.approx(prof.predicted["peak_current_A"], abs=0.2)
    assert rep["result"].events.direction == prof.request.direction


def test_reverse_throw_is_planned_as_blade_b_closing(model, solved):
    """The reverse plan starts from the normal end position as held until switch-on, drives the
    motor backwards (the relay reverses it: V in the throw direction, current and screw speed
    negative), keeps blade A off its rail and lands blade B on its own (toe_b = 0) at T; replayed,
    the plant closes on blade B's rail within the request's closure tolerance of T, having drawn
    the planned energy (to closure) within 0.5 %."""
    prof, p = solved["energy_reverse"], model.params
    x = {name: prof.X[:, model.states.index(name)] for name in ("act0.omega_g", "act0.current")}
    toe_a, toe_b = (prof.X[:, model.output_states[name]] for name in ("toe_a", "toe_b"))
    np.testing.assert_array_equal(prof.start, switch_on_state(model, "reverse", 1.0))
    assert prof.start[model.output_states["toe_a"]] == pytest.approx(p.stroke, abs=1e-5)   # blade A on its rail
    assert np.all(x["act0.omega_g"] <= 1e-9) and np.min(x["act0.current"]) < -10.0
    assert np.all(toe_a <= p.stroke + 1e-9) and np.all(toe_b >= -1e-9) and toe_b[-1] == pytest.approx(0.0, abs=1e-9)
    rep = verify(model, prof)
    assert rep["solver"] == "idas"
    assert rep["summary"]["closed"] and rep["result"].events.closed_at is not None
    assert abs(rep["closure_delay_s"]) <= prof.request.closure_tolerance_s
    res, closed = rep["result"], rep["summary"]["closed_at_s"]
    to_closure = (res.t >= 1.0) & (res.t <= closed)
    energy = float(np.trapezoid(res["power"][to_closure], res.t[to_closure]))   # supply from switch-on to closure
    assert energy == pytest.approx(prof.predicted["energy_J"], rel=5e-3)


def test_switch_on_state_is_the_end_position_as_held(model):
    """Rest, the start of a normal throw, is an equilibrium: held, it stays exactly. The normal end
    position, the start of a reverse one, held with the lock (relay normal): the nut stays within
    1 um, while blade B's toe creeps towards its rail as the stretcher bars' dampers yield (b_bar)."""
    np.testing.assert_array_equal(switch_on_state(model, "normal", 1.0), model.rest_state())
    end = model.end_state("normal")
    np.testing.assert_array_equal(switch_on_state(model, "reverse", 0.0), end)
    held = switch_on_state(model, "reverse", 1.0)
    nut, toe_b = model.states.index("act0.x_nut"), model.output_states["toe_b"]
    assert abs(held[nut] - end[nut]) < 1e-6
    assert held[toe_b] < end[toe_b]
    with pytest.raises(ParameterError, match="t_start"):
        switch_on_state(model, "reverse", -1.0)


def test_objectives_rank_as_physics_says(solved):
    energy, fast, low_peak = solved["energy"], solved["time"], solved["peak_current"]
    # the fastest throw draws the most energy and sits on the current bound; the others beat it
    assert fast.throw_time < 3.4
    assert fast.predicted["peak_current_A"] == pytest.approx(20.0 * (1 - CollocationOptions().margin), rel=1e-4)
    assert energy.predicted["energy_J"] < low_peak.predicted["energy_J"] < fast.predicted["energy_J"]
    assert low_peak.predicted["peak_current_A"] < energy.predicted["peak_current_A"]


def test_infeasible_throw_time_fails_fast_and_says_why(model):
    """Bounded by the request's max_cpu_time; the reduced warm start already proves it impossible."""
    prof = optimise_full(ProfileRequest("energy", throw_time=1.0, intervals=INTERVALS, max_cpu_time=2.0), model)
    assert not prof.success and prof.status != "Solve_Succeeded"
    assert "cannot take less than" in prof.message and "1 s" in prof.message


def test_a_feasible_iterate_succeeds_whatever_ipopt_said(model, solved):
    """The verdict is the plant's: an iterate IPOPT left at Error_In_Step_Computation that keeps every bound
    on an IDAS replay at 1e-8 and closes within the closure tolerance is a success, IPOPT's status beside it."""
    prof = replace(solved["energy"], status="Error_In_Step_Computation", success=False, converged=False)
    judge(model, prof, None, ReducedModel(model.params, model.n_elements).c)
    assert prof.success and prof.verification["checks"] == dict.fromkeys(
        ("closed", "voltage", "current", "landing_speed", "closure"), True)
    assert "IPOPT: Error_In_Step_Computation after" in prof.message and "short of its tolerance" in prof.message
    assert f"peak current {prof.verification['peak_current_A']:.2f} A <= 20 A" in prof.message
    assert prof.verification["replay"]["result"].metadata["solver"] == "idas"


@pytest.mark.parametrize(("change", "status", "said"), [
    ({"i_max": 10.0}, "Solve_Succeeded", r"peak current 1\d\.\d\d A > 10 A$"),
    ({"closure_tolerance_s": 1e-5}, "Solve_Succeeded", r"closed \+\d\.\d ms from plan \(tolerance 0\.01 ms\)$"),
    ({"i_max": 10.0, "max_cpu_time": 5.0}, "Maximum_CpuTime_Exceeded",
     r"> 10 A; IPOPT stopped at a limit \(max_iter = 300, max_cpu_time = 5 s\)$"),
])
def test_an_iterate_that_breaks_a_bound_fails_naming_it(model, solved, change, status, said):
    """A plan judged against a tighter request fails, naming the bound and its number, and IPOPT's limit
    when one stopped it; a 3.4 s throw is above the physical minimum, so the message does not blame it."""
    prof = replace(solved["energy"], request=replace(solved["energy"].request, **change), status=status)
    judge(model, prof, None, ReducedModel(model.params, model.n_elements).c)
    assert not prof.success and re.search(said, prof.message), prof.message
    assert f"IPOPT: {status} after" in prof.message and "cannot take less" not in prof.message


def test_a_plan_that_does_not_close_says_so(model, solved):
    prof = solved["energy"]
    weak = replace(prof, V=0.5 * prof.V)
    judge(model, weak, None, ReducedModel(model.params, model.n_elements).c)
    assert not weak.success and "the closing toe does not reach its stock rail" in weak.message


def test_designer_refuses_another_shape(model, solved):
    designer = FullDesigner(model, ProfileRequest("energy", 3.4, intervals=INTERVALS))
    with pytest.raises(ParameterError, match="intervals"):
        designer.solve(ProfileRequest("energy", 3.4, intervals=INTERVALS + 1))
    with pytest.raises(ParameterError, match="warm start: a normal profile cannot start a reverse design"):
        designer.solve(ProfileRequest("energy", 3.4, intervals=INTERVALS, direction="reverse"),
                       warm=solved["energy"].warm_start)


@pytest.mark.parametrize("bad", [{"degree": 0}, {"margin": 0.5}, {"linear_solver": "ma57"}, {"tol": 1.0},
                                 {"pivot_tolerance": 0.0}, {"acceptable_tol": 1e-8}, {"acceptable_iter": 0}])
def test_bad_options(bad):
    with pytest.raises(ParameterError, match=next(iter(bad))):
        CollocationOptions(**bad)


@pytest.mark.parametrize("design", ["energy", "energy_reverse"])
def test_player_plays_the_plan_in_the_harness(model, solved, design):
    """Held over each 10 ms period as the period's mean, the profile closes the harness's plant as
    the continuous replay does (within 1 ms), with its peak current and landing speed (within 1 %)."""
    prof = solved[design]
    player = FullProfilePlayer(profile=prof)
    res = run_closed_loop(model, player, SCENARIOS["nominal"], direction=prof.request.direction)
    ref = verify(model, prof)["summary"]
    assert player.designer is None and res.success()
    assert res.sim.events.closed_at == pytest.approx(ref["closed_at_s"], abs=1e-3)
    s = res.sim.summary()
    assert s["landing_speed_m_s"] == pytest.approx(ref["landing_speed_m_s"], rel=0.01)
    assert res.peak_drive_current() == pytest.approx(ref["peak_current_A"], rel=0.01)


@pytest.mark.slow
def test_control_command_runs_the_full_design_both_ways(capsys):
    """The player in the harness (100 Hz, the voltage held over each period) designs each direction
    at its first reset and keeps the request's bounds on the plant in both."""
    code = main(["control", "--controllers", "optimal-full", "--scenarios", "nominal", "--elements", "4",
                 "--direction", "both", "--json", "--strict"])
    rows = json.loads(capsys.readouterr().out)["rows"]
    assert code == 0 and [row["direction"] for row in rows] == ["normal", "reverse"]
    for row in rows:
        assert row["controller"] == "optimal-full" and row["success"]
        assert row["peak_current_A"] <= 20.0 and row["landing_speed_m_s"] <= 5e-3
        assert row["closed_at_s"] == pytest.approx(1.0 + 3.4, abs=5e-3)   # switch-on at 1 s, a 3.4 s throw
