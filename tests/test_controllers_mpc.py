import numpy as np
import pytest
from closed_loop_checks import assert_soft_closure, assert_stopped_at_obstruction
from switch_casadi_controllers.harness import HarnessConfig, run_closed_loop
from switch_casadi_controllers.mpc import ExtendedKalmanFilter, MPCSettings, NonlinearMPC
from switch_casadi_controllers.reduced import ReducedModel
from switch_casadi_controllers.scenarios import SCENARIOS

from switch_casadi.errors import ParameterError
from switch_casadi.model import SwitchModel


@pytest.mark.parametrize(("name", "direction"), [(n, "normal") for n in SCENARIOS]
                         + [("nominal", "reverse"), ("obstruction", "reverse")])
def test_every_scenario_within_the_current_limit(plant, name, direction):
    model, integ = plant
    mpc = NonlinearMPC()
    # 0.5 ms samples: the peak between the controller's 10 ms samples is seen, not interpolated over
    res = run_closed_loop(model, mpc, SCENARIOS[name], HarnessConfig(substeps=20), integ, direction=direction)
    if SCENARIOS[name].expect_closure:
        assert_soft_closure(res)
    else:
        assert_stopped_at_obstruction(res)
    assert res.peak_drive_current() <= 20.0 * 1.01
    assert res.peak_drive_current() >= 20.0 * 0.9    # the limit is used, not just respected
    assert len(mpc.solve_times) == len(res.command_t)


@pytest.mark.parametrize("direction", ["normal", "reverse"])
def test_ekf_estimates_a_constant_load(direction):
    red = ReducedModel()
    ekf = ExtendedKalmanFilter(red, 0.01, direction=direction)
    step, (_, rest) = red.rk4(0.01), red.frame(direction)
    x = red.start_state(direction)
    for _ in range(300):
        x = np.asarray(step(x, [60.0, 500.0, rest])).ravel()
        ekf.predict(60.0)
        toe, omega, current = np.asarray(red.output_forward(x, rest)).ravel()
        ekf.update([red.c.stroke - toe, omega, current])
    assert ekf.x[3] == pytest.approx(500.0, rel=0.1)


def test_bad_settings():
    with pytest.raises(ParameterError):
        MPCSettings(horizon=1)
    with pytest.raises(ParameterError):
        MPCSettings(solver="magic")


def test_ipopt_variant_plans_within_limits():
    from switch_casadi_controllers.harness import ControlContext, Measurement
    model = SwitchModel(n_elements=4)
    mpc = NonlinearMPC(MPCSettings(solver="ipopt", horizon=8))
    mpc.reset(ControlContext(model, 0.01, 90.0, 45.0, 1.0))
    volts = mpc.step(Measurement(1.0, 0.1, 0.0, 0.0))
    assert 0 < volts <= 90.0                      # drives forward, within the scenario's supply
    assert mpc.infeasibility[-1] < 1e-6           # the plan meets its constraints
