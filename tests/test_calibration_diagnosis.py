"""Diagnosis: the fault classes as hypotheses, a held-out friction fault found with its severity, a
low supply from the voltage, bad options, probabilities, and the honest verdicts: a winding fault
outside the library is "none", a healthy throw with a logger offset and an outlier no fault.

A 4-element mesh keeps it fast; the separability study on every class at 20 elements is
benchmarks/bench_calibration.py."""

import math

import pytest

from switch_casadi import ParameterError, SwitchParameters
from switch_casadi.calibration import Settings, synthetic_recording
from switch_casadi.calibration.diagnosis import diagnose, hypotheses
from switch_casadi.studies.faults import DUAL_DRIVE, Structure

BASE = Structure(n_elements=4)


@pytest.fixture(scope="module")
def friction_throw():
    """mu = 0.42: between the library's severities (0.4, 0.45), so not one it starts from."""
    params = SwitchParameters().replace(mu=0.42)
    return synthetic_recording(BASE.build(params), params, t_end=4.5, seed=21)


@pytest.fixture(scope="module")
def friction(friction_throw):
    return diagnose(friction_throw, base=BASE, settings=Settings(workers=2))


def test_the_hypotheses_cover_the_library():
    single, skipped = hypotheses(BASE)
    labels = {h.label for h in single}
    assert labels == {"healthy", "chair_friction", "obstruction", "stretcher_bar", "lock", "blade_stiffness"}
    assert "actuator" in skipped                        # one drive cannot fail while another works
    assert {h.variant for h in single if h.label == "stretcher_bar"} == {"toe_bar_lost", "back_bar_lost",
                                                                          "b_bar+k_bar"}
    dual, skipped = hypotheses(DUAL_DRIVE)
    assert {h.variant for h in dual if h.label == "actuator"} == {"drive 0 failed", "drive 1 failed"}
    assert "actuator" not in skipped
    bars = {h.structure.bars for h in hypotheses(BASE)[0] if h.variant.endswith("bar_lost")}
    assert bars == {(3,), (4,)}                         # the library's nodes 15 and 20 of 20, on 4 elements


def test_a_held_out_friction_fault_is_found_with_its_severity(friction):
    assert friction.most_likely == "chair_friction" and not friction.ambiguous
    top = friction.ranking[0]
    assert top.severity["mu"] == pytest.approx(0.42, rel=0.03)
    assert friction.margin > 6
    assert [r.criterion for r in friction.ranking] == sorted(r.criterion for r in friction.ranking)
    assert "supply" in {r.label for r in friction.ranking}     # the voltage was recorded: the supply is tested


def test_json_shape(friction):
    out = friction.to_json()
    assert out["most_likely"] == "chair_friction" and out["ambiguous"] is False
    assert {"fault", "severity", "criterion"} <= set(out["ranking"][0])
    assert "healthy" in [r["fault"] for r in out["ranking"]]


def test_a_low_supply_shows_in_the_voltage():
    params = SwitchParameters()
    rec = synthetic_recording(BASE.build(params), params, voltage=100.0, t_end=4.5, seed=22)
    result = diagnose(rec, base=BASE, settings=Settings(workers=2))
    assert result.most_likely == "supply"
    assert result.ranking[0].severity["voltage"] == pytest.approx(100.0, rel=1e-6)


def test_without_a_recorded_voltage_the_supply_is_not_tested(friction_throw):
    current_only = type(friction_throw)(friction_throw.t, {"current": friction_throw["current"]},
                                        {"current": "A"}, "current only")
    result = diagnose(current_only, base=BASE, voltage=120.0, t_step=0.5, settings=Settings(workers=2))
    assert "supply" in result.not_applicable
    assert result.most_likely == "chair_friction"
    assert result.needs_toe == []                      # no toe recorded: nothing to say about it


def test_bad_options(friction_throw):
    with pytest.raises(ParameterError, match="criterion"):
        diagnose(friction_throw, base=BASE, criterion="likelihood")
    with pytest.raises(ParameterError, match="margin"):
        diagnose(friction_throw, base=BASE, margin=0)


# ----------------------------------------------------------------------------- honest verdicts
def test_probabilities_sum_to_one_over_the_classes(friction):
    assert set(friction.probabilities) == {r.label for r in friction.ranking}
    assert "healthy" in friction.probabilities
    assert sum(friction.probabilities.values()) == pytest.approx(1.0)
    assert friction.probabilities["chair_friction"] > 0.99 and friction.explained
    out = friction.to_json()
    assert out["explained"] is True and out["probabilities"] == friction.probabilities
    assert out["ranking"][0]["explains"] is True


def test_probabilities_follow_the_criterion():
    from switch_casadi.calibration.diagnosis import Ranked, _probabilities
    ranked = [Ranked("healthy", "healthy", {}, 0.0, 0, criterion=100.0),
              Ranked("lock", "c_lock", {}, 0.0, 1, criterion=100.0 + 2 * math.log(3))]
    # exp(-criterion / 2): a difference of 2 ln 3 is odds of 3 to 1
    assert _probabilities(ranked) == pytest.approx({"healthy": 0.75, "lock": 0.25})


def test_a_severity_near_the_healthy_value_is_a_healthy_one():
    from switch_casadi.calibration.diagnosis import HEALTHY_SPREAD, _at_healthy
    base = SwitchParameters()
    assert _at_healthy({"mu": base.mu * math.exp(0.9 * HEALTHY_SPREAD)}, base)
    assert not _at_healthy({"mu": 0.3}, base)
    assert not _at_healthy({"obstruction_gap": 0.004}, base)       # healthy 0: any gap is a fault
    assert not _at_healthy({}, base)


