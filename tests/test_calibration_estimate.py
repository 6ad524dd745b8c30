"""Calibration: recovery of known parameters from noisy synthetic throws, intervals, identifiability,
profile likelihood, the Table 2 fit, and the failures (no influence, unknown names, no convergence)."""

import hashlib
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


def test_noise_levels_come_from_the_recordings_and_the_fit_explains_them(fitted, throws):
    # the synthetic noise was 0.1 A and 1e-4 m; each recording's own estimate, not the residuals'
    assert fitted.noise["current"] == pytest.approx(0.1, rel=0.03)
    assert fitted.noise["toe_a"] == pytest.approx(1e-4, rel=0.03)
    assert fitted.noise["current"] == pytest.approx(math.sqrt(np.mean([th.noise["current"] ** 2 for th in throws])))
    assert fitted.rmse["current"] == pytest.approx(0.1, rel=0.03)
    # chi^2 of N white residuals: N +- sqrt(2 N), here within 3 % of N with the noise known to 1.5 %
    assert fitted.chi2 == pytest.approx(fitted.n_data, rel=0.03)
    assert fitted.adequate and fitted.inadequacy == ""
    assert {c.outliers for c in fitted.adequacy.values()} == {0}
    missing = sum(int(np.isnan(y).sum()) for th in throws for y in th.signals.values())
    assert missing > 650                                                        # every 7th toe sample, 0.1 s of current
    assert fitted.n_data == sum(len(th.t) * len(th.signals) for th in throws) - missing   # left out of the fit


def test_a_switch_on_at_a_sample_is_fitted_without_a_second_search(fitted, throws):
    """Both throws switch on exactly at a sample (0.5 s at 1 kHz): there the replay has a kink in the
    switch-on instant (the sample's current is zero on one side), which the instant's bound at the
    last sample at 0 V keeps the search from crossing."""
    assert [(s["search"], s["converged"]) for s in fitted.searches] == [("direct", True)]
    for r, th in enumerate(throws):
        on = th.supply.times[th.supply.switch_on]
        assert on + fitted.estimates[f"switch_on:{r + 1}"] >= 0.5 - 1e-12


def test_json_has_the_documented_shape(fitted):
    out = fitted.to_json()
    for key in ("estimates", "std_errors", "ci95", "correlation", "rmse", "iterations", "converged",
                "unidentifiable"):
        assert key in out
    # with L_m, each recording's switch-on and cut-off instants are fitted too
    assert fitted.names == [*FIT, "switch_on:1", "cut_off:1", "switch_on:2", "cut_off:2"]
    assert set(out["correlation"]) == set(fitted.names) and out["correlation"]["R_m"]["R_m"] == pytest.approx(1.0)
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


# ----------------------------------------------------------------------------- honest noise, robustness, sensor terms
TWO = {"R_m": 1.1, "K_e": 0.95}                                          # a truth the two-parameter fits can reach


@pytest.fixture(scope="module")
def two_truth(small):
    return small.params.replace(**{n: getattr(small.params, n) * f for n, f in TWO.items()})


@pytest.fixture(scope="module")
def two_recordings(small, two_truth):
    return [synthetic_recording(small, two_truth, voltage=v, t_end=3.0, seed=seed)
            for v, seed in ((120.0, 41), (100.0, 42))]


@pytest.fixture(scope="module")
def two_fit(small, two_recordings):
    return calibrate(small, [measured_throw(r, small) for r in two_recordings], list(TWO))


def _copy(recording):
    return type(recording)(recording.t.copy(), {k: v.copy() for k, v in recording.signals.items()},
                           dict(recording.units), recording.source, dict(recording.metadata))


def test_bad_samples_do_not_move_the_fit_and_are_reported(small, two_recordings, two_fit):
    bad = [_copy(r) for r in two_recordings]
    bad[0].signals["current"][1500] = 500.0
    bad[1].signals["current"][900] = -700.0        # (1e300 is refused as no measurement: test_recording)
    fit = calibrate(small, [measured_throw(r, small) for r in bad], list(TWO))
    for name in TWO:   # Huber's loss: each bad sample pulls like a residual of 3 noise levels, not 5000
        assert fit.estimates[name] == pytest.approx(two_fit.estimates[name], abs=0.2 * two_fit.std_errors[name])
    assert all(math.isfinite(v) for v in fit.noise.values())
    assert fit.noise["current"] == pytest.approx(two_fit.noise["current"], rel=1e-3)
    assert fit.outliers == {"current": {"count": 2, "times": [pytest.approx(0.9), pytest.approx(1.5)]}}
    assert fit.adequate


