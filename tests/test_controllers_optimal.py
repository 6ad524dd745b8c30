import numpy as np
import pytest
from switch_casadi_controllers.optimal import ProfileRequest, optimise, replay
from switch_casadi_controllers.reduced import ReducedModel

from switch_casadi.errors import ParameterError
from switch_casadi.model import SwitchModel

OPEN_LOOP_INRUSH_A = 42.3   # simulate(SwitchModel()) peak current, 120 V step (common brief)


@pytest.fixture(scope="module")
def reduced():
    return ReducedModel()


def test_min_peak_current_profile_replays_within_bounds(reduced):
    prof = optimise(ProfileRequest("peak_current", throw_time=3.4), reduced)
    assert prof.success
    assert prof.V[0] == pytest.approx(0.0, abs=1e-6)
    assert np.all(np.abs(prof.V) <= 120.0 + 1e-6)
    rep = replay(SwitchModel(n_elements=10), prof)
    assert all(rep["checks"].values()), rep["checks"]
    assert rep["summary"]["peak_current_A"] * 3 <= OPEN_LOOP_INRUSH_A
    assert abs(rep["closure_delay_s"]) < 0.05


def test_min_time_is_between_no_load_bound_and_open_loop(reduced):
    prof = optimise(ProfileRequest("time", throw_time=None), reduced)
    assert prof.success
    assert reduced.c.stroke / reduced.c.no_load_speed(120.0) < prof.throw_time < 3.5
    assert prof.predicted["landing_speed_m_s"] <= 5e-3 + 1e-6


def test_min_energy_uses_less_than_min_time(reduced):
    energy = optimise(ProfileRequest("energy", throw_time=3.4), reduced)
    fast = optimise(ProfileRequest("time", throw_time=None), reduced)
    assert energy.predicted["energy_J"] < fast.predicted["energy_J"]


def test_infeasible_throw_time_reports_status(reduced):
    prof = optimise(ProfileRequest("energy", throw_time=1.0, max_cpu_time=10.0), reduced)
    assert not prof.success
    assert "cannot take less than" in prof.message and "1 s" in prof.message
    assert prof.status != "Solve_Succeeded"


@pytest.mark.parametrize("bad", [{"objective": "speed"}, {"throw_time": -1.0}, {"intervals": 2}])
def test_bad_request(bad):
    with pytest.raises(ParameterError):
        ProfileRequest(**bad)
