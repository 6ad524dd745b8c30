import json

import numpy as np
import pytest
from switch_casadi_controllers.optimal import ProfileRequest
from switch_casadi_controllers.optimal_full import (
    CollocationOptions,
    FullDesigner,
    optimise_full,
    radau_coefficients,
    verify,
)

from switch_casadi.cli import main
from switch_casadi.errors import ParameterError
from switch_casadi.integrate import Integrator
from switch_casadi.model import SwitchModel
from switch_casadi.simulate import simulate

ELEMENTS, INTERVALS = 4, 16   # a coarse mesh and voltage grid: the full-model NLP in a few seconds


@pytest.fixture(scope="module")
def model():
    return SwitchModel(n_elements=ELEMENTS)


@pytest.fixture(scope="module")
def solved(model):
    """One full-model design per objective on the coarse mesh."""
    out = {}
    for objective in ("energy", "time", "peak_current"):
        rq = ProfileRequest(objective, None if objective == "time" else 3.4, intervals=INTERVALS)
        out[objective] = optimise_full(rq, model)
    return out


def test_radau_coefficients_integrate_and_differentiate_exactly():
    tau, D, B = radau_coefficients(3)
    assert tau[-1] == pytest.approx(1.0) and tau[0] == 0.0
    # Radau IIA with 3 points: exact quadrature of degree 2*3-2 = 4; derivatives of cubics exact
    assert B @ tau**4 == pytest.approx(1 / 5, rel=1e-12)
    assert D.T @ tau**3 == pytest.approx(3 * tau**2, abs=1e-12)


@pytest.mark.parametrize("objective", ["energy", "time", "peak_current"])
def test_converges_to_a_kkt_point(solved, objective):
    prof = solved[objective]
    assert prof.success and prof.status == "Solve_Succeeded", prof.message
    stats = prof.solver_stats
    assert stats["primal_infeasibility"] < 1e-8
    assert stats["dual_infeasibility"] < 1e-4
    assert prof.V[0] == 0.0 and np.all(np.abs(prof.V) <= 120.0)


@pytest.mark.parametrize("objective", ["energy", "time", "peak_current"])
def test_plan_satisfies_the_dae_independently_integrated(model, solved, objective):
    """IDAS at 1e-10 from rest with the planned voltage reproduces the planned states at every
    collocation point (scaled by each state's nominal size) and the planned closure."""
    prof = solved[objective]
    res = simulate(model, list(zip(prof.t, prof.V, strict=True)), t_step=0.0, t_end=prof.throw_time, dt=1e-4,
                   supervise=False, integrator=Integrator(model, rtol=1e-10, atol=1e-10))
    X = np.column_stack([np.interp(prof.t_points, res.t, column) for column in res.X.T])
    x_nom, _ = model.nominal_magnitudes()
    assert np.max(np.abs(X - prof.X) / x_nom) < 0.03    # worst: the shaft twist, its 109 Hz mode unresolved
    toe, current = model.output_states["toe_a"], model.output_states["current"]
    assert np.max(np.abs(X[:, toe] - prof.X[:, toe])) < 5e-5       # m
    assert np.max(np.abs(X[:, current] - prof.X[:, current])) < 0.2   # A
    assert res["toe_a"][-1] == pytest.approx(model.params.stroke, abs=5e-5)


@pytest.mark.parametrize("objective", ["energy", "time", "peak_current"])
def test_bounds_hold_on_replay(model, solved, objective):
    """The request's own bounds, with no allowance, on the supervised plant at tolerance 1e-8."""
    prof = solved[objective]
    rep = verify(model, prof)
    assert all(rep["bounds"].values()), (rep["bounds"], rep["excess"])
    assert abs(rep["closure_delay_s"]) < 5e-3
    assert rep["summary"]["peak_current_A"] == pytest.approx(prof.predicted["peak_current_A"], abs=0.2)


def test_objectives_rank_as_physics_says(solved):
    energy, fast, low_peak = solved["energy"], solved["time"], solved["peak_current"]
    # the fastest throw draws the most energy and sits on the current bound; the others beat it
    assert fast.throw_time < 3.4
    assert fast.predicted["peak_current_A"] == pytest.approx(20.0 * (1 - CollocationOptions().margin), rel=1e-4)
    assert energy.predicted["energy_J"] < low_peak.predicted["energy_J"] < fast.predicted["energy_J"]
    assert low_peak.predicted["peak_current_A"] < energy.predicted["peak_current_A"]


def test_infeasible_throw_time_fails_fast_and_says_why(model):
    """Bounded by the request's max_cpu_time; the reduced warm start already proves it impossible."""
    prof = optimise_full(ProfileRequest("energy", throw_time=1.0, intervals=INTERVALS, max_cpu_time=10.0), model)
    assert not prof.success and prof.status != "Solve_Succeeded"
    assert "cannot take less than" in prof.message and "1 s" in prof.message


def test_designer_refuses_another_shape(model):
    designer = FullDesigner(model, ProfileRequest("energy", 3.4, intervals=INTERVALS))
    with pytest.raises(ParameterError, match="intervals"):
        designer.solve(ProfileRequest("energy", 3.4, intervals=INTERVALS + 1))


@pytest.mark.parametrize("bad", [{"degree": 0}, {"margin": 0.5}, {"linear_solver": "ma57"}, {"tol": 1.0},
                                 {"pivot_tolerance": 0.0}])
def test_bad_options(bad):
    with pytest.raises(ParameterError, match=next(iter(bad))):
        CollocationOptions(**bad)


@pytest.mark.slow
def test_control_command_runs_the_full_design(capsys):
    code = main(["control", "--controllers", "optimal-full", "--scenarios", "nominal", "--elements", "4", "--json"])
    row = json.loads(capsys.readouterr().out)["rows"][0]
    assert code == 0 and row["controller"] == "optimal-full" and row["success"]
    assert row["peak_current_A"] <= 20.0 and row["landing_speed_m_s"] <= 5e-3