def test_a_sensor_offset_is_fitted_with_its_interval(small, two_recordings, two_truth):
    shifted = [_copy(r) for r in two_recordings]
    for r in shifted:
        r.signals["current"] = r.signals["current"] + 0.1
    fit = calibrate(small, [measured_throw(r, small) for r in shifted], [*TWO, "offset:current"])
    lo, hi = fit.ci95["offset:current"]
    assert lo < 0.1 < hi and hi - lo < 0.02
    for name in TWO:
        assert fit.ci95[name][0] < getattr(two_truth, name) < fit.ci95[name][1]
    assert fit.adequate
    assert fit.params.R_m == pytest.approx(fit.estimates["R_m"])           # the parameter file has no offset
    with pytest.raises(ParameterError, match="'voltage' is not a fitted channel"):
        calibrate(small, [measured_throw(shifted[0], small)], ["R_m", "offset:voltage"])
    with pytest.raises(ParameterError, match="a sensor term is offset:CHANNEL or gain:CHANNEL"):
        calibrate(small, [measured_throw(shifted[0], small)], ["R_m", "slope:current"])


def test_a_fit_that_cannot_explain_the_data_says_so(small, two_recordings):
    # K_e is 5 % off and not fitted: R_m alone cannot follow the current
    fit = calibrate(small, [measured_throw(r, small) for r in two_recordings], ["R_m"])
    assert not fit.adequate
    assert fit.adequacy["current"].ratio > 1.5
    assert fit.inadequacy.startswith("the model does not explain current: rms residual")
    out = fit.to_json()
    assert out["adequate"] is False and out["ci95"] == {"R_m": None} and "ci_if_adequate" in out
    assert set(out["adequacy"]["current"]) >= {"rms_residual", "noise", "ratio", "p_value"}


def test_huber_rescaling_sums_to_the_loss():
    from switch_casadi.calibration.estimate import FAR, HUBER, huber
    e = np.array([-1e6, -4.0, -1.0, 0.0, 2.5, 3.0, 10.0, 1e300])
    rescaled, slope = huber(e)
    a = np.minimum(np.abs(e), FAR)                                       # constant beyond FAR
    loss = np.where(a <= HUBER, a**2, 2 * HUBER * a - HUBER**2)
    assert rescaled**2 == pytest.approx(loss, rel=1e-12)
    h = 1e-6                                                             # the slope is d(rescaled)/de
    numeric = (huber(e + h)[0] - huber(e - h)[0]) / (2 * h)
    assert slope[1:] == pytest.approx(numeric[1:], rel=1e-5)


def test_a_strongly_correlated_pair_is_reported_as_what_the_data_fix(small):
    fit = calibrate(small, [], ["E", "I"], static=table2_experiment())
    (pair,) = fit.determined
    assert pair["parameters"] == ["E", "I"] and abs(pair["correlation"]) > 0.99
    assert pair["coefficients"] == pytest.approx([1.0, 1.0], rel=1e-6)   # E * I: the bending stiffness
    assert pair["value"] == pytest.approx(fit.estimates["E"] * fit.estimates["I"], rel=1e-9)
    lo, hi = pair["ci95"]
    assert lo < pair["value"] < hi and hi / lo < 1.5                     # known well, unlike E or I alone


def test_chi2_without_sensitivities_matches_the_full_evaluation(small, throws):
    """A search's trial steps are judged by chi^2 from replays without sensitivities: the same chi^2
    as the evaluation with them (to the integration tolerance); the model parameters' columns of the
    Jacobian are zero, the sensor offset's (no integration) as with them."""
    from switch_casadi.calibration.estimate import Problem
    problem = Problem(small, throws[:1], ["R_m", "mu", "offset:current"])
    phi = problem.phi0() + np.array([0.05, -0.1, 0.5])
    full, plain = problem.residuals(phi), problem.residuals(phi, jacobian=False)
    assert abs(plain.chi2 - full.chi2) < 1e-3 * full.chi2
    assert np.max(np.abs(plain.e - full.e)) < 0.05           # noise levels
    assert not np.any(plain.J[:, :2]) and np.all(np.linalg.norm(full.J[:, :2], axis=0) > 0)
    assert np.allclose(plain.J[:, 2], full.J[:, 2], rtol=0, atol=1e-3)      # Huber's slope at either e


