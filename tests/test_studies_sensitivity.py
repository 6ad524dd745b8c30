"""Closure sensitivities against finite differences of an independent reference integration.

The reference (ReferenceClosure) is CVODES on an ODE form of the same equations (accelerations
solved with the numerically inverted mass matrix), no sensitivity equations, at rtol = 1e-12
against the sensitivities' 1e-9, its closure found by its own Newton iteration; the finite
differences are Richardson-extrapolated central differences. A 4-element mesh keeps it fast (the
all-parameter table at 20 elements is benchmarks/bench_sensitivity.py).
"""

import pytest

from switch_casadi import ParameterError, SimulationError, SwitchModel
from switch_casadi.studies.sensitivity import ClosureSensitivity, ReferenceClosure, reference_derivatives

NAMES = ["L_m", "mu", "n_gear", "stroke"]


@pytest.fixture(scope="module")
def small():
    return SwitchModel(n_elements=4)


@pytest.fixture(scope="module")
def sens(small):
    return ClosureSensitivity(small, NAMES)


@pytest.fixture(scope="module")
def nominal(sens):
    return sens.evaluate()


@pytest.fixture(scope="module")
def reference(small, nominal):
    ref = ReferenceClosure(small)
    p = small.parameter_vector()
    h = nominal["closed_at_s"] - 1.0
    return ref.evaluate(p, h), {name: reference_derivatives(ref, p, name, h) for name in ("L_m", "mu")}


def test_closure_time_is_the_reference_one(nominal, reference):
    # IDAS at 1e-9 and CVODES at 1e-12 on another formulation find the same root of the gap
    assert nominal["closed_at_s"] == pytest.approx(reference[0]["closed_at_s"], abs=1e-8)


def test_closure_time_agrees_with_simulate(small, nominal):
    from switch_casadi import simulate
    # the supervisor interpolates the gap linearly between 1 ms samples (error ~ a dt^2 / 8v, far below 1e-4 s)
    assert nominal["closed_at_s"] == pytest.approx(simulate(small).events.closed_at, abs=1e-4)


def test_gap_rate_is_minus_the_toe_velocity(nominal):
    # dG/dt from x' = f (the DAE), against the toe velocity state itself (G = stroke - toe)
    assert nominal["gap_rate_m_s"] == pytest.approx(-nominal["toe_a_velocity"], rel=1e-12)


@pytest.mark.parametrize("name", ["L_m", "mu"])
def test_derivatives_match_the_independent_reference(nominal, reference, name):
    fd = reference[1][name]
    dt_c, fd_error = fd["closed_at_s"]
    assert fd_error < 1e-4 * abs(dt_c)                 # the reference resolves the derivative
    assert nominal["d_closed_at_s"][name] == pytest.approx(dt_c, rel=1e-3)
    for output in ("current", "motor_speed"):
        value, error = fd[output]
        assert error < 1e-4 * abs(value)
        assert nominal[f"d_{output}"][name] == pytest.approx(value, rel=1e-3)


def test_signs_of_the_closure_time_derivatives(nominal):
    # more inductance, friction, gearing or stroke: a later closure
    assert all(nominal["d_closed_at_s"][n] > 0 for n in NAMES)


def test_a_direction_does_not_depend_on_the_others(small, nominal):
    alone = ClosureSensitivity(small, ["L_m"]).evaluate()
    assert alone["d_closed_at_s"]["L_m"] == pytest.approx(nominal["d_closed_at_s"]["L_m"], rel=1e-5)


def test_stroke_enters_the_gap_alone(nominal):
    # G = stroke - toe(t_c), and before closure the stroke enters no force (blade A's contact is still
    # open, exactly zero): dt_c/dstroke = 1/v
    assert nominal["d_closed_at_s"]["stroke"] == pytest.approx(1 / nominal["toe_a_velocity"], rel=1e-9)


def test_bad_input_and_a_throw_that_never_closes(small, params):
    with pytest.raises(ParameterError, match="unknown parameter 'nu'"):
        ClosureSensitivity(small, ["nu"])
    with pytest.raises(ParameterError, match="at least one"):
        ClosureSensitivity(small, [])
    with pytest.raises(ParameterError, match="rtol"):
        ClosureSensitivity(small, ["mu"], rtol=0.0)
    sens = ClosureSensitivity(small, ["mu"])
    with pytest.raises(SimulationError, match="does not close"):
        sens.evaluate(params.replace(obstruction_gap=0.005, throw_timeout=4.0))
    ref = ReferenceClosure(small)
    p = small.parameter_vector(params.replace(obstruction_gap=0.005))
    with pytest.raises(SimulationError, match="does not reach"):
        ref.evaluate(p, 3.0)
