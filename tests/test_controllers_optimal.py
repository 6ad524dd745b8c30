import numpy as np
import pytest
from switch_casadi_controllers.harness import run_closed_loop
from switch_casadi_controllers.optimal import (
    OptimalProfile,
    PlantFigures,
    ProfilePlayer,
    ProfileRequest,
    back_off,
    design_on_plant,
    optimise,
    replay,
)
from switch_casadi_controllers.reduced import ReducedModel
from switch_casadi_controllers.scenarios import SCENARIOS

from switch_casadi.errors import ParameterError
from switch_casadi.model import NORMAL, as_direction
from switch_casadi.simulate import simulate

OPEN_LOOP_INRUSH_A = 42.3   # simulate(SwitchModel()) peak current, 120 V step (README)
REQUESTS = {"energy": ProfileRequest("energy", throw_time=3.4, intervals=30),
            "peak_current": ProfileRequest("peak_current", throw_time=3.4, intervals=30),
            "time": ProfileRequest("time", throw_time=None, intervals=30),
            "energy_reverse": ProfileRequest("energy", throw_time=3.4, intervals=30, direction="reverse")}


@pytest.fixture(scope="module")
def reduced():
    return ReducedModel()


@pytest.fixture(scope="module")
def designed(plant):
    """Every objective designed against the 10-element plant (the module's shared, slow part)."""
    model, integ = plant
    return {name: design_on_plant(rq, model, integrator=integ) for name, rq in REQUESTS.items()}


def independent_replay(model, profile: OptimalProfile, t_start: float = 1.0) -> PlantFigures:
    """The profile on the full model at 1e-9 (reverse: 2e-7; replay: 1e-6) on a 0.1 ms grid, unsupervised: closure,
    landing speed and peak current up to the cut-off found here from the samples, sharing nothing
    with replay() and the supervisor but the model (CVODES at 1e-9 agrees to 1e-8 relative)."""
    t_end = t_start + profile.throw_time + 0.06
    d = as_direction(profile.request.direction)
    tol = 1e-9 if d is NORMAL else 2e-7   # IDAS at 1e-7 and below fails at t = 0 on a reverse throw
    res = simulate(model, profile.voltage_profile(t_start), t_step=t_start, t_end=t_end, dt=1e-4, rtol=tol,
                   atol=tol, supervise=False, direction=d.name)
    gap = res[d.gap]
    k = int(np.argmax(gap <= 0))
    assert gap[k] <= 0 < gap[k - 1]
    w = gap[k - 1] / (gap[k - 1] - gap[k])                     # linear between the two samples
    closed = res.t[k - 1] + w * (res.t[k] - res.t[k - 1])
    speed = d.sign * res[f"toe_{d.closing.lower()}_velocity"]   # towards the closing blade's rail
    landing = speed[k - 1] + w * (speed[k] - speed[k - 1])
    driven = res.t <= closed + model.params.cutoff_delay
    return PlantFigures(float(np.max(np.abs(res["current"][driven]))), float(landing), closed - t_start)


@pytest.mark.parametrize("name", list(REQUESTS))
def test_bounds_hold_on_the_full_model(plant, designed, name):
    model, _ = plant
    prof, rq = designed[name], REQUESTS[name]
    assert prof.success, prof.message
    assert prof.V[0] == pytest.approx(0.0, abs=1e-6)
    assert np.all(np.abs(prof.V) <= rq.v_max)
    ref = independent_replay(model, prof)
    assert ref.peak_current_A <= rq.i_max * 1.01
    assert ref.landing_speed_m_s <= rq.v_land * 1.01
    assert abs(ref.throw_time_s - prof.throw_time) <= rq.closure_tolerance_s
    if name != "time":                                      # closes when the request asked
        assert ref.throw_time_s == pytest.approx(rq.throw_time, abs=rq.closure_tolerance_s)


