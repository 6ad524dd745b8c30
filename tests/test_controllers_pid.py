import pytest
from closed_loop_checks import assert_soft_closure, assert_stopped_at_obstruction
from switch_casadi_controllers.harness import HarnessConfig, Sensors, run_closed_loop
from switch_casadi_controllers.openloop import OpenLoop
from switch_casadi_controllers.pid import CascadePID, envelope_loop_margins, full_model_margins, tune_speed_loop
from switch_casadi_controllers.reduced import ReducedModel
from switch_casadi_controllers.scenarios import SCENARIOS

from switch_casadi.errors import ParameterError


def test_speed_loop_margins():
    red = ReducedModel()
    d = tune_speed_loop(red, 0.01, 40.0)
    assert d.crossover_rad_s == pytest.approx(40.0, rel=0.15)
    assert d.gain_margin_dB > 6 and d.phase_margin_deg > 45
    outer = envelope_loop_margins(red, d, 5e-3, 0.06)
    assert outer["gain_margin_dB"] > 6 and outer["phase_margin_deg"] > 45


def test_soft_landing_against_open_loop(plant):
    model, integ = plant
    base = run_closed_loop(model, OpenLoop(), SCENARIOS["nominal"], integrator=integ).row()
    res = run_closed_loop(model, CascadePID(), SCENARIOS["nominal"], HarnessConfig(substeps=20), integ)
    assert_soft_closure(res, contact_max=base["peak_contact_force_N"] / 5)
    pid = res.row()
    assert pid["closed_at_s"] - 1.0 <= 1.2 * (base["closed_at_s"] - 1.0)
    assert 20.0 * 0.9 <= res.peak_drive_current() <= 20.0 * 1.01


@pytest.mark.slow
@pytest.mark.parametrize("name", [n for n in SCENARIOS if n != "nominal"])
def test_scenarios(plant, name):
    model, integ = plant
    res = run_closed_loop(model, CascadePID(), SCENARIOS[name], HarnessConfig(substeps=20), integ)
    if SCENARIOS[name].expect_closure:
        assert_soft_closure(res)
    else:
        assert_stopped_at_obstruction(res)
    assert res.peak_drive_current() <= 20.0 * 1.01


@pytest.mark.parametrize("name", ["nominal", "obstruction"])
def test_reverse_throws(plant, name):
    model, integ = plant
    res = run_closed_loop(model, CascadePID(), SCENARIOS[name], HarnessConfig(substeps=20), integ, direction="reverse")
    if SCENARIOS[name].expect_closure:
        assert_soft_closure(res)
    else:
        assert_stopped_at_obstruction(res)
    assert res.peak_drive_current() <= 20.0 * 1.01


def test_throws_back_and_forth_from_where_the_last_one_left(plant):
    model, integ = plant
    previous = None
    for direction in ("normal", "reverse"):
        res = run_closed_loop(model, CascadePID(), SCENARIOS["nominal"], integrator=integ, direction=direction,
                              start=previous)
        assert_soft_closure(res)
        if previous is not None:
            assert res.sim["toe_a"][0] == previous["toe_a"][-1] and res.sim["toe_b"][0] == previous["toe_b"][-1]
        # held at the far end: the closing toe on its rail, within the contact's small penetration
        closing = res.sim["toe_a"][-1] - 0.1 if direction == "normal" else -res.sim["toe_b"][-1]
        assert 0 <= closing < 2e-4
        previous = res.sim


def test_bad_input():
    with pytest.raises(ParameterError):
        CascadePID(v_land=0)
    with pytest.raises(ParameterError):
        tune_speed_loop(ReducedModel(), 0.01, 1e4)


@pytest.mark.slow
def test_margins_hold_on_the_full_linearisation(plant):
    model, _ = plant
    d = tune_speed_loop(ReducedModel(model.params, model.n_elements), 0.01, 40.0)
    full = full_model_margins(model, d)
    assert full["phase_margin_deg"] == pytest.approx(d.phase_margin_deg, abs=3.0)
    assert full["gain_margin_dB"] == pytest.approx(d.gain_margin_dB, abs=1.0)


@pytest.mark.slow
def test_noisy_quantised_sensors(plant):
    model, integ = plant
    cfg = HarnessConfig(sensors=Sensors(toe_noise_m=1e-4, current_noise_A=0.2, speed_noise_rad_s=2.0,
                                        toe_step_m=1e-5))
    assert_soft_closure(run_closed_loop(model, CascadePID(), SCENARIOS["nominal"], cfg, integ))
