"""Adequacy of a fit: on white noise of known sigma the channel is explained (ratio 1, a whiteness
p-value that is uniform), a misfit of a fraction of the noise in slow structure or a noise level
too small is not, outliers are counted and their times named, and the one line names the channel."""

import math

import numpy as np
import pytest

from switch_casadi.calibration.adequacy import ALPHA, adequacy, channel_adequacy, verdict, whiteness

T = np.arange(10000) * 1e-3


def test_white_noise_is_explained():
    r = np.random.default_rng(1).normal(0, 0.1, len(T))
    c = channel_adequacy(r, 0.1, T)
    assert c.ratio == pytest.approx(1.0, abs=0.03)
    assert c.p_value > ALPHA and c.adequate and c.outliers == 0


def test_the_whiteness_p_value_is_uniform_on_white_noise():
    # under the null hypothesis the p-value is uniform: about 10 % below 0.1 over 400 series
    p = [whiteness(np.random.default_rng(k).normal(size=2000)) for k in range(400)]
    assert np.mean(np.array(p) < 0.1) == pytest.approx(0.1, abs=0.04)


def test_whiteness_of_a_known_sequence():
    # + + - - + + - - ... (mean 0, power 100): the 99 lag-one products alternate +1, -1, ..., +1,
    # so they sum to 1: rho = 1/100
    r = np.tile([1.0, 1.0, -1.0, -1.0], 25)
    assert float(r[1:] @ r[:-1]) / float(r @ r) == pytest.approx(0.01)
    assert whiteness(r) == pytest.approx(math.erfc(0.01 * 10 / math.sqrt(2)), rel=1e-12)
    assert whiteness(np.sin(np.linspace(0, 3, 1000))) < 1e-100          # a slow curve: no noise at all


def test_a_slow_misfit_is_not_explained_though_its_rms_is_small():
    rng = np.random.default_rng(2)
    r = rng.normal(0, 0.1, len(T)) + 0.05 * np.sin(2 * np.pi * T)      # half the noise, slow
    c = channel_adequacy(r, 0.1, T)
    assert c.ratio < 1.2                                                 # the rms alone would pass it
    assert c.p_value < ALPHA and not c.adequate


def test_too_small_a_noise_level_is_not_explained():
    c = channel_adequacy(np.random.default_rng(3).normal(0, 0.3, len(T)), 0.1, T)
    assert c.ratio == pytest.approx(3.0, rel=0.03) and not c.adequate
    line = verdict({"current": c})
    assert line.startswith("the model does not explain current: rms residual 3") and "x its noise 0.1" in line


def test_outliers_are_counted_and_named_not_averaged():
    r = np.random.default_rng(4).normal(0, 0.1, len(T))
    r[[1500, 7000]] = [500.0, np.inf]
    c = channel_adequacy(r, 0.1, T)
    assert c.outliers == 2 and c.outlier_times == [1.5, 7.0]
    assert c.ratio == pytest.approx(1.0, abs=0.03) and c.adequate         # two bad samples of 10 000
    many = r.copy()
    many[::100] = 50.0                                                   # 1 %: not single bad samples
    assert not channel_adequacy(many, 0.1, T).adequate


def test_rounded_residuals():
    rng = np.random.default_rng(5)
    model = 5 + 0.3 * T
    # noise far below the step: the residual is the rounding's sawtooth, whiteness is not testable
    data = np.round((model + rng.normal(0, 0.01, len(T))) / 0.1) * 0.1
    c = channel_adequacy(model - data, 0.1 / math.sqrt(12), T, resolution=0.1)
    assert c.p_value is None and c.adequate
    # noise of a step or half a step dithers the rounding: white, and a slow misfit of half the noise shows
    for sigma in (0.05, 0.1):
        noise = math.sqrt(sigma**2 + 0.1**2 / 12)
        dithered = np.round((model + rng.normal(0, sigma, len(T))) / 0.1) * 0.1
        assert channel_adequacy(model - dithered, noise, T, resolution=0.1).p_value > ALPHA
        misfit = np.round((model + sigma / 2 * np.sin(2 * np.pi * T) + rng.normal(0, sigma, len(T))) / 0.1) * 0.1
        assert channel_adequacy(model - misfit, noise, T, resolution=0.1).p_value < ALPHA


def test_channels_over_recordings():
    rng = np.random.default_rng(6)
    parts = {"current": [(rng.normal(0, 0.1, 500), T[:500]), (rng.normal(0, 0.1, 700), T[:700])]}
    out = adequacy(parts, {"current": 0.1})
    assert out["current"].samples == 1200
    assert verdict(out) == ""


def test_a_recording_the_model_made_itself_is_explained():
    """A noise-free throw as simulate --out writes it (rtol 1e-6), fitted from the truth's own
    parameters: its differences give a noise of ~1e-10, which no replay reproduces; the floor at
    the replay's accuracy makes it explained (and whiteness is not tested on the integrators' own
    smooth error)."""
    from switch_casadi import SwitchModel
    from switch_casadi.calibration import calibrate, measured_throw, synthetic_recording
    small = SwitchModel(n_elements=4)
    rec = synthetic_recording(small, voltage=120.0, t_end=2.0, noise={}, rtol=1e-6,
                              signals=("supply_voltage", "current", "toe_a", "toe_b"))
    fit = calibrate(small, [measured_throw(rec, small)], ["R_m"])
    assert fit.adequate, fit.inadequacy
    assert fit.estimates["R_m"] == pytest.approx(small.params.R_m, rel=1e-5)
    for name, c in fit.adequacy.items():
        assert c.ratio < 1.0 and c.p_value is None and c.outliers == 0, name
        assert c.noise < 1e-4 * np.percentile(np.abs(rec[name]), 99), name          # still far below any logger's
