"""Reduced models: <= 12 states within 1 dB and 5 deg up to 50 Hz; bad input."""

import control as ct
import numpy as np
import pytest

from switch_casadi import ParameterError
from switch_casadi.analysis import (
    controllability_observability,
    frequency_error,
    linearise,
    operating_point_moving,
    reduce_model,
    visible_states,
)


@pytest.fixture(scope="module")
def full(model):
    return linearise(model, operating_point_moving(model), outputs=("toe_a", "current"))


@pytest.mark.parametrize("method", ["balanced", "modal"])
def test_twelve_states_match_the_bode(full, method):
    red = reduce_model(full, 12, method)
    err = frequency_error(full, red)
    assert red.nstates <= 12
    assert err["max_error_db"] < 1.0 and err["max_error_deg"] < 5.0
    assert np.real(red.dcgain()) == pytest.approx(np.real(full.dcgain()), rel=1e-4)      # DC matched
    assert red.output_labels == full.output_labels


def test_too_small_a_model_shows_its_error(full):
    assert frequency_error(full, reduce_model(full, 4, "balanced"))["max_error_db"] > 1.0


def test_error_of_a_model_against_itself_is_zero(full):
    err = frequency_error(full, full)
    assert err["max_error_db"] < 1e-9 and err["max_error_deg"] < 1e-9


@pytest.mark.parametrize("kwargs", [dict(order=0), dict(order=500), dict(order=2.5), dict(method="hankel")])
def test_bad_options_raise(full, kwargs):
    with pytest.raises(ParameterError):
        reduce_model(full, **{"order": 12, **kwargs})


def test_unstable_model_is_refused():
    with pytest.raises(ParameterError, match="stable"):
        reduce_model(ct.ss(np.diag([1.0, -1.0, -2.0]), np.ones((3, 1)), np.ones((1, 3)), 0), 1)


def test_more_sensors_never_lose_states(full):
    both, toe, current = visible_states(full), visible_states(full[0, 0]), visible_states(full[1, 0])
    assert both >= max(toe, current) and 3 <= both <= 20


def test_pbh_tests_on_a_known_system():
    """Mode 2 has no input, mode 3 no output: 2 controllable, 2 observable, 1 both."""
    sys = ct.ss(np.diag([-1.0, -2.0, -3.0]), [[1.0], [0.0], [1.0]], [[1.0, 1.0, 0.0]], [[0.0]])
    co = controllability_observability(sys)
    assert (co["controllable"], co["observable"], co["controllable_and_observable"]) == (2, 2, 1)


def test_controllability_does_not_depend_on_sensors_and_observability_grows_with_them(full):
    both, toe, current = (controllability_observability(s) for s in (full, full[0, 0], full[1, 0]))
    assert both["controllable"] == toe["controllable"] == current["controllable"] > 5
    assert both["observable"] >= max(toe["observable"], current["observable"])
    assert current["observable"] < toe["observable"]   # the current sees the drive, not the blades' shape
