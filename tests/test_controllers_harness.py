import numpy as np
import pytest
from closed_loop_checks import ZeroVolts, assert_soft_closure, assert_stopped_at_obstruction
from switch_casadi_controllers.harness import HarnessConfig, Sensors, run_closed_loop
from switch_casadi_controllers.openloop import OpenLoop
from switch_casadi_controllers.scenarios import SCENARIOS

from switch_casadi.errors import ParameterError
from switch_casadi.simulate import simulate


def test_open_loop_through_harness_matches_simulate(plant):
    model, integ = plant
    ref = simulate(model, 120.0, t_end=4.5, integrator=integ).summary()
    row = run_closed_loop(model, OpenLoop(), SCENARIOS["nominal"], HarnessConfig(t_end=4.5), integ).row()
    assert row["success"]
    assert row["closed_at_s"] == pytest.approx(ref["closed_at_s"], abs=2e-3)
    assert row["peak_current_A"] == pytest.approx(ref["peak_current_A"], rel=1e-3)
    assert row["off_reason"] == "end of stroke"


def test_obstruction_stops_the_motor_without_closure(plant):
    model, integ = plant
    res = run_closed_loop(model, OpenLoop(), SCENARIOS["obstruction"], HarnessConfig(t_end=5.0), integ)
    assert_stopped_at_obstruction(res)
    assert np.max(res.sim["toe_a"]) < 0.1 - 0.004


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_a_controller_that_does_nothing_fails(plant, name):
    model, integ = plant
    res = run_closed_loop(model, ZeroVolts(), SCENARIOS[name], HarnessConfig(t_end=3.0), integ)
    assert not res.success()
    check = assert_soft_closure if SCENARIOS[name].expect_closure else assert_stopped_at_obstruction
    with pytest.raises(AssertionError):
        check(res)


def test_current_limit_trips(plant):
    model, integ = plant
    res = run_closed_loop(model, OpenLoop(), SCENARIOS["nominal"], HarnessConfig(t_end=1.5, current_limit_A=20.0),
                          integ)
    assert res.sim.events.off_reason == "current limit"
    assert not res.success()


def test_sensors_quantise_and_add_noise():
    rng = np.random.default_rng(0)
    toe, current, speed = Sensors(toe_step_m=1e-3).read(rng, 0.0123, 5.0, 100.0)
    assert toe == pytest.approx(0.012)
    assert (current, speed) == (5.0, 100.0)
    noisy = [Sensors(current_noise_A=1.0).read(rng, 0, 0, 0)[1] for _ in range(2000)]
    assert np.std(noisy) == pytest.approx(1.0, rel=0.1)


@pytest.mark.parametrize("bad", [{"rate_hz": 0}, {"t_start": 7.0}, {"substeps": 0}, {"current_limit_A": -1}])
def test_bad_config(bad):
    with pytest.raises(ParameterError):
        HarnessConfig(**bad)
