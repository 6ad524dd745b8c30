import pytest

from switch_casadi import Integrator, ParameterError, SimulationError, SwitchModel
from switch_casadi.studies.sensitivity import ClosureSensitivity, finite_difference


@pytest.fixture(scope="module")
def sens(model):
    return ClosureSensitivity(model, ["mu", "n_gear", "E"])


@pytest.fixture(scope="module")
def nominal(sens):
    return sens.evaluate()


def test_closure_time_is_the_simulated_one(nominal, throw):
    # the supervisor interpolates the gap linearly between 1 ms samples; Newton finds the root
    assert nominal["closed_at_s"] == pytest.approx(throw.events.closed_at, abs=1e-4)


def test_gap_rate_is_minus_the_toe_velocity(nominal):
    """dG/dt from the h-direction sensitivity must equal -toe velocity (G = stroke - toe)."""
    assert nominal["gap_rate_m_s"] == pytest.approx(-nominal["toe_a_velocity"], rel=1e-6)


@pytest.mark.parametrize("name,step", [("mu", 0.01), ("n_gear", 0.05), ("E", 2e9)])
def test_closure_time_derivatives_match_finite_differences(sens, nominal, params, name, step):
    fd = finite_difference(sens, params, name, step)
    assert nominal["d_closed_at_s"][name] == pytest.approx(fd, rel=2e-3)
    assert nominal["d_closed_at_s"][name] > 0      # more friction, more gearing, a stiffer blade: later closure


def test_landing_speed_derivative_matches_finite_differences(sens, nominal, params):
    step = 0.5
    up, down = (sens.evaluate(params.replace(n_gear=params.n_gear + s))["toe_a_velocity"] for s in (step, -step))
    assert nominal["d_toe_a_velocity"]["n_gear"] == pytest.approx((up - down) / (2 * step), rel=1e-2)


def test_bad_input_and_a_throw_that_never_closes(model, params, tmp_path, monkeypatch):
    with pytest.raises(ParameterError, match="unknown parameter 'nu'"):
        ClosureSensitivity(model, ["nu"])
    with pytest.raises(ParameterError, match="at least one"):
        ClosureSensitivity(model, [])
    with pytest.raises(ParameterError, match="IDAS"):
        ClosureSensitivity(model, ["mu"], integrator=Integrator(model, "cvodes"))
    small = SwitchModel(n_elements=4)
    monkeypatch.setenv("SWITCH_CASADI_CACHE", str(tmp_path))   # the compiled DAE goes to a throw-away cache
    with pytest.raises(ParameterError, match="compiled=True"):
        ClosureSensitivity(small, ["mu"], integrator=Integrator(small, rtol=1e-3, atol=1e-3, compiled=True))
    sens = ClosureSensitivity(model, ["mu"])
    with pytest.raises(SimulationError, match="does not close"):
        sens.evaluate(params.replace(obstruction_gap=0.005, throw_timeout=4.0))