def test_replay_states_what_it_measured(plant, designed):
    model, integ = plant
    prof = designed["time"]
    rep = replay(model, prof, integrator=integ)
    assert all(rep["checks"].values()), rep["checks"]
    assert rep["closure_delay_s"] == pytest.approx(rep["summary"]["throw_time_s"] - prof.throw_time)
    ref = independent_replay(model, prof)
    assert rep["summary"]["peak_current_A"] == pytest.approx(ref.peak_current_A, rel=1e-3)
    assert rep["closure_delay_s"] == pytest.approx(ref.throw_time_s - prof.throw_time, abs=1e-3)


def test_minimum_time_uses_the_current_bound(designed):
    # the fastest throw accelerates at the current limit: the plant's peak sits just under it
    peak = designed["time"].rounds[-1]["plant"].peak_current_A
    assert 20.0 * 0.98 <= peak <= 20.0 * 1.01


def test_min_peak_current_is_well_below_the_inrush(designed):
    assert designed["peak_current"].rounds[-1]["plant"].peak_current_A * 3 <= OPEN_LOOP_INRUSH_A


def test_reduced_design_keeps_its_bounds_between_knots(reduced):
    # the bound holds at every RK4 step of the transcription: the reduced model itself, integrated
    # exactly (CVODES at 1e-8) on the profile, stays within it between the knots
    prof = optimise(ProfileRequest("time", throw_time=None), reduced)   # 60 intervals, RK4 steps of 5.3 ms
    assert prof.success
    vp = prof.voltage_profile(0.0)
    t = np.linspace(0.0, prof.throw_time, 4001)
    X = reduced.simulate(lambda tt: vp.value_left(tt + 0.5 * (t[1] - t[0])), t)
    assert np.max(np.abs(X[:, 2])) <= 20.0 * 1.001
    assert prof.predicted["peak_current_A"] == pytest.approx(20.0, rel=1e-6)


def test_min_time_is_between_no_load_bound_and_open_loop(designed, reduced):
    T = designed["time"].throw_time
    assert reduced.c.stroke / reduced.c.no_load_speed(120.0) < T < 3.5


def test_min_energy_uses_less_than_min_time(designed):
    energy = designed["energy"].predicted["energy_J"]
    assert energy < designed["time"].predicted["energy_J"]


def test_back_off_reports_a_plant_it_cannot_satisfy(reduced):
    # a plant that always draws 10 % more current than asked: no design can meet the bound within 1 %
    def measure(profile):
        return PlantFigures(1.1 * 20.0, 4e-3, profile.throw_time)
    prof = back_off(REQUESTS["time"], measure, reduced, rounds=2)
    assert not prof.success
    assert "current_within" in prof.message and len(prof.rounds) == 2


@pytest.mark.slow
def test_player_designs_for_the_harness(plant):
    model, integ = plant
    player = ProfilePlayer(REQUESTS["energy"])
    res = run_closed_loop(model, player, SCENARIOS["nominal"], integrator=integ)
    row = res.row()
    assert row["success"]
    assert row["landing_speed_m_s"] <= 5e-3 * 1.01
    assert row["throw_time_s"] == pytest.approx(3.4, abs=REQUESTS["energy"].closure_tolerance_s)


def test_infeasible_throw_time_reports_status(reduced):
    prof = optimise(ProfileRequest("energy", throw_time=1.0, intervals=20, max_cpu_time=10.0), reduced)
    assert not prof.success
    assert "cannot take less than" in prof.message and "1 s" in prof.message
    assert prof.status != "Solve_Succeeded"


@pytest.mark.parametrize("bad", [{"objective": "speed"}, {"throw_time": -1.0}, {"intervals": 2}, {"substeps": 0},
                                 {"tolerance": 1.0}, {"closure_tolerance_s": 0.0}])
def test_bad_request(bad):
    with pytest.raises(ParameterError):
        ProfileRequest(**bad)