def test_an_accepted_steps_jacobian_at_a_looser_tolerance_keeps_its_residuals(small, throws):
    """With jacobian_tol, the evaluation at a point just replayed without sensitivities keeps that
    replay's residuals exactly and takes its Jacobian from the looser integration: each column
    within 1 % (in norm) of the one at the fit's own tolerance, the Gauss-Newton step and its gain
    (the convergence test) within 0.1 %."""
    import dataclasses

    from switch_casadi.calibration.estimate import Problem
    names = ["R_m", "mu", "offset:current"]
    exact = Problem(small, throws[:1], names)
    loose = Problem(small, throws[:1], names, settings=dataclasses.replace(Settings(), jacobian_tol=1e-5))
    phi = exact.phi0() + np.array([0.05, -0.1, 0.5])
    reference = exact.residuals(phi)
    plain = loose.residuals(phi, jacobian=False)
    at = loose.residuals(phi)
    assert np.array_equal(at.e, plain.e)
    for j in range(2):
        error = np.linalg.norm(at.J[:, j] - reference.J[:, j])
        assert error < 1e-2 * np.linalg.norm(reference.J[:, j]), names[j]
    steps = [np.linalg.solve(ev.J.T @ ev.J, -ev.J.T @ ev.e) for ev in (reference, at)]
    assert np.allclose(steps[1], steps[0], rtol=1e-3, atol=1e-6)
    gains = [float(ev.e @ ev.J @ -step) for ev, step in zip((reference, at), steps, strict=True)]
    assert gains[1] == pytest.approx(gains[0], rel=1e-3)
    assert loose.residuals(phi + 0.01).chi2 == pytest.approx(exact.residuals(phi + 0.01).chi2, rel=1e-4)


class _JitteryProblem:
    """Linear least squares whose residuals are reproducible only to a jitter inside the model's
    own directions (as a replay's chi^2 is only to its integration tolerance): e = A (phi + eps z) - b,
    z a fixed pseudo-random vector for each phi, and the Jacobian A exact."""

    def __init__(self, eps: float):
        from switch_casadi.calibration.estimate import Settings, Unknown
        rng = np.random.default_rng(5)
        self.A, self.b, self.eps = rng.normal(size=(1000, 2)), rng.normal(size=1000), eps
        self.settings = Settings()
        self.unknowns = [Unknown(n, False, 1.0, -math.inf, math.inf) for n in "ab"]

    def residuals(self, phi, noise=None, jacobian=True):
        from switch_casadi.calibration.estimate import Evaluation
        key = int.from_bytes(hashlib.blake2b(np.asarray(phi).tobytes(), digest_size=8).digest(), "little")
        z = np.random.default_rng(key).normal(size=2)
        return Evaluation([], [], None, self.A @ (phi + self.eps * z) - self.b, self.A)


@pytest.mark.parametrize(("eps", "converged"), [(0.005, True), (0.05, False)])
def test_a_search_stalled_by_its_own_noise_has_converged_only_near_the_optimum(eps, converged):
    """chi^2 jitters by ~1000 eps^2 (0.025 and 2.5): no step improves it near the optimum. The first
    stalls within 0.5 standard errors of the least-squares optimum (converged); the second, whose
    full step would still gain more than STALL_GAIN, is not called converged."""
    from switch_casadi.calibration.estimate import levenberg_marquardt
    problem = _JitteryProblem(eps)
    search = levenberg_marquardt(problem, np.array([3.0, -2.0]))
    assert search.converged is converged
    if converged:
        best = np.linalg.lstsq(problem.A, problem.b, rcond=None)[0]
        se = np.sqrt(np.diag(np.linalg.inv(problem.A.T @ problem.A)))
        assert np.all(np.abs(search.phi - best) < 0.5 * se)
