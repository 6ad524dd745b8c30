import numpy as np
import pytest
from closed_loop_checks import ZeroVolts, assert_soft_closure, assert_stopped_at_obstruction
from switch_casadi_controllers.harness import HarnessConfig, SensorFault, Sensors, run_closed_loop
from switch_casadi_controllers.openloop import OpenLoop
from switch_casadi_controllers.scenarios import SCENARIOS

from switch_casadi.errors import ParameterError
from switch_casadi.integrate import Integrator
from switch_casadi.simulate import simulate


@pytest.mark.parametrize("direction", ["normal", "reverse"])
def test_open_loop_through_harness_matches_simulate(plant, direction):
    model, integ = plant
    ref = simulate(model, 120.0, t_end=4.5, integrator=integ, direction=direction).events
    res = run_closed_loop(model, OpenLoop(), SCENARIOS["nominal"], HarnessConfig(t_end=4.5), integ,
                          direction=direction)
    ev = res.sim.events
    assert res.success() and ev.off_reason == "end of stroke" and ev.direction == direction
    # both step the integrator to each event: they differ by the integrator's error at rtol 1e-6 only
    assert ev.closed_at == pytest.approx(ref.closed_at, abs=3e-6)
    assert ev.motor_off_at == pytest.approx(ref.motor_off_at, abs=3e-6)
    assert ev.landing_speed_m_s == pytest.approx(ref.landing_speed_m_s, rel=1e-4)


@pytest.mark.slow
def test_events_to_the_precision_of_the_integrator(plant):
    # at rtol = atol = 1e-9 the harness's events (10 ms periods, 2 or 25 samples each) and simulate()'s
    # (1 ms grid) agree to 10 ns: located on the solution, not on any grid
    model, _ = plant
    tight = Integrator(model, rtol=1e-9, atol=1e-9)
    ref = simulate(model, 120.0, t_end=4.5, integrator=tight).events
    for substeps in (2, 25):
        ev = run_closed_loop(model, OpenLoop(), SCENARIOS["nominal"], HarnessConfig(t_end=4.5, substeps=substeps),
                             tight).sim.events
        assert ev.closed_at == pytest.approx(ref.closed_at, abs=1e-8)
        assert ev.detected_at == pytest.approx(ref.detected_at, abs=1e-8)
        assert ev.landing_speed_m_s == pytest.approx(ref.landing_speed_m_s, rel=1e-5)


@pytest.mark.parametrize("direction", ["normal", "reverse"])
def test_obstruction_stops_the_motor_without_closure(plant, direction):
    model, integ = plant
    res = run_closed_loop(model, OpenLoop(), SCENARIOS["obstruction"], HarnessConfig(t_end=5.0), integ,
                          direction=direction)
    assert_stopped_at_obstruction(res)
    travel = 0.1 - res.sim["gap_a" if direction == "normal" else "gap_b"]
    assert np.max(travel) < 0.1 - 0.004


@pytest.mark.parametrize("direction", ["normal", "reverse"])
@pytest.mark.parametrize("name", list(SCENARIOS))
def test_a_controller_that_does_nothing_fails(plant, name, direction):
    model, integ = plant
    res = run_closed_loop(model, ZeroVolts(), SCENARIOS[name], HarnessConfig(t_end=3.0), integ, direction=direction)
    assert not res.success()
    check = assert_soft_closure if SCENARIOS[name].expect_closure else assert_stopped_at_obstruction
    with pytest.raises(AssertionError):
        check(res)


def test_current_limit_trips_where_the_current_reaches_it(plant):
    model, integ = plant
    times = []
    for substeps in (3, 10):
        res = run_closed_loop(model, OpenLoop(), SCENARIOS["nominal"],
                              HarnessConfig(t_end=1.5, current_limit_A=20.0, substeps=substeps), integ)
        ev = res.sim.events
        assert ev.off_reason == "current limit" and not res.success()
        k = int(np.flatnonzero(res.sim.t == ev.motor_off_at)[0])   # the sample integrated to the trip itself
        assert res.sim["current"][k] == pytest.approx(20.0, abs=1e-4)
        times.append(ev.motor_off_at)
    assert times[0] == pytest.approx(times[1], abs=1e-7)   # not where a sample happens to fall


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


def test_bad_direction_and_start(plant):
    model, integ = plant
    with pytest.raises(ParameterError, match="direction"):
        run_closed_loop(model, OpenLoop(), SCENARIOS["nominal"], integrator=integ, direction="sideways")
    with pytest.raises(ParameterError, match="start"):
        run_closed_loop(model, OpenLoop(), SCENARIOS["nominal"], integrator=integ, start=np.zeros(3))


def test_sensor_faults_replace_readings_in_their_window():
    sensors = Sensors(faults=(SensorFault("speed", float("inf"), 1.0, 2.0), SensorFault("gap", -5.0, 1.5)))
    rng = np.random.default_rng(0)
    assert sensors.read(rng, 0.05, 5.0, 100.0, t=0.5) == (0.05, 5.0, 100.0)
    assert sensors.read(rng, 0.05, 5.0, 100.0, t=1.0) == (0.05, 5.0, float("inf"))
    assert sensors.read(rng, 0.05, 5.0, 100.0, t=1.7) == (-5.0, 5.0, float("inf"))
    assert sensors.read(rng, 0.05, 5.0, 100.0, t=9.0) == (-5.0, 5.0, 100.0)
    with pytest.raises(ParameterError, match="signal = 'torque'; allowed: gap, current, speed"):
        SensorFault("torque", 0.0)
    with pytest.raises(ParameterError, match="t_from = 2 s must not be after t_to = 1 s"):
        SensorFault("gap", 0.0, 2, 1)
