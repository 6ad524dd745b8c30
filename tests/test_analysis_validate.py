"""The linear model's step response against the nonlinear simulation of the same step."""

import pytest

from switch_casadi.analysis import operating_point_held, operating_point_moving, step_validation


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


def test_held_point_is_linear_only_for_tiny_steps(model):
    # at rest the smoothed friction and the one-way lock sit on their kinks: a 10 mV step stays in
    # their linear range (lock width 0.01 rad/s), a 1 V step releases the lock
    held = operating_point_held(model)
    assert step_validation(model, held, step=0.01, friction="smoothed")["max_error"] < 0.02
    assert step_validation(model, held, step=1.0, friction="smoothed")["max_error"] > 0.05