@pytest.mark.slow
def test_a_winding_fault_outside_the_library_is_none():
    params = SwitchParameters()
    params = params.replace(R_m=1.5 * params.R_m)
    rec = synthetic_recording(BASE.build(params), params, t_end=4.5, seed=23)
    result = diagnose(rec, base=BASE, settings=Settings(workers=2))
    assert result.most_likely == "none" and not result.explained and result.candidates == []
    assert sum(result.probabilities.values()) == pytest.approx(1.0)
    healthy = next(r for r in result.ranking if r.label == "healthy")
    assert healthy.nuisance["R_m"] > 1.2 * SwitchParameters().R_m       # only R_m far off its file could fit it


@pytest.mark.slow
def test_a_healthy_throw_with_an_offset_and_an_outlier_is_no_confident_fault():
    params = SwitchParameters()
    rec = synthetic_recording(BASE.build(params), params, t_end=4.5, seed=24)
    rec.signals["current"] = rec.signals["current"] + 0.1              # a logger's offset (looks like a lock's)
    rec.signals["current"][2000] += 30.0                                # and one bad sample
    result = diagnose(rec, base=BASE, settings=Settings(workers=2))
    assert result.explained and "healthy" in result.candidates
    assert result.most_likely == "healthy" or result.ambiguous
    healthy = next(r for r in result.ranking if r.label == "healthy")
    assert healthy.nuisance["offset:current"] == pytest.approx(0.1, abs=0.01)


def test_in_a_reverse_throw_the_obstacle_sits_in_blade_bs_gap():
    from switch_casadi.calibration.diagnosis import hypotheses, in_direction
    obstruction = next(h for h in hypotheses()[0] if h.label == "obstruction")
    reverse = in_direction(obstruction, "reverse")
    assert reverse.fit == ("obstruction_gap_b",)
    assert [dict(s) for s in reverse.starts] == [{"obstruction_gap_b": v} for v in (0.002, 0.005, 0.01)]
    assert in_direction(obstruction, "normal") is obstruction


def test_the_supply_a_machine_with_a_failed_drive_records_is_the_feed():
    """With drive 0 failed the logger at the machine's terminals records the 120 V feed, not the dead
    drive's 0 V; the current column is both drives' sum, so its range is twice one stall current."""
    from switch_casadi.calibration import measured_throw
    from switch_casadi.calibration.replay import physical_ranges
    params = SwitchParameters()
    failed = Structure(None, (("A", 4), ("B", 4)), (0,), 4).build(params)
    rec = synthetic_recording(failed, params, t_step=0.1, t_end=0.6, seed=25)
    assert float(max(rec["supply_voltage"])) == pytest.approx(120.0, abs=1.0)
    lo, hi, _ = physical_ranges(failed, rec)["current"]
    assert hi == pytest.approx(2 * float(max(rec["supply_voltage"])) / params.R_m) and lo == -hi
    throw = measured_throw(rec, failed)                 # refused before: 17 A beyond the stall at 0.8 V
    assert throw.supply.values.max() == pytest.approx(120.0, abs=0.5)


def test_the_true_model_explains_a_logger_recording_of_a_low_supply():
    """The machine's own model at its true parameters, replayed with the recorded (noisy, rounded)
    100 V supply, explains the logger's current and toe: the replayed input's errors leave no slow
    residual the whiteness test would read as a misfit (before: 84 knots, current p = 4e-4)."""
    import numpy as np

    from switch_casadi import simulate
    from switch_casadi.calibration import measured_throw
    from switch_casadi.calibration.adequacy import adequacy
    from switch_casadi.calibration.estimate import Problem
    from switch_casadi.calibration.synthetic import degrade
    params = SwitchParameters()
    model = BASE.build(params)
    res = simulate(model, voltage=100.0, t_step=0.5, t_end=4.5, dt=5e-4, rtol=1e-8, atol=1e-8)
    rec = degrade(res, rate_hz=1000.0, current_noise=0.1, toe_noise=1e-4, voltage_noise=0.2, pre_trigger_s=0.2,
                  seed=521, signals=("supply_voltage", "current", "toe_a"))
    throw = measured_throw(rec, model)
    assert len(throw.supply.times) <= 8                 # off, on, a level or two, off again
    problem = Problem(model, [throw], [], params)
    channels = adequacy(problem.residuals(np.zeros(0)).residuals_by_channel(), problem.noise, problem.resolution)
    assert all(c.adequate for c in channels.values()), channels
    assert channels["current"].p_value > 0.01


def test_a_search_is_given_up_only_when_clearly_worse_than_the_best():
    """_clearly_worse against the bound worked by hand: best chi^2 1000 over 1000 samples allows an
    over-dispersion of 1.5, so a class is given up beyond 1000 + 1.5 (margin + CLEARLY_WORSE + slack)
    plus twice its promised gain, and never before a first class is fitted."""
    from multiprocessing import Value

    from switch_casadi.calibration.diagnosis import CLEARLY_WORSE, _clearly_worse
    best = Value("d", math.inf)
    stop = _clearly_worse(best, 1000, 6.0, 9.0)
    assert not stop(1e9, 0.0)                              # nothing to compare with yet
    best.value = 1000.0
    edge = 1000.0 + 1.5 * (6.0 + CLEARLY_WORSE + 9.0) + 2 * 40.0
    assert stop(edge + 1e-6, 40.0) and not stop(edge - 1e-6, 40.0)
    best.value = 100.0                                     # chi^2 below N: no over-dispersion below 1
    assert stop(100.0 + 6.0 + CLEARLY_WORSE + 9.0 + 1e-6, 0.0)
