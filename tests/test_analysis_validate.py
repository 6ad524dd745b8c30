"""The linear model's step response against the nonlinear simulation of the same step."""

import pytest

from switch_casadi.analysis import operating_point_moving, step_validation


@pytest.fixture(scope="module")
def moving(model):
    return operating_point_moving(model)


def test_exact_jacobian_matches_the_nonlinear_step(model, moving):
    result = step_validation(model, moving, step=1.0, friction="smoothed")
    assert result["max_error"] < 1e-3
    assert result["nonlinear"]["toe_a"][-1] > 0          # more voltage, further toe


def test_sliding_friction_stays_close_in_motion(model, moving):
    # what dropping the smoothed friction's residual slope near the heel costs
    assert step_validation(model, moving, step=1.0, friction="sliding")["max_error"] < 1e-2
