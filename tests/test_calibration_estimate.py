"""Calibration: recovery of known parameters from noisy synthetic throws, intervals, identifiability,
profile likelihood, the Table 2 fit, and the failures (no influence, unknown names, no convergence)."""

import math

import numpy as np
import pytest

from switch_casadi import ParameterError, SwitchModel
from switch_casadi.calibration import (
    ConvergenceError,
    Settings,
    StaticData,
    calibrate,
    measured_throw,
    profile_likelihood,
    synthetic_recording,
    table2_experiment,
)
from switch_casadi.static import toe_stiffness
from switch_casadi.validation import TABLE2

FIT = ["R_m", "K_e", "L_m", "K_t"]
FACTORS = {"R_m": 1.2, "K_e": 0.85, "L_m": 1.4, "K_t": 1.15}     # the truth, against the defaults it starts from


@pytest.fixture(scope="module")
def small():
    return SwitchModel(n_elements=4)


@pytest.fixture(scope="module")
def truth(small):
    return small.params.replace(**{n: getattr(small.params, n) * f for n, f in FACTORS.items()})


@pytest.fixture(scope="module")
def throws(small, truth):
    """Two throws (120 and 100 V) with realistic noise: current 0.1 A, toe 0.1 mm, 1 kHz; the first
    with missing toe samples and a 0.1 s gap in its current (NaN: left out of the fit)."""
    recordings = [synthetic_recording(small, truth, voltage=v, t_end=4.0, seed=seed)
                  for v, seed in ((120.0, 11), (100.0, 12))]
    recordings[0].signals["toe_a"][::7] = np.nan
    recordings[0].signals["current"][2000:2100] = np.nan
    return [measured_throw(r, small) for r in recordings]


@pytest.fixture(scope="module")
def fitted(small, throws):
    return calibrate(small, throws, FIT)


def test_recovers_the_truth_within_its_intervals(fitted, truth):
    assert fitted.converged
    for name in FIT:
        value, true = fitted.estimates[name], getattr(truth, name)
        assert value == pytest.approx(true, rel=0.02), name                     # within 2 %
        assert abs(math.log(value / true)) < 4 * fitted.std_errors[name] / value, name   # and within 4 sigma
        lo, hi = fitted.ci95[name]
        assert lo < value < hi
    assert fitted.unidentifiable == [] and fitted.combinations == []


def test_noise_levels_are_estimated(fitted, throws):
    # the synthetic noise was 0.1 A and 1e-4 m; the residuals' estimate, with its degrees of freedom
    assert fitted.noise["current"] == pytest.approx(0.1, rel=0.03)
    assert fitted.noise["toe_a"] == pytest.approx(1e-4, rel=0.03)
    assert fitted.rmse["current"] == pytest.approx(fitted.noise["current"], rel=0.01)
    assert fitted.chi2 == pytest.approx(fitted.n_data - len(FIT), rel=1e-3)   # sigma^2 = RSS / (N - n)
    missing = sum(int(np.isnan(y).sum()) for th in throws for y in th.signals.values())
    assert missing > 650                                                        # every 7th toe sample, 0.1 s of current
    assert fitted.n_data == sum(len(th.t) * len(th.signals) for th in throws) - missing   # left out of the fit


def test_json_has_the_documented_shape(fitted):
    out = fitted.to_json()
    for key in ("estimates", "std_errors", "ci95", "correlation", "rmse", "iterations", "converged",
                "unidentifiable"):
        assert key in out
    assert set(out["correlation"]) == set(FIT) and out["correlation"]["R_m"]["R_m"] == pytest.approx(1.0)
    assert all(len(out["ci95"][n]) == 2 for n in FIT)


def test_table2_fit_matches_the_experimental_slope(small):
    fit = calibrate(small, [], ["I"], static=table2_experiment())
    d, f = np.array([r[0] for r in TABLE2]) * 1e-3, np.array([r[1] for r in TABLE2], dtype=float)
    slope = float(d @ f / (d @ d))                                           # least squares through the origin
    # the search stops when a Gauss-Newton step would gain less than 1e-3 in chi^2: within 0.05 sigma
    relative_se = fit.std_errors["I"] / fit.estimates["I"]
    assert fit.static_stiffness == pytest.approx(slope, rel=0.05 * relative_se)
    k_paper = toe_stiffness(small.params, n_elements=4)                      # the pair at the table's I = 5.6e-6
    assert fit.estimates["I"] == pytest.approx(5.6e-6 * slope / k_paper, rel=0.05 * relative_se)   # k is ~ I


def test_e_and_i_together_are_one_combination(small):
    fit = calibrate(small, [], ["E", "I"], static=table2_experiment())
    assert sorted(fit.unidentifiable) == ["E", "I"]
    combination = fit.combinations[0]["parameters"]
    assert combination["E"] == pytest.approx(-combination["I"], rel=1e-6)   # only E*I is known: E^1 I^-1 is free
    assert fit.correlation[0, 1] == pytest.approx(-1.0, abs=1e-6)
    assert fit.std_errors["E"] is None
    assert fit.ci95["E"] == pytest.approx([1e9, 1e12])                       # no interval tighter than the range


def test_profile_likelihood_agrees_with_the_wald_interval(small):
    static = table2_experiment()
    fit = calibrate(small, [], ["I"], static=static)
    profile = profile_likelihood(small, [], fit, "I", static=static)
    # chi^2 is quadratic in I (F = k I d): the profile interval is the Wald interval in I, and
    # exp(phi +- 1.96 se) differs from it only to second order in se/phi
    for bound, wald in zip(profile["ci95"], profile["wald_ci95"], strict=True):
        assert bound == pytest.approx(wald, rel=1e-4)
    assert min(profile["delta_chi2"]) == pytest.approx(0.0, abs=1e-9)


def test_a_parameter_without_influence_is_refused(small, throws):
    with pytest.raises(ParameterError, match="'cutoff_delay' has no influence"):
        calibrate(small, throws[:1], ["R_m", "cutoff_delay"])
    with pytest.raises(ParameterError, match="unknown parameter 'nu'"):
        calibrate(small, throws[:1], ["nu"])
    with pytest.raises(ParameterError, match="named twice"):
        calibrate(small, throws[:1], ["R_m", "R_m"])
    with pytest.raises(ParameterError, match="at least one"):
        calibrate(small, throws[:1], [])
    with pytest.raises(ParameterError, match="noise"):
        calibrate(small, throws[:1], ["R_m"], noise={"voltage": 0.1})


def test_a_fit_that_does_not_converge_says_so(small, throws):
    with pytest.raises(ConvergenceError, match="did not converge in 1 iterations"):
        calibrate(small, throws[:1], FIT, settings=Settings(max_iterations=1))


def test_static_data_checks():
    with pytest.raises(ParameterError, match="at least two"):
        StaticData(np.array([0.01]), np.array([80.0]), "one row")
    with pytest.raises(ParameterError, match="every toe displacement is zero"):
        StaticData(np.zeros(3), np.zeros(3), "zeros")
