import numpy as np
import pytest
from switch_casadi_controllers.harness import run_closed_loop
from switch_casadi_controllers.mpc import ExtendedKalmanFilter, MPCSettings, NonlinearMPC
from switch_casadi_controllers.reduced import ReducedModel
from switch_casadi_controllers.scenarios import SCENARIOS

from switch_casadi.errors import ParameterError
from switch_casadi.model import SwitchModel


def test_nominal_soft_landing(plant):
    model, integ = plant
    mpc = NonlinearMPC()
    res = run_closed_loop(model, mpc, SCENARIOS["nominal"], integrator=integ)
    row = res.row()
    assert row["success"]
    assert row["landing_speed_m_s"] <= 0.010
    assert row["peak_current_A"] <= 22.0          # i_max 20 A at the nodes, between them a little more
    assert row["peak_contact_force_N"] < 5752 / 5  # open-loop baseline (harness, 20 elements)
    assert len(mpc.solve_times) == len(res.command_t)


def test_obstruction(plant):
    model, integ = plant
    row = run_closed_loop(model, NonlinearMPC(), SCENARIOS["obstruction"], integrator=integ).row()
    assert row["success"] and row["closed_at_s"] is None


def test_ekf_estimates_a_constant_load():
    red = ReducedModel()
    ekf = ExtendedKalmanFilter(red, 0.01)
    step = red.rk4(0.01)
    x = np.zeros(3)
    for _ in range(300):
        x = np.asarray(step(x, [60.0, 500.0])).ravel()
        ekf.predict(60.0)
        ekf.update(np.asarray(red.output_forward(x)).ravel())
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
    volts = mpc.step(Measurement(1.0, 0.0, 0.0, 0.0))
    assert 0 < volts <= 90.0                      # drives forward, within the scenario's supply
    assert mpc.statuses[-1] == "Solve_Succeeded"
