"""Noise levels from a recording alone: white noise of known sigma on a smooth signal with a fast
transient, rounded to a known step, with outliers; the resolution found; noiseless channels."""

import math

import numpy as np
import pytest

from switch_casadi.calibration.noise import difference_noise, noise_level, resolution

T = np.arange(20000) * 1e-3


def signal():
    """A switch-on transient (4 ms), a slow oscillation and a ramp: what a current or a toe does."""
    return 40 * np.exp(-T / 0.004) * (T > 0) + 10 * np.sin(3 * T) + 2 * T


@pytest.mark.parametrize("sigma", [0.01, 0.1, 1.0])
def test_white_noise_of_known_sigma(sigma):
    y = signal() + np.random.default_rng(1).normal(0, sigma, len(T))
    # 20 000 samples: the trimmed estimate's own spread is about 1 %
    assert noise_level(T, y) == pytest.approx(sigma, rel=0.04)


def test_outliers_do_not_move_it():
    rng = np.random.default_rng(2)
    y = signal() + rng.normal(0, 0.1, len(T))
    clean = noise_level(T, y)
    y[[100, 5000, 12000]] = [500.0, 1e300, -3e3]
    assert noise_level(T, y) == pytest.approx(clean, rel=1e-3)
    assert math.isfinite(noise_level(T, y))


@pytest.mark.parametrize(("sigma", "q"), [(0.1, 0.1), (0.2, 200 / 4096), (0.15, 0.5), (0.1, 0.2)])
def test_rounded_noise_is_the_noise_and_the_rounding(sigma, q):
    rng = np.random.default_rng(3)
    y = np.round((signal() + rng.normal(0, sigma, len(T))) / q) * q
    assert resolution(y) == pytest.approx(q, rel=1e-6)
    # Sheppard: rounding a noise of sigma >= q / 2 adds q^2 / 12 to its variance
    assert noise_level(T, y) == pytest.approx(math.sqrt(sigma**2 + q**2 / 12), rel=0.05)


def test_noise_far_below_the_step_has_the_rounding_floor():
    y = np.round((signal() + np.random.default_rng(4).normal(0, 0.001, len(T))) / 0.1) * 0.1
    assert noise_level(T, y) == pytest.approx(0.1 / math.sqrt(12), rel=0.05)


def test_a_grid_offset_from_zero_is_found():
    y = -100 + 200 / 4096 * np.round((signal() + 100 + np.random.default_rng(5).normal(0, 0.1, len(T))) / (200 / 4096))
    assert resolution(y) == pytest.approx(200 / 4096, rel=1e-6)


def test_continuous_and_switched_channels_have_no_resolution():
    assert resolution(signal() + np.random.default_rng(6).normal(0, 0.1, len(T))) == 0.0
    switched = np.where((T > 0.5) & (T < 3.5), 120.0, 0.0)            # a noiseless supply: two levels
    assert resolution(switched) == 0.0
    assert noise_level(T, switched) == 0.0
    assert noise_level(T, np.full(len(T), 0.12)) == 0.0                  # a stuck channel: no noise at all


def test_a_difference_of_order_k_scales_by_its_binomial():
    # the k-th difference of white noise has variance C(2k, k) sigma^2: each order alone is unbiased
    y = np.random.default_rng(7).normal(0, 0.3, len(T))
    for order in (1, 2, 3, 4):
        assert difference_noise(T, y, order) == pytest.approx(0.3, rel=0.04), order


def test_uneven_sampling_and_gaps():
    rng = np.random.default_rng(8)
    t = np.sort(np.r_[T[:8000], T[9000:]])                               # a gap of 1 s
    y = 10 * np.sin(3 * t) + rng.normal(0, 0.1, len(t))
    y[::50] = np.nan                                                     # missing samples
    assert noise_level(t, y) == pytest.approx(0.1, rel=0.05)
    assert math.isnan(difference_noise(t[:5], y[:5], 2))                # too few differences
